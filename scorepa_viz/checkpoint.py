"""Checkpoints: safetensors weights plus a JSON sidecar (`<name>.json`); loading never unpickles.

The JSON holds: format, kind ("score" or "bglobal"), category, model sizes, the SDE, data provenance,
training steps and time, and the validation / evaluation metrics.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from .atomic import atomic_paths, write_text
from .baselines import BGlobal, BGlobalConfig
from .model import GRAPHS, INSTANCE_LABELS, NETS, ModelConfig, ScoreNet
from .sde import VESDE

FORMAT = "scorepa-viz-checkpoint/1"
MAX_JSON_BYTES = 16 << 20  # a config is a few KB; a bigger "JSON" is not ours and is not read whole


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
    """Write weights to <path> (.safetensors) and meta + config to <path>.json, atomically, together.

    Both go to temporary files first; the weights are re-read and checked against the model, and
    only then are both renamed into place, so a failure (a full disk, a signal) leaves the previous
    checkpoint whole.
    """
    path = Path(path)
    if isinstance(model, ScoreNet):
        full = {"kind": "score", "model": model.config.to_dict(), "sde": {"sigma": model.sde.sigma, "T": model.sde.T}}
    elif isinstance(model, BGlobal):
        full = {"kind": "bglobal", "model": model.config.to_dict()}
    else:
        raise TypeError(f"can't checkpoint a {type(model).__name__}")
    full = {"format": FORMAT, **meta, **full}
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    shapes = {k: list(v.shape) for k, v in tensors.items()}

    def verify(weights: Path, _config: Path) -> None:
        if header_shapes(weights) != shapes:
            raise CheckpointError(f"{path}: the weights written don't read back as written")

    with atomic_paths(path, sidecar(path), verify=verify) as (tmp_weights, tmp_json):
        save_file(tensors, tmp_weights)
        tmp_json.write_text(json.dumps(full, indent=2, sort_keys=True) + "\n")


def update_checkpoint_meta(path: str | os.PathLike, **updates) -> None:
    """Merge keys into a checkpoint's JSON sidecar (e.g. evaluation results), atomically."""
    meta = read_meta(path)
    meta.update(updates)
    write_text(sidecar(path), json.dumps(meta, indent=2, sort_keys=True) + "\n")


