"""The official Score-PA implementation's trained models (J-F-Cheng/Score-PA_Score-based-3D-Part-Assembly).

Its `pretrained_models/{chair,table,lamp}.pth` are plain `torch.save(network.state_dict())` files of
its `Network` class, which computes the same function as our `ScoreNet` with
`ModelConfig(pointnet_channels=(64, 64, 64, 128, 1024), encoder_points=1000, graph="official",
instance_label="official")` and `feat_len` its constructor argument (256 in the paper). Only the
key names differ; `official_pairs` is the whole mapping. Files are read with
`torch.load(weights_only=True)`: tensors and containers only, nothing a pickle could run.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import re
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import torch
import tyro

from .atomic import atomic_path, check_output_path
from .checkpoint import load_checkpoint, save_checkpoint
from .constants import Category
from .model import ModelConfig, ScoreNet
from .paths import default_checkpoint
from .sde import VESDE

OFFICIAL_POINTNET = (64, 64, 64, 128, 1024)  # MLP2.conv1..conv5, fixed in the official code
OFFICIAL_POINTS = 1000  # the official encoder max-pools over all 1000 points of a DGL part cloud
OFFICIAL_INSTANCE_DIM = 20  # Network.instance_label_dim
OFFICIAL_EDGECONVS = 3
POSE_DIM = 6  # Network(input_dim=6): translation xyz then Euler xyz

_LINEAR = ("weight", "bias")
_BATCHNORM = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


class OfficialImportError(ValueError):
    """A file that is not the official Network's state dict; the one-line message names the key."""


class OfficialExportError(ValueError):
    """A model the official Network can't represent."""


def official_pairs(num_convs: int = OFFICIAL_EDGECONVS) -> list[tuple[str, str]]:
    """(official key, our key) for every entry of the official Network's state dict, in its order.

    EdgeConv(self.mlpK) registers the same Sequential a second time as `convK.nn`, and
    `state_dict()` does not de-duplicate shared modules, so each EdgeConv weight is stored under
    both `mlpK.*` and `convK.nn.*`: two official keys map to one of ours.
    """
    enc, pointnet = "cloud_point_encoder", "part_encoder.point_mlp"
    pairs = []
    for k in range(len(OFFICIAL_POINTNET)):  # our point_mlp is (Conv1d, BatchNorm1d, ReLU) triples
        pairs += [(f"{enc}.conv{k + 1}.{p}", f"{pointnet}.{3 * k}.{p}") for p in _LINEAR]
    for k in range(len(OFFICIAL_POINTNET)):
        pairs += [(f"{enc}.bn{k + 1}.{p}", f"{pointnet}.{3 * k + 1}.{p}") for p in _BATCHNORM]
    pairs += [(f"{enc}.mlp1.{p}", f"part_encoder.head.0.{p}") for p in _LINEAR]
    pairs += [(f"{enc}.bn6.{p}", f"part_encoder.head.1.{p}") for p in _BATCHNORM]
    pairs += [(f"x_encoder.{p}", f"pose_encoder.{p}") for p in _LINEAR]
    for k in range(num_convs):
        for prefix in (f"mlp{k + 1}", f"conv{k + 1}.nn"):
            for idx, lin in ((0, "lin1"), (2, "lin2")):  # Sequential(Linear, ReLU, Linear)
                pairs += [(f"{prefix}.{idx}.{p}", f"convs.{k}.{lin}.{p}") for p in _LINEAR]
    pairs += [("t_embed.0.W", "time_embed.0.W")]  # an nn.Parameter(requires_grad=False) there, a buffer here
    pairs += [(f"t_embed.1.{p}", f"time_embed.1.{p}") for p in _LINEAR]
    return pairs


