"""Checkpoints: safetensors weights plus a JSON sidecar (`<name>.json`); loading never unpickles.

The JSON holds: format, kind ("score" or "bglobal"), category, model sizes, the SDE, data provenance,
training steps and time, and the validation / evaluation metrics.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .baselines import BGlobal, BGlobalConfig
from .model import ModelConfig, ScoreNet
from .sde import VESDE

FORMAT = "scorepa-viz-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint that can't be used; the message names the file and the mismatch."""


@dataclass
class LoadedModel:
    model: torch.nn.Module  # ScoreNet or BGlobal, in eval mode
    meta: dict
    path: Path

    @property
    def kind(self) -> str:
        return self.meta["kind"]


def sidecar(path: str | os.PathLike) -> Path:
    return Path(path).with_suffix(".json")


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, meta: dict) -> None:
    """Write weights to <path> (.safetensors) and meta + config to <path>.json, each atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(model, ScoreNet):
        full = {"kind": "score", "model": model.config.to_dict(), "sde": {"sigma": model.sde.sigma, "T": model.sde.T}}
    elif isinstance(model, BGlobal):
        full = {"kind": "bglobal", "model": model.config.to_dict()}
    else:
        raise TypeError(f"can't checkpoint a {type(model).__name__}")
    full = {"format": FORMAT, **meta, **full}
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    tmp = path.with_name(path.name + ".partial")
    save_file(tensors, tmp)
    os.replace(tmp, path)
    tmp_json = sidecar(path).with_name(sidecar(path).name + ".partial")
    tmp_json.write_text(json.dumps(full, indent=2, sort_keys=True) + "\n")
    os.replace(tmp_json, sidecar(path))


def update_checkpoint_meta(path: str | os.PathLike, **updates) -> None:
    """Merge keys into a checkpoint's JSON sidecar (e.g. evaluation results)."""
    meta = read_meta(path)
    meta.update(updates)
    sidecar(path).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def read_meta(path: str | os.PathLike) -> dict:
    path = Path(path)
    js = sidecar(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    if not js.exists():
        raise CheckpointError(f"{path}: its config {js.name} is missing (a checkpoint is the .safetensors plus its .json)")
    try:
        meta = json.loads(js.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{js}: not valid JSON ({e})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{js}: not a scorepa-viz checkpoint (format {meta.get('format')!r})")
    return meta


def build_model(meta: dict) -> torch.nn.Module:
    kind = meta.get("kind")
    if kind == "score":
        return ScoreNet(ModelConfig.from_dict(meta["model"]), VESDE(**meta.get("sde", {})))
    if kind == "bglobal":
        return BGlobal(BGlobalConfig.from_dict(meta["model"]))
    raise CheckpointError(f"unknown checkpoint kind {kind!r}")


def load_checkpoint(path: str | os.PathLike, category: str | None = None, kind: str | None = None) -> LoadedModel:
    """Load and validate a checkpoint; category / kind, when given, must match what it was trained for."""
    path = Path(path)
    meta = read_meta(path)
    if category is not None and str(meta.get("category", "")).lower() != category.lower():
        raise CheckpointError(f"{path}: trained on {meta.get('category')!r}, but {category!r} was asked for")
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(f"{path}: a {meta.get('kind')!r} checkpoint, but a {kind!r} model was asked for")
    try:
        model = build_model(meta)
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{sidecar(path)}: model config is incomplete or wrong ({e})") from None
    try:
        tensors = load_file(path)
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{path}: can't read the weights (truncated or corrupt file? {e})") from None
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    if missing or extra:
        raise CheckpointError(
            f"{path}: weights don't match the {meta['kind']} architecture in its config "
            f"(missing {missing[:3]}{'...' if len(missing) > 3 else ''}, unexpected {extra[:3]}{'...' if len(extra) > 3 else ''})")
    for k, v in expected.items():
        if tensors[k].shape != v.shape:
            raise CheckpointError(f"{path}: weight {k} has shape {list(tensors[k].shape)}, the config's architecture needs {list(v.shape)}")
    model.load_state_dict(tensors)
    model.eval()
    return LoadedModel(model, meta, path)