def read_meta(path: str | os.PathLike) -> dict:
    """The checkpoint's JSON, checked against the config schema (`check_meta`) before anything is built."""
    path = Path(path)
    js = sidecar(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    if path.is_dir():
        inside = sorted(p.name for p in path.glob("*.safetensors"))
        hint = f" (it holds {', '.join(inside[:3])}{' ...' if len(inside) > 3 else ''})" if inside else ""
        raise CheckpointError(f"{path}: is a folder; give the checkpoint's .safetensors file{hint}")
    if not js.exists():
        raise CheckpointError(f"{path}: its config {js.name} is missing (a checkpoint is the .safetensors plus its .json)")
    if js.stat().st_size > MAX_JSON_BYTES:
        raise CheckpointError(f"{js}: {js.stat().st_size} bytes, too big to be a checkpoint config")
    try:
        meta = json.loads(js.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{js}: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{js}: holds a JSON {type(meta).__name__}, not a checkpoint config (an object)")
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{js}: not a scorepa-viz checkpoint (format {meta.get('format')!r})")
    check_meta(meta, js)
    return meta


# -- the config schema: every field's type and range, checked before a tensor is allocated ----------
# Upper bounds are far above any sensible network and only stop a crafted file from building a huge
# one; the real bound is the weights file's header (`check_against_header`).
_INT = {"feat_len": (2, 1 << 16), "instance_dim": (1, 1 << 10), "num_edgeconv": (1, 64),
        "encoder_points": (1, 1 << 20), "heads": (1, 1 << 10), "attention_layers": (1, 64)}
_CHOICES = {"graph": GRAPHS, "instance_label": INSTANCE_LABELS, "net": NETS}
_SCHEMA_FIELDS = {"score": ("feat_len", "pointnet_channels", "instance_dim", "num_edgeconv", "fourier_scale",
                            "encoder_points", "graph", "instance_label", "net", "heads", "attention_layers",
                            "relative_bias", "relative_values"),
                  "bglobal": ("feat_len", "pointnet_channels", "instance_dim", "encoder_points", "instance_label")}
_REQUIRED = ("feat_len", "pointnet_channels", "instance_dim", "encoder_points")  # the rest have legacy defaults
MAX_CHANNELS = 1 << 14
MAX_LAYERS = 32


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def check_meta(meta: dict, where: str | os.PathLike) -> None:
    """Raise CheckpointError (one line) unless kind, model and sde have the right types and ranges."""
    kind = meta.get("kind")
    if kind not in _SCHEMA_FIELDS:
        raise CheckpointError(f"{where}: unknown checkpoint kind {kind!r}; expected 'score' or 'bglobal'")
    if "category" in meta and not isinstance(meta["category"], str):
        raise CheckpointError(f"{where}: category must be a string, got {meta['category']!r}")
    model = meta.get("model")
    if not isinstance(model, dict):
        raise CheckpointError(f"{where}: 'model' must be an object of network sizes, got {_short(model)}")
    allowed = _SCHEMA_FIELDS[kind]
    unknown = sorted(set(model) - set(allowed))
    if unknown:
        raise CheckpointError(f"{where}: unknown {kind} model field(s) {', '.join(unknown)}")
    missing = [k for k in _REQUIRED if k not in model]
    if missing:
        raise CheckpointError(f"{where}: model config lacks {', '.join(missing)}")
    for name, value in model.items():
        bad = _field_error(name, value)
        if bad:
            raise CheckpointError(f"{where}: model.{name} {bad}")
    if kind == "score":
        if model["feat_len"] % 2:
            raise CheckpointError(f"{where}: model.feat_len must be even (sin and cos halves of the time code), "
                                  f"got {model['feat_len']}")
        sde = meta.get("sde", {})
        if not isinstance(sde, dict):
            raise CheckpointError(f"{where}: 'sde' must be an object, got {_short(sde)}")
        unknown = sorted(set(sde) - {"sigma", "T"})
        if unknown:
            raise CheckpointError(f"{where}: unknown sde field(s) {', '.join(unknown)}")
        # sigma > 1: sigma_t = sqrt((sigma^2t - 1) / (2 ln sigma)) is no noise scale otherwise
        if "sigma" in sde and not (_is_number(sde["sigma"]) and sde["sigma"] > 1):
            raise CheckpointError(f"{where}: sde.sigma must be a number > 1, got {_short(sde['sigma'])}")
        if "T" in sde and not (_is_number(sde["T"]) and sde["T"] > 0):
            raise CheckpointError(f"{where}: sde.T must be a number > 0, got {_short(sde['T'])}")


def _field_error(name: str, value) -> str | None:
    if name in _INT:
        low, high = _INT[name]
        if not _is_int(value) or not low <= value <= high:
            return f"must be an integer in [{low}, {high}], got {_short(value)}"
    elif name == "pointnet_channels":
        if (not isinstance(value, list) or not 1 <= len(value) <= MAX_LAYERS
                or not all(_is_int(c) and 1 <= c <= MAX_CHANNELS for c in value)):
            return f"must be a list of 1 to {MAX_LAYERS} integers in [1, {MAX_CHANNELS}], got {_short(value)}"
    elif name == "fourier_scale":
        if not (_is_number(value) and value > 0):
            return f"must be a number > 0, got {_short(value)}"
    elif name in _CHOICES:
        if value not in _CHOICES[name]:
            return f"must be one of {', '.join(_CHOICES[name])}, got {_short(value)}"
    elif name in ("relative_bias", "relative_values"):
        if not isinstance(value, bool):
            return f"must be true or false, got {_short(value)}"
    return None


def _short(value) -> str:
    text = json.dumps(value) if not isinstance(value, float) or math.isfinite(value) else str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def header_shapes(path: str | os.PathLike) -> dict[str, list[int]]:
    """Tensor name -> shape from a safetensors file's header, without reading the tensors."""
    with safe_open(str(path), framework="pt") as f:
        return {k: list(f.get_slice(k).get_shape()) for k in f.keys()}


def check_against_header(path: Path, meta: dict) -> None:
    """The config's architecture, built on the meta device (no memory), must have exactly the
    tensors the weights file's header lists, with the same shapes."""
    try:
        stored = header_shapes(path)
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{path}: can't read the weights (truncated or corrupt file? {e})") from None
    with torch.device("meta"):
        expected = {k: list(v.shape) for k, v in build_model(meta).state_dict().items()}
    missing = sorted(set(expected) - set(stored))
    extra = sorted(set(stored) - set(expected))
    if missing or extra:
        raise CheckpointError(
            f"{path}: weights don't match the {meta['kind']} architecture in its config "
            f"(missing {missing[:3]}{'...' if len(missing) > 3 else ''}, unexpected {extra[:3]}{'...' if len(extra) > 3 else ''})")
    for k, shape in expected.items():
        if stored[k] != shape:
            raise CheckpointError(f"{path}: weight {k} has shape {stored[k]}, the config's architecture needs {shape} "
                                  f"(is the config's model section from another checkpoint?)")


def build_model(meta: dict) -> torch.nn.Module:
    kind = meta.get("kind")
    if kind == "score":
        return ScoreNet(ModelConfig.from_dict(meta["model"]), VESDE(**meta.get("sde", {})))
    if kind == "bglobal":
        return BGlobal(BGlobalConfig.from_dict(meta["model"]))
    raise CheckpointError(f"unknown checkpoint kind {kind!r}")


def load_checkpoint(path: str | os.PathLike, category: str | None = None, kind: str | None = None) -> LoadedModel:
    """Load and validate a checkpoint; category / kind, when given, must match what it was trained for.

    Order: the JSON schema, then the weights header against the architecture (both before any
    allocation), then the tensors, which must be finite.
    """
    path = Path(path)
    meta = read_meta(path)
    if category is not None and str(meta.get("category", "")).lower() != category.lower():
        raise CheckpointError(f"{path}: trained on {meta.get('category')!r}, but {category!r} was asked for")
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(f"{path}: a {meta.get('kind')!r} checkpoint, but a {kind!r} model was asked for")
    try:
        check_against_header(path, meta)
        model = build_model(meta)
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, CheckpointError):
            raise
        raise CheckpointError(f"{sidecar(path)}: model config is incomplete or wrong ({e})") from None
    try:
        tensors = load_file(path)
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{path}: can't read the weights (truncated or corrupt file? {e})") from None
    for k, v in tensors.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise CheckpointError(f"{path}: weight {k} holds NaN or infinite values (a diverged or damaged run)")
    expected = model.state_dict()
    for k, v in expected.items():
        if tensors[k].is_floating_point() != v.is_floating_point():
            raise CheckpointError(f"{path}: weight {k} is {tensors[k].dtype}, the architecture needs {v.dtype}")
    model.load_state_dict(tensors)
    model.eval()
    return LoadedModel(model, meta, path)
