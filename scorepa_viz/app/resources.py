"""What every session reads and nobody writes: the test shapes and the models, and one shape made ready.

`load_resources(source)` is the one loader, used by the viewer, `record` and `still`.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..checkpoint import CheckpointError, load_checkpoint
from ..configs import Source
from ..constants import CPU_NET, MAX_SAMPLES
from ..data.dataset import collate
from ..data.h5format import ShapeFile
from ..data.process import ShapeRecord
from ..geometry import apply_pose7
from ..metrics import assembly_metrics
from ..model import EDGE_PRECISIONS, Condition, ModelConfig, ScoreNet
from .. import paths
from ..palette import part_colors
from ..samplers import SamplerConfig
from .trace import ShapeTruth
from .scene.nodes import PartGeometry

# The network used when no checkpoint exists yet (clearly labelled UNTRAINED in the GUI).
UNTRAINED_CONFIG = ModelConfig(**CPU_NET)


@dataclass
class Resources:
    """What all sessions share, read-only: the test shapes and the models.

    shapes: anything with len() and [i] -> ShapeRecord (a ShapeFile, or a list in tests).
    """

    category: str
    shapes: Sequence[ShapeRecord]
    model: ScoreNet
    model_label: str
    bglobal: torch.nn.Module | None = None
    max_fps: float = 30.0
    default_k: int = 4
    sampler: SamplerConfig | None = None  # a new tab's knobs (default: SamplerConfig.for_category)
    read_lock: threading.Lock = field(default_factory=threading.Lock)  # h5py reads from many client threads

    def record(self, i: int) -> ShapeRecord:
        with self.read_lock:
            return self.shapes[i]

    def initial_config(self) -> SamplerConfig:
        return self.sampler if self.sampler is not None else SamplerConfig.for_category(self.category)

    def check_shape(self, index: int, flag: str = "--shape") -> None:
        """ValueError (one line) unless `index` names one of the shapes."""
        if not 0 <= index < len(self.shapes):
            raise ValueError(f"{flag} must be in [0, {len(self.shapes) - 1}], got {index}")

    def part_counts(self) -> list[int]:
        """Parts of every shape (a file's headers only; [] when they can't be read: loading a shape says why)."""
        with self.read_lock:
            try:
                counts = getattr(self.shapes, "part_counts", None)
                return list(counts()) if counts is not None else [int(r.num_parts) for r in self.shapes]
            except Exception:
                return []

    @property
    def has_meshes(self) -> bool:
        """Whether the shapes come with meshes (the first one says; an unreadable one: no, and loading it reports why)."""
        try:
            return self.record(0).meshes is not None
        except Exception:
            return False

    @property
    def untrained(self) -> bool:
        return "UNTRAINED" in self.model_label


def untrained_model(seed: int = 0) -> ScoreNet:
    """A deterministic, untrained ScoreNet of UNTRAINED_CONFIG, in eval mode."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = ScoreNet(UNTRAINED_CONFIG)
    return model.eval()


def load_models(category: str, checkpoint: str | os.PathLike | None, bglobal_checkpoint: str | os.PathLike | None):
    """(score model, its GUI label, B-Global or None, notes for the terminal).

    An explicitly given checkpoint that is missing or does not match raises CheckpointError; a missing
    default checkpoint falls back to an UNTRAINED network, a missing default B-Global is skipped.
    """
    notes = []
    path = Path(checkpoint) if checkpoint is not None else paths.default_checkpoint(category)
    if checkpoint is None and not path.exists():
        model = untrained_model()
        label = f"⚠ **UNTRAINED model** — no checkpoint at `{path}`; assemblies will not converge."
        notes.append(f"warning: no checkpoint at {path}: using an UNTRAINED model (train one, or pass --checkpoint)")
    else:
        loaded = load_checkpoint(path, category=category, kind="score")
        model = loaded.model
        steps = loaded.meta.get("training", {}).get("steps")
        label = f"Model: `{path.name}`" + (f" · {steps} training steps" if steps is not None else "")
        source = loaded.meta.get("provenance", {}).get("source")
        if source:  # e.g. the paper's own pretrained model, brought in by import-official
            label += f" · {source} (`{loaded.meta['provenance'].get('file', '?')}`)"

    bglobal = None
    bg_path = (Path(bglobal_checkpoint) if bglobal_checkpoint is not None
               else paths.default_checkpoint(category, "bglobal"))
    if bglobal_checkpoint is not None or bg_path.exists():
        try:
            bglobal = load_checkpoint(bg_path, category=category, kind="bglobal").model
            label += f"\n\nB-Global: `{bg_path.name}`"
        except CheckpointError:
            if bglobal_checkpoint is not None:
                raise
            notes.append(f"warning: B-Global checkpoint {bg_path} can't be used; showing no baseline")
    return model, label, bglobal, notes


