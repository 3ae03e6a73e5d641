"""torch Dataset over a ShapeFile and a collate that pads shapes into (B, P, ...) batches."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from ..constants import INSTANCE_DIM
from ..geometry import euler_to_matrix, pose7_to_pose6
from .h5format import ShapeFile
from .process import MAX_PARTS, ShapeRecord, symmetry_of



@dataclass
class Batch:
    """A padded batch of B shapes with up to P parts.

    part_pcs (B, P, N, 3) canonical clouds; poses7 (B, P, 7) ground truth (t, q wxyz);
    poses6 (B, P, 6) ground truth (t, Euler xyz); valid (B, P) bool; instance (B, P, 20) the
    official instance label (`instance_one_hot`); geo_part_ids (B, P) (-1 on padding);
    contact_points (B, P, P, 4); order (B, P): the record's part index at each slot (-1 on padding);
    sym (B, P, 3) mirror symmetry flags of each part's canonical cloud (0 on padding).
    """

    part_pcs: torch.Tensor
    poses7: torch.Tensor
    poses6: torch.Tensor
    valid: torch.Tensor
    instance: torch.Tensor
    geo_part_ids: torch.Tensor
    contact_points: torch.Tensor
    order: torch.Tensor
    sym: torch.Tensor

    def to(self, device) -> "Batch":
        return Batch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


def stretch_shapes(batch: Batch, log_range: float, generator: torch.Generator | None = None) -> Batch:
    """Training augmentation: each shape stretched along each world axis by its own factor
    exp(U(-log_range, log_range)), with every label kept true.

    A part's assembled points are R_i p + t_i; for the stretched shape S (R_i p + t_i) =
    R_i (R_i^T S R_i p) + S t_i, so each part keeps its rotation, its translation is scaled, and its
    canonical cloud is deformed in its own frame by R_i^T S R_i. Part order, instance labels and
    equivalences are unchanged; contact points and symmetry flags, which training does not read,
    are left as they were. No rotation about the up axis: the data's shapes face one way, and the
    metrics compare poses in that frame.
    """
    B = batch.poses6.shape[0]
    scale = torch.exp((torch.rand(B, 3, generator=generator) * 2 - 1) * log_range).to(batch.poses6)  # (B, 3)
    rot = euler_to_matrix(batch.poses6[..., 3:])  # (B, P, 3, 3)
    deform = rot.transpose(-1, -2) @ (scale[:, None, :, None] * rot)  # R^T S R: (B, P, 3, 3)
    part_pcs = batch.part_pcs @ deform.transpose(-1, -2).to(batch.part_pcs)  # rows p^T -> (M p)^T
    t = batch.poses6[..., :3] * scale[:, None, :]
    return replace(batch, part_pcs=part_pcs, poses6=torch.cat([t, batch.poses6[..., 3:]], -1),
                   poses7=torch.cat([t.to(batch.poses7), batch.poses7[..., 3:]], -1))


def instance_one_hot(geo_part_ids: np.ndarray, dim: int = INSTANCE_DIM) -> np.ndarray:
    """(P,) ids -> (P, dim) the official instance label: one-hot of each part's rank among the parts
    sharing its id (in order), all zeros for a part that shares its id with no other part."""
    ids = geo_part_ids.tolist()
    out = np.zeros((len(ids), dim), dtype=np.float32)
    sizes = {g: ids.count(g) for g in set(ids)}
    seen: dict[int, int] = {}
    for i, g in enumerate(ids):
        k = seen.get(g, 0)
        seen[g] = k + 1
        if sizes[g] > 1:  # the official code skips parts without an equivalent (DGL match id 0)
            out[i, min(k, dim - 1)] = 1.0
    return out


def collate(records: list[ShapeRecord], shuffle: bool = False, generator: torch.Generator | None = None,
            num_points: int | None = None, max_parts: int | None = None) -> Batch:
    """Pad records into a Batch. shuffle: random part order per shape (the task's input is unordered).

    num_points: keep only the first N points of each cloud (points are sampled in random order).
    max_parts: pad to this many parts instead of the batch maximum.
    """
    B = len(records)
    P = max_parts or max(r.num_parts for r in records)
    N = num_points or records[0].part_pcs.shape[1]
    pcs = torch.zeros(B, P, N, 3)
    poses7 = torch.zeros(B, P, 7)
    poses7[..., 3] = 1.0  # identity quaternion on padding keeps conversions finite
    valid = torch.zeros(B, P, dtype=torch.bool)
    instance = torch.zeros(B, P, INSTANCE_DIM)
    geo = torch.full((B, P), -1, dtype=torch.long)
    contacts = torch.zeros(B, P, P, 4)
    order = torch.full((B, P), -1, dtype=torch.long)
    sym = torch.zeros(B, P, 3)
    for b, r in enumerate(records):
        n = r.num_parts
        if n > P:
            raise ValueError(f"shape {r.shape_id} has {n} parts, more than the {P} this batch allows")
        perm = torch.randperm(n, generator=generator) if shuffle else torch.arange(n)
        idx = perm.numpy()
        pcs[b, :n] = torch.from_numpy(r.part_pcs[idx, :N])
        poses7[b, :n] = torch.from_numpy(r.part_poses[idx])
        valid[b, :n] = True
        geo_b = r.geo_part_ids[idx]
        geo[b, :n] = torch.from_numpy(geo_b.astype(np.int64))
        instance[b, :n] = torch.from_numpy(instance_one_hot(geo_b))
        contacts[b, :n, :n] = torch.from_numpy(r.contact_points[idx][:, idx])
        order[b, :n] = perm
        sym[b, :n] = torch.from_numpy(symmetry_of(r)[idx])
    return Batch(pcs, poses7, pose7_to_pose6(poses7), valid, instance, geo, contacts, order, sym)


class PartDataset(torch.utils.data.Dataset):
    """Shapes of one ShapeFile; items are ShapeRecords, batched by `collate`."""

    def __init__(self, file: ShapeFile, max_parts: int = MAX_PARTS):
        self.file = file
        self.max_parts = max_parts

    def __len__(self) -> int:
        return len(self.file)

    def __getitem__(self, i: int) -> ShapeRecord:
        rec = self.file[i]
        if rec.num_parts > self.max_parts:
            raise ValueError(f"{self.file.path}: shape {rec.shape_id} has {rec.num_parts} parts; the model takes at most {self.max_parts}")
        return rec
