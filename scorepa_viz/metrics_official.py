"""The official Score-PA test protocol, quirks included: SCD, PA, CA, QDS and WQDS as the authors' code
computes them (Score-PA `test.py`, `test_every_batch.py`, `model_score_based.py`, `utils.py`; the match
ids of DGL's `data_dynamic.py`), so that our predictions can be put beside the paper's numbers.

`scorepa_viz.metrics` is our own protocol (padding masked out, matched poses everywhere, per-shape
best of K); this module reproduces the official one on the same predictions. Each deviation of the
official code from the paper's definitions is kept on purpose and marked "quirk:" where it happens.
Two things cannot be reproduced bit for bit and are said so: the equivalent-part matching draws its
100-point subsample from a `torch.Generator` (the official code uses Python's unseeded-per-call
`random.sample`), and we compute in float64 where the official code runs float32 on the GPU.

Poses are 7-D, translation then quaternion wxyz, p' = R p + t, as everywhere in scorepa_viz.
Distances are squared Euclidean. Torch, numpy and scipy; no file I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .constants import MAX_PARTS
from .metrics import MetricTotals, qds_wqds

__all__ = [
    "MAX_PARTS",
    "MATCH_POINTS",
    "MAX_MATCH_GROUP",
    "THRESHOLD",
    "QDS_TAU",
    "BATCH_SIZE",
    "REFLECTIONS",
    "qrot",
    "official_match_ids",
    "padded_shape_chamfer",
    "contact_correct",
    "OfficialBatchMetrics",
    "official_batch_metrics",
    "OfficialTotals",
]

# data_dynamic pads every shape to MAX_PARTS (20) parts and drops shapes with more.
MATCH_POINTS = 100  # linear_assignment: random.sample(range(1000), 100) points per part
MATCH_ID_RANGE = 58  # data_dynamic relabels geo ids 1..57 only
MAX_MATCH_GROUP = 9  # test_every_batch matches match ids 1..9 only
THRESHOLD = 0.01  # PA (part chamfer) and CA (contact squared distance), both strict <
QDS_TAU = 0.5  # test.py --cdsThresh default and the scripts' CDS_T
BATCH_SIZE = 4  # scripts/test_*.sh --batch_size: CA's best of K is taken per batch of this many shapes

# quirk: get_possible_point_list overwrites sym with [1, 1, 1] and get_sym_point negates the contact
# point *in place*, so its 8 calls flip cumulatively: (0,0,0) -> (+a,+b,+c); x -> (-a,+b,+c);
# y -> (-a,-b,+c); z -> (-a,-b,-c); xy -> (+a,+b,-c); xz -> (-a,+b,+c); yz -> (-a,-b,-c);
# xyz -> (+a,+b,+c) (back to the start, so the stored point ends unchanged). 5 distinct patterns:
REFLECTIONS = torch.tensor(
    [[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0], [-1.0, -1.0, -1.0], [1.0, 1.0, -1.0]],
    dtype=torch.float64,
)


def qrot(quat: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Rotate points (..., 3) by quaternions (..., 4) wxyz, broadcasting -> (..., 3).

    v + 2 (w (u x v) + u x (u x v)), u the vector part: the official `qrot`. quirk: the quaternion
    is used as given, not normalised (a zero quaternion, the padding's pose, leaves points unmoved).
    """
    w, u = quat[..., :1], quat[..., 1:]
    u, points = torch.broadcast_tensors(u, points)
    uv = torch.linalg.cross(u, points, dim=-1)
    uuv = torch.linalg.cross(u, uv, dim=-1)
    return points + 2.0 * (w * uv + uuv)