def official_config(feat_len: int = 256) -> ModelConfig:
    """Our config of the official Network(conf) with conf.feat_len = feat_len."""
    return ModelConfig(feat_len=feat_len, pointnet_channels=OFFICIAL_POINTNET, instance_dim=OFFICIAL_INSTANCE_DIM,
                       num_edgeconv=OFFICIAL_EDGECONVS, encoder_points=OFFICIAL_POINTS, graph="official",
                       instance_label="official")


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    """torch.load(weights_only=True) -> the state dict, or OfficialImportError in one line (with the full path)."""
    if path.is_dir():
        raise OfficialImportError(f"{path}: is a folder; give the official model's .pth file")
    not_torch = _not_a_torch_file(path)
    if not_torch:
        raise OfficialImportError(f"{path}: not a PyTorch model file (one that torch.save writes); {not_torch}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        glob = re.search(r"GLOBAL (\S+)", str(e))
        why = f"it needs {glob.group(1)}, which a weights-only load never runs" if glob else "not a torch.save file"
        raise OfficialImportError(f"{path}: not a plain state dict of tensors ({why})") from None
    except Exception:  # a truncated file fails anywhere inside the unpickler (IndexError, EOFError...)
        raise OfficialImportError(f"{path}: a PyTorch file that can't be read to its end (truncated or damaged?)") from None
    if not isinstance(obj, Mapping):
        raise OfficialImportError(f"{path}: holds a {type(obj).__name__}, not a state dict (a dict of tensors)")
    for k, v in obj.items():
        if not isinstance(k, str) or not isinstance(v, torch.Tensor):
            raise OfficialImportError(f"{path}: entry {k!r} is a {type(v).__name__}, not a tensor; not a state dict")
    return dict(obj)


def _not_a_torch_file(path: Path) -> str:
    """Why `path` can't be a torch.save file, from its first bytes ("" when it may be one).

    torch.save writes a zip archive (since torch 1.6) or, in the legacy format, a pickle, whose
    first byte is the PROTO opcode 0x80.
    """
    with open(path, "rb") as f:
        head = f.read(512)
    if not head:
        return "it is empty"
    if head.startswith(b"PK\x03\x04") or head[:1] == b"\x80":
        return ""
    try:
        head.decode("utf-8")
        return "it is a text file"
    except UnicodeDecodeError:
        return "its first bytes are neither a zip archive nor a pickle"


def _feat_len(sd: dict[str, torch.Tensor], name: str) -> int:
    """The official constructor's feat_len, read off x_encoder.weight: (feat_len, 6)."""
    w = sd.get("x_encoder.weight")
    if w is None:
        raise OfficialImportError(f"{name}: missing key 'x_encoder.weight' (not the official Score-PA Network)")
    if w.dim() != 2 or w.shape[1] != POSE_DIM or w.shape[0] < 2 or w.shape[0] % 2:
        raise OfficialImportError(f"{name}: key 'x_encoder.weight' has shape {list(w.shape)}, "
                                  f"expected [feat_len, {POSE_DIM}] with an even feat_len")
    return int(w.shape[0])


def import_official(path: str | os.PathLike, category: str, sde: VESDE = VESDE()) -> tuple[ScoreNet, dict]:
    """An official `.pth` -> (our ScoreNet in eval mode, checkpoint meta for `save_checkpoint`).

    sde: the official run's --sigma (25, its default, for the shipped models).
    Every key must be there with the official shape, and nothing else: OfficialImportError otherwise.
    """
    path = Path(path)
    name = str(path)
    if path.is_dir():
        raise OfficialImportError(f"{path}: is a folder; give the official model's .pth file")
    if not path.is_file():
        raise OfficialImportError(f"{path}: no such file")
    sd = _load_tensors(path)
    model = ScoreNet(official_config(_feat_len(sd, name)), sde)
    ours = model.state_dict()
    pairs = official_pairs()
    expected = [off for off, _ in pairs]
    missing = [k for k in expected if k not in sd]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise OfficialImportError(f"{name}: missing key {missing[0]!r}{more} (not the official Score-PA Network)")
    unexpected = sorted(set(sd) - set(expected))
    if unexpected:
        more = f" and {len(unexpected) - 1} more" if len(unexpected) > 1 else ""
        raise OfficialImportError(f"{name}: unexpected key {unexpected[0]!r}{more} (not the official Score-PA Network)")
    tensors: dict[str, torch.Tensor] = {}
    for off, our in pairs:
        v, want = sd[off], ours[our]
        if v.shape != want.shape:
            raise OfficialImportError(f"{name}: key {off!r} has shape {list(v.shape)}, "
                                      f"feat_len {model.config.feat_len} needs {list(want.shape)}")
        if v.is_floating_point() != want.is_floating_point():
            raise OfficialImportError(f"{name}: key {off!r} has dtype {v.dtype}, expected {want.dtype}")
        if our in tensors:  # the convK.nn alias of mlpK: one shared module in the official Network
            if not torch.equal(tensors[our], v):
                first = next(o for o, u in pairs if u == our)
                raise OfficialImportError(f"{name}: key {off!r} differs from {first!r}; the official Network stores "
                                          "one module under both names")
            continue
        tensors[our] = v
    model.load_state_dict(tensors, strict=True)
    model.eval()
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    meta = {"category": category.lower(),
            "provenance": {"source": "official Score-PA", "file": path.name, "sha256": digest}}
    return model, meta


def _verify_export(entries: int):
    """A check that the written file loads weights-only with every entry (before it replaces anything)."""
    def verify(tmp: Path) -> None:
        if len(torch.load(tmp, map_location="cpu", weights_only=True, mmap=True)) != entries:
            raise OfficialExportError(f"{tmp.name}: the written state dict does not read back whole")
    return verify


def export_official(model: torch.nn.Module, path: str | os.PathLike) -> dict:
    """Write model as a state dict the official Network loads (`load_state_dict(torch.load(path))`).

    Returns the official test.py flags the file needs ({"feat_len": ..., "sigma": ...}): the official
    code takes both on its command line and the file does not store them.
    """
    if not isinstance(model, ScoreNet):
        raise OfficialExportError(f"only a Score-PA score network can be exported, not a {type(model).__name__}")
    c = model.config
    wrong = [f"{field}={got!r} (official: {want!r})" for field, got, want in (
        ("net", c.net, "edgeconv"), ("graph", c.graph, "official"), ("instance_label", c.instance_label, "official"),
        ("pointnet_channels", tuple(c.pointnet_channels), OFFICIAL_POINTNET),
        ("instance_dim", c.instance_dim, OFFICIAL_INSTANCE_DIM), ("num_edgeconv", c.num_edgeconv, OFFICIAL_EDGECONVS),
        ("encoder_points", c.encoder_points, OFFICIAL_POINTS)) if got != want]
    if c.feat_len % 2:
        wrong.append(f"feat_len={c.feat_len} (the official time embedding needs an even feat_len)")
    if wrong:
        raise OfficialExportError("the official Network can't represent this model: " + ", ".join(wrong))
    sd = model.state_dict()
    shared: dict[str, torch.Tensor] = {}  # mlpK and convK.nn share storage, as in a file the official code saved
    out = OrderedDict()
    for off, our in official_pairs():
        if our not in shared:
            shared[our] = sd[our].detach().cpu().clone().contiguous()
        out[off] = shared[our]
    path = check_output_path(path)
    with atomic_path(path, verify=_verify_export(len(out))) as tmp:
        torch.save(out, tmp)
    return {"feat_len": c.feat_len, "sigma": model.sde.sigma}


# -- the commands (scorepa-viz import-official / export-official) ---------------------------------
@dataclass(frozen=True)
class ImportOfficialConfig:
    """Convert a model of the official Score-PA code (pretrained_models/<category>.pth) to our checkpoint."""

    path: tyro.conf.Positional[Path]  # the official .pth, a plain state dict of its `Network` (loaded weights-only: no pickled code runs).
    category: Category  # chair, table or lamp: what the model was trained on.
    out: Optional[Path] = None  # the checkpoint to write (default: checkpoints/<category>_official.safetensors).


def import_official_file(config: ImportOfficialConfig) -> Path:
    """Write the official model as our checkpoint; returns its path."""
    out = config.out if config.out is not None else default_checkpoint(config.category, "official")
    check_output_path(out)
    model, meta = import_official(config.path, config.category)
    save_checkpoint(out, model, meta)
    print(f"wrote {out} (feat_len {model.config.feat_len}, sha256 {meta['provenance']['sha256'][:12]}...)")
    return out


@dataclass(frozen=True)
class ExportOfficialConfig:
    """Write a Score-PA checkpoint as a state dict the official code's `Network` loads."""

    checkpoint: tyro.conf.Positional[Path]  # our .safetensors checkpoint (graph and instance label "official", the paper's encoder).
    out: Path  # the .pth to write.


def export_official_file(config: ExportOfficialConfig) -> Path:
    """Write the checkpoint's network in the official layout; returns the path written."""
    check_output_path(config.out)
    flags = export_official(load_checkpoint(config.checkpoint, kind="score").model, config.out)
    print(f"wrote {config.out}; the official test.py loads it with --model_dir {config.out} "
          + " ".join(f"--{k} {v:g}" for k, v in flags.items()))
    return config.out