def load_resources(source: Source = Source(), *, shapes: Sequence[ShapeRecord] | None = None, samples: int = 4,
                   max_fps: float = 30.0, sampler: SamplerConfig | None = None) -> Resources:
    """The test split (or `source.data`, or `shapes`) and the models of `source.category`; prints the notes.

    sampler: the knobs a new tab starts from (default: the category's). The score network runs at
    `source.precision` (`ScoreNet.set_edge_precision`).
    Raises DatasetError / CheckpointError (ValueError subclasses) with a clear message on bad inputs.
    """
    if source.precision not in EDGE_PRECISIONS:
        raise ValueError(f"--precision must be one of {tuple(EDGE_PRECISIONS)}, got {source.precision!r}")
    category = source.category
    if shapes is None:
        data = source.data
        shapes = ShapeFile(data if data is not None else paths.test_split(category), category=category)
    model, label, bglobal, notes = load_models(category, source.checkpoint, source.bglobal_checkpoint)
    for note in notes:
        print(note, flush=True)
    if source.precision != "fp32":
        model.set_edge_precision(source.precision)
    return Resources(category, shapes, model, label, bglobal, max_fps=max_fps,
                     default_k=int(min(max(samples, 1), MAX_SAMPLES)), sampler=sampler)


@dataclass
class PreparedShape:
    """One test shape, ready to sample: tensors (1, P, ...), its condition, its drawing.

    part_pcs (1, P, N, 3); instance (1, P, 20); valid (1, P) bool; cond: the model's Condition for
    this one shape (repeat it to K); gt_pose7 (P, 7) numpy; bglobal_pose7 (P, 7) numpy or None.
    """

    index: int
    record: ShapeRecord
    part_pcs: torch.Tensor
    instance: torch.Tensor
    valid: torch.Tensor
    cond: Condition
    truth: ShapeTruth
    geoms: list[PartGeometry]
    colors: np.ndarray
    gt_pose7: np.ndarray
    ground_y: float  # just under the ground-truth assembly
    label_y: float  # just over it
    bglobal_pose7: np.ndarray | None = None
    bglobal_text: str = ""

    @property
    def num_parts(self) -> int:
        return self.part_pcs.shape[1]

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) the bounding box of the assembled ground truth (its real parts), around its origin."""
        pts = apply_pose7(torch.as_tensor(self.gt_pose7, dtype=torch.float32), self.part_pcs[0].float())  # (P, N, 3)
        pts = pts[self.valid[0]].reshape(-1, 3).numpy()
        return pts.min(0).astype(np.float64), pts.max(0).astype(np.float64)


def prepare_shape(res: Resources, index: int) -> PreparedShape:
    """Read shape `index`, collate it, and compute everything that depends only on its parts."""
    rec = res.record(index)
    batch = collate([rec])
    P = batch.part_pcs.shape[1]
    order = batch.order[0].tolist()  # record part index at each slot (identity without shuffling)
    truth = ShapeTruth(batch.part_pcs[0], batch.poses7[0], batch.geo_part_ids[0], batch.contact_points[0], batch.valid[0],
                       batch.sym[0])
    meshes = rec.meshes
    geoms = [PartGeometry(batch.part_pcs[0, p].numpy(), meshes[order[p]] if meshes is not None else None)
             for p in range(P)]
    with torch.inference_mode():
        cond = res.model.condition(batch.part_pcs, batch.instance, batch.valid)
    assembled = apply_pose7(batch.poses7[0], batch.part_pcs[0])  # (P, N, 3)
    shape = PreparedShape(
        index, rec, batch.part_pcs, batch.instance, batch.valid, cond, truth, geoms,
        part_colors(batch.geo_part_ids[0].numpy()), batch.poses7[0].numpy(),
        ground_y=float(assembled[..., 1].min()) - 0.02, label_y=float(assembled[..., 1].max()) + 0.08,
    )
    if res.bglobal is not None:
        with torch.inference_mode():
            pred = res.bglobal.predict(batch.part_pcs, batch.instance, batch.valid)[0]  # (P, 7)
        m = assembly_metrics(truth.part_pcs, pred[None], truth.gt_pose7, truth.geo_part_ids,
                             truth.contact_points, truth.valid, with_diversity=False, sym=truth.sym)
        pa = float(m.part_correct.sum()) / max(m.n_parts, 1)
        shape.bglobal_pose7 = pred.numpy()
        shape.bglobal_text = f"B-Global (deterministic)\nSCD {float(m.scd[0]):.4f}\nPA {100 * pa:.0f}% · CA {100 * float(m.ca[0]):.0f}%"
    return shape