def _place(pose7: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Points (..., N, 3) moved by poses (..., 7) -> (..., N, 3)."""
    return qrot(pose7[..., None, 3:], points) + pose7[..., None, :3]


def official_match_ids(geo_part_ids: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """DGL's match ids (B, P) long from geo ids (B, P) and valid (B, P) bool (data_dynamic `match_ids`).

    Padding is 0; geo ids 1..57 are visited in increasing order: an id held by one part becomes 0, an
    id shared by several becomes the next group number 1, 2, ... quirk: geo id 0 (DGL's and our ids
    start at 0) and ids >= 58 keep their raw value, so those groups are never matched.
    """
    out = torch.where(valid.bool(), geo_part_ids.long(), torch.zeros((), dtype=torch.long))
    for b in range(out.shape[0]):
        index = 1
        for g in range(1, MATCH_ID_RANGE):
            members = out[b] == g
            n = int(members.sum())
            if n == 1:
                out[b, members] = 0
            elif n > 1:
                out[b, members] = index
                index += 1
    return out


def _nn_sq(tree: cKDTree, query: np.ndarray) -> np.ndarray:
    return tree.query(query)[0] ** 2


def _with_origin(points: np.ndarray, padded: bool) -> np.ndarray:
    # quirk: padded parts have zero points and (for predictions) a zero pose, so they sit at the
    # origin, and the origin is a nearest-neighbour candidate whenever a shape has padding.
    return np.concatenate([points, np.zeros((1, 3))]) if padded else points


class _PaddedClouds:
    """Whole-shape clouds of several poses of one shape for the padded SCD; KD-trees built once each."""

    def __init__(self, part_pcs: torch.Tensor, pose7: torch.Tensor, valid: torch.Tensor, max_parts: int):
        # part_pcs (P, N, 3); pose7 (S, P, 7); valid (P,) bool.
        v = int(valid.sum())
        if v > max_parts:
            raise ValueError(f"a shape has {v} parts; the official loader drops shapes with more than {max_parts}")
        self.denominator = max_parts * part_pcs.shape[1]  # quirk: mean over all 20 x N padded points
        self.padded = v < max_parts
        placed = _place(pose7[:, valid], part_pcs[valid])  # (S, V, N, 3)
        self.points = [p.reshape(-1, 3).numpy() for p in placed]
        self._trees: dict[int, cKDTree] = {}

    def tree(self, s: int) -> cKDTree:
        if s not in self._trees:
            self._trees[s] = cKDTree(_with_origin(self.points[s], self.padded))
        return self._trees[s]

    def scd(self, a: int, other: "_PaddedClouds", b: int) -> float:
        # quirk: the padding's own distances are zeroed (dist * valids) but still counted in the mean.
        total = _nn_sq(other.tree(b), self.points[a]).sum() + _nn_sq(self.tree(a), other.points[b]).sum()
        return float(total) / self.denominator


def padded_shape_chamfer(part_pcs: torch.Tensor, pose_a: torch.Tensor, pose_b: torch.Tensor, valid: torch.Tensor,
                         max_parts: int = MAX_PARTS) -> float:
    """Official SCD (`get_shape_cd_loss`) of one shape placed by poses a and b (P, 7) -> float.

    part_pcs (P, N, 3) canonical points; valid (P,) bool. Chamfer between the two whole assemblies
    padded to `max_parts` parts: padding points sit at the origin, their own distances count 0, and
    the sum is divided by max_parts x N.
    """
    pcs = part_pcs.double()
    ca = _PaddedClouds(pcs, pose_a.double()[None], valid.bool(), max_parts)
    cb = _PaddedClouds(pcs, pose_b.double()[None], valid.bool(), max_parts)
    return ca.scd(0, cb, 0)


def _part_chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Chamfer of clouds a (..., N, 3) and b (..., M, 3), batch dims broadcast -> (...) float64.

    Mean nearest-neighbour squared distance both ways (`dist1.mean(1) + dist2.mean(1)`), by KD-tree.
    """
    batch = torch.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = a.expand(batch + a.shape[-2:]).reshape(-1, a.shape[-2], 3).numpy()
    b = b.expand(batch + b.shape[-2:]).reshape(-1, b.shape[-2], 3).numpy()
    out = [_nn_sq(cKDTree(y), x).mean() + _nn_sq(cKDTree(x), y).mean() for x, y in zip(a, b)]
    return torch.tensor(out, dtype=torch.float64).reshape(batch)


def contact_correct(contact_points: torch.Tensor, pred_pose7: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Official CA counts of one shape (`batch_get_contact_point_loss`) -> (correct (K,) long, n_contacts).

    contact_points (P, P, 4): flag, then the contact point on part i in part i's frame; pred_pose7
    (K, P, 7) predicted poses *in input order*. quirk: every flagged (i, j) counts, the diagonal and
    padding included (no valid mask; the data leaves both unflagged); the stored symmetry is ignored
    and the min over the 5 x 5 `REFLECTIONS` of the two points is compared with `THRESHOLD`.
    """
    cp = contact_points.double()
    i, j = torch.nonzero(cp[..., 0] != 0, as_tuple=True)  # quirk: `if contact_points[b, i, j, 0]:`
    if i.numel() == 0:
        return torch.zeros(pred_pose7.shape[0], dtype=torch.long), 0
    pose = pred_pose7.double()
    refl = REFLECTIONS.to(cp.device)
    p1 = cp[i, j, 1:][:, None, :] * refl  # (C, 5, 3)
    p2 = cp[j, i, 1:][:, None, :] * refl
    w1 = _place(pose[:, i], p1)  # (K, C, 5, 3)
    w2 = _place(pose[:, j], p2)
    d = ((w1[..., :, None, :] - w2[..., None, :, :]) ** 2).sum(-1)  # (K, C, 5, 5)
    return (d.flatten(-2).amin(-1) < THRESHOLD).sum(-1), int(i.numel())


def _match_ground_truth(part_pcs: torch.Tensor, pred: torch.Tensor, gt: torch.Tensor, match_ids: torch.Tensor,
                        generator: torch.Generator | None) -> None:
    """Permute gt (P, 7) in place inside each group of equivalent parts (test_every_batch "matching loss").

    quirk: only the ground truth is permuted (slot r gets the gt pose the Hungarian assignment gives
    predicted part r); the predictions stay in input order, and the permuted gt is kept for the next
    repeat. Groups are match ids 1..9, stopping at the first id no part has.
    """
    n = part_pcs.shape[1]
    for g in range(1, MAX_MATCH_GROUP + 1):
        members = torch.nonzero(match_ids == g).squeeze(-1)
        if members.numel() == 0:
            break
        # quirk: one random subsample of 100 of the first 1000 points, shared by the group's parts.
        # Ours comes from `generator`, so a seed reproduces it.
        pick = torch.randperm(min(n, 1000), generator=generator)[:MATCH_POINTS]
        pts = part_pcs[members][:, pick]  # (G, 100, 3)
        cost = _part_chamfer(_place(pred[members], pts)[:, None], _place(gt[members], pts)[None])  # (G pred, G gt)
        rows, cols = linear_sum_assignment(cost.numpy())
        gt[members[torch.as_tensor(rows)]] = gt[members[torch.as_tensor(cols)]].clone()


@dataclass(frozen=True)
class OfficialBatchMetrics:
    """Official per-shape numbers of a batch of B shapes with K predictions each.

    scd: (K, B) float64 padded SCD. correct_parts: (K, B) long. correct_contacts: (K, B) long.
    n_parts: (B,) long real parts. n_contacts: (B,) long flagged contact pairs.
    qds, wqds: (B,) float64 (nan when diversity was not computed).
    """

    scd: torch.Tensor
    correct_parts: torch.Tensor
    correct_contacts: torch.Tensor
    n_parts: torch.Tensor
    n_contacts: torch.Tensor
    qds: torch.Tensor
    wqds: torch.Tensor


def official_batch_metrics(
    part_pcs: torch.Tensor,
    gt_pose7: torch.Tensor,
    valid: torch.Tensor,
    geo_part_ids: torch.Tensor,
    contact_points: torch.Tensor,
    pred_pose7: torch.Tensor,
    generator: torch.Generator | None = None,
    with_diversity: bool = True,
    tau: float = QDS_TAU,
    max_parts: int = MAX_PARTS,
) -> OfficialBatchMetrics:
    """Score K predictions of B shapes as the official test code does -> OfficialBatchMetrics.

    part_pcs (B, P, N, 3) canonical points (N = 1000 in the official data); gt_pose7 (B, P, 7);
    valid (B, P) bool; geo_part_ids (B, P) int (the stored geo ids; official match ids are derived
    from them); contact_points (B, P, P, 4); pred_pose7 (K, B, P, 7) in the same part order as the
    inputs. `generator` draws the matching subsamples. `with_diversity` computes QDS / WQDS over the
    K x K padded SCDs between predictions (all N points, as the official code does).
    """
    if part_pcs.dim() != 4 or part_pcs.shape[-1] != 3:
        raise ValueError(f"part_pcs must have shape (B, P, N, 3), got {tuple(part_pcs.shape)}")
    B, P, N, _ = part_pcs.shape
    if pred_pose7.dim() != 4 or pred_pose7.shape[1:] != (B, P, 7):
        raise ValueError(f"pred_pose7 must have shape (K, {B}, {P}, 7), got {tuple(pred_pose7.shape)}")
    for name, x, shape in (("gt_pose7", gt_pose7, (B, P, 7)), ("valid", valid, (B, P)),
                           ("geo_part_ids", geo_part_ids, (B, P)), ("contact_points", contact_points, (B, P, P, 4))):
        if tuple(x.shape) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {tuple(x.shape)}")
    K = pred_pose7.shape[0]
    # float64 on the CPU: the official code runs float32 on the GPU; only ties at a threshold can differ.
    pcs, pred, gt = part_pcs.detach().cpu().double(), pred_pose7.detach().cpu().double(), gt_pose7.detach().cpu().double().clone()
    valid = valid.detach().cpu().bool()
    match_ids = official_match_ids(geo_part_ids.detach().cpu(), valid)

    scd = torch.zeros(K, B, dtype=torch.float64)
    parts = torch.zeros(K, B, dtype=torch.long)
    contacts = torch.zeros(K, B, dtype=torch.long)
    n_contacts = torch.zeros(B, dtype=torch.long)
    pred_clouds = [_PaddedClouds(pcs[b], pred[:, b], valid[b], max_parts) for b in range(B)]
    for k in range(K):  # the official repeat loop: match, then score, shape by shape
        for b in range(B):
            _match_ground_truth(pcs[b], pred[k, b], gt[b], match_ids[b], generator)
            gt_cloud = _PaddedClouds(pcs[b], gt[b][None], valid[b], max_parts)
            scd[k, b] = pred_clouds[b].scd(k, gt_cloud, 0)
            v = valid[b]
            d = _part_chamfer(_place(pred[k, b, v], pcs[b, v]), _place(gt[b, v], pcs[b, v]))  # (V,)
            parts[k, b] = int((d < THRESHOLD).sum())
    for b in range(B):
        contacts[:, b], n_contacts[b] = contact_correct(contact_points[b].detach().cpu(), pred[:, b])

    qds = torch.full((B,), math.nan, dtype=torch.float64)
    wqds = torch.full((B,), math.nan, dtype=torch.float64)
    if with_diversity:
        for b in range(B):
            # quirk: a shape without contacts has CA 0/0 = nan, set to 0 (batch_single_ca[mask_nan] = 0).
            ca = contacts[:, b].double() / n_contacts[b] if n_contacts[b] else torch.zeros(K, dtype=torch.float64)
            d = torch.zeros(K, K, dtype=torch.float64)
            for i in range(K):
                for j in range(i + 1, K):  # the padded SCD is symmetric; the diagonal is 0
                    d[i, j] = d[j, i] = pred_clouds[b].scd(i, pred_clouds[b], j)
            # shape_diversity_score: all K^2 ordered pairs; QDS counts a pair when both CAs > tau.
            qds[b], wqds[b] = qds_wqds(d, ca, tau)
    return OfficialBatchMetrics(scd, parts, contacts, valid.sum(-1), n_contacts, qds, wqds)


@dataclass
class OfficialTotals(MetricTotals):
    """Dataset totals as test.py forms them, shapes taken in the order added.

    SCD: mean over shapes of the min over K. PA: sum over shapes of the max over K of correct parts,
    over all parts. CA: quirk: the best of K is the repeat with the most correct contacts in the
    whole batch (`res_count.max(count)`), batches being `batch_size` consecutive shapes (the last
    one may be short: drop_last=False), over all contacts. QDS, WQDS: mean over shapes.
    The fields and `summary()` are those of `metrics.MetricTotals` (pa, ca in percent).
    """

    batch_size: int = BATCH_SIZE
    _open_batch: list[torch.Tensor] = field(default_factory=list)  # (K,) correct contacts per shape

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")

    def add(self, m: OfficialBatchMetrics) -> None:
        """Add the shapes of one `official_batch_metrics` result, in order."""
        for b in range(m.scd.shape[1]):
            self.n_shapes += 1
            self.scd_sum += float(m.scd[:, b].min())
            self.best_parts += int(m.correct_parts[:, b].max())
            self.n_parts += int(m.n_parts[b])
            self.n_contacts += int(m.n_contacts[b])
            if not math.isnan(float(m.qds[b])):
                self.qds.append(float(m.qds[b]))
                self.wqds.append(float(m.wqds[b]))
            self._open_batch.append(m.correct_contacts[:, b])
            if len(self._open_batch) == self.batch_size:
                self.best_contacts += self._open_best()
                self._open_batch = []

    def _open_best(self) -> int:
        return int(torch.stack(self._open_batch).sum(0).max()) if self._open_batch else 0

    def counted_contacts(self) -> int:
        return self.best_contacts + self._open_best()  # the batch still open counts too