"""Assembly metrics of the paper (section 4.2): SCD, PA, CA, QDS and WQDS.

Conventions follow `scorepa_viz.geometry`: poses are 7-D, translation then quaternion wxyz, and a
canonical part point p lands at R p + t. Distances are *squared* Euclidean distances in the units of
the point clouds squared; the thresholds (0.01) are those of the official Score-PA / DGL code.

One shape is scored from K sampled assemblies by `assembly_metrics`; `MetricTotals` applies
minimum matching over the K samples and sums over a dataset. Geometrically equivalent parts are
matched to the ground truth (Hungarian algorithm) before every metric.

Torch, plus scipy's `linear_sum_assignment` and `cKDTree`; no file I/O. Chamfer distances of CPU
tensors that need no gradient go through KD-tree nearest-neighbour queries (O(N log M) per pair);
tensors on an accelerator or requiring grad use the dense, differentiable N x M form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from scorepa_viz.geometry import apply_pose7

__all__ = [
    "PA_THRESHOLD",
    "CA_THRESHOLD",
    "QDS_TAU",
    "chamfer",
    "match_equivalent_parts",
    "gather_poses",
    "shape_chamfer",
    "pairwise_shape_chamfer",
    "correct_parts",
    "correct_contacts",
    "contact_checks",
    "ContactChecks",
    "qds_wqds",
    "AssemblyMetrics",
    "assembly_metrics",
    "MetricsCancelled",
    "MetricTotals",
]

PA_THRESHOLD = 0.01  # part chamfer below this: the part is placed correctly (official code)
CA_THRESHOLD = 0.01  # squared distance between the two contact points of a pair (official code)
QDS_TAU = 0.5  # tau_q of the paper: CA a sample needs to count in QDS

# Entries of one block of the distance matrix in `chamfer`: 2**23 float32 = 32 MiB.
_BLOCK_ELEMENTS = 2**23


class MetricsCancelled(Exception):
    """`assembly_metrics` stopped early because its `cancelled()` hook returned True."""


def _check_cancelled(cancelled: Callable[[], bool] | None) -> None:
    if cancelled is not None and cancelled():
        raise MetricsCancelled


def _check_points(x: torch.Tensor, name: str) -> None:
    if x.dim() < 2 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., N, 3), got {tuple(x.shape)}")


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of points x (..., N, 3) over mask (..., N) bool -> (..., 3); 0 where nothing is valid."""
    w = mask.to(x.dtype)[..., None]
    return (x * w).sum(-2) / w.sum(-2).clamp_min(1.0)


def _use_kdtree(method: str, *tensors: torch.Tensor) -> bool:
    """Whether `chamfer`'s `method` picks the KD-tree path for these tensors."""
    if method not in ("auto", "dense", "kdtree"):
        raise ValueError(f"method must be 'auto', 'dense' or 'kdtree', got {method!r}")
    if method != "auto":
        return method == "kdtree"
    needs_grad = torch.is_grad_enabled() and any(t.requires_grad for t in tensors)
    return not needs_grad and all(t.device.type == "cpu" for t in tensors)


class _KdClouds:
    """The distinct clouds of points x (..., N, 3) under mask (..., N) | None, for KD-tree chamfers.

    A cloud is one element of the broadcast of x's and mask's own batch shapes (so a cloud that
    `chamfer` broadcasts against many others is stored, and its tree built, once). Holds each
    cloud's real points in float64 and builds its KD-tree on first use.
    """

    def __init__(self, x: torch.Tensor, mask: torch.Tensor | None) -> None:
        n = x.shape[-2]
        own = x.shape[:-2] if mask is None else torch.broadcast_shapes(x.shape[:-2], mask.shape[:-1])
        self.shape = own
        pts = x.detach().expand(own + (n, 3)).reshape(-1, n, 3).cpu().double().numpy()
        if mask is None:
            self.points = list(pts)
        else:
            keep = mask.detach().bool().expand(own + (n,)).reshape(-1, n).cpu().numpy()
            self.points = [p[k] for p, k in zip(pts, keep)]
        # An empty cloud gives nan, as the dense mean over no point; so does a non-finite real point.
        self.ok = [len(p) > 0 and bool(np.isfinite(p).all()) for p in self.points]
        self._trees: dict[int, cKDTree] = {}

    def __len__(self) -> int:
        return len(self.points)

    def index(self, batch: torch.Size) -> np.ndarray:
        """(prod(batch),) cloud used by each element of `batch`, which `self.shape` broadcasts to."""
        return torch.arange(len(self)).reshape(self.shape).expand(batch).reshape(-1).numpy()

    def tree(self, i: int) -> cKDTree:
        if i not in self._trees:
            self._trees[i] = cKDTree(self.points[i])
        return self._trees[i]


def _kd_pair(a: _KdClouds, i: int, b: _KdClouds, j: int) -> float:
    """Chamfer of cloud i of a and cloud j of b (float64): mean NN squared distance both ways."""
    if not (a.ok[i] and b.ok[j]):
        return math.nan
    d_ab = b.tree(j).query(a.points[i])[0]
    d_ba = a.tree(i).query(b.points[j])[0]
    return float(np.mean(d_ab * d_ab) + np.mean(d_ba * d_ba))


def _result_dtype(a: torch.Tensor, b: torch.Tensor) -> torch.dtype:
    dtype = torch.promote_types(a.dtype, b.dtype)
    return dtype if dtype.is_floating_point else torch.get_default_dtype()


def chamfer(
    a: torch.Tensor,
    b: torch.Tensor,
    a_mask: torch.Tensor | None = None,
    b_mask: torch.Tensor | None = None,
    chunk: int | None = None,
    method: str = "auto",
) -> torch.Tensor:
    """Chamfer distance between point clouds a (..., N, 3) and b (..., M, 3) -> (...).

    mean over a of min over b of |a - b|^2, plus mean over b of min over a (squared distances, the
    official code's `dist1.mean() + dist2.mean()`). Leading dimensions broadcast. `a_mask` (..., N)
    and `b_mask` (..., M) bool select the real points (False: padding, ignored); a cloud with no real
    point gives nan.

    `method`: "kdtree" answers each pair with scipy KD-tree nearest-neighbour queries in float64
    (a tree per distinct cloud: a cloud broadcast against many is indexed once), detached from
    autograd; "dense" computes the N x M distances in torch, `chunk` points of a at a time (None:
    blocks of about 32 MiB per batch), differentiable and on any device; "auto" (default) takes
    "kdtree" for CPU tensors that need no gradient, "dense" otherwise. Both agree to float rounding.
    """
    _check_points(a, "a")
    _check_points(b, "b")
    if chunk is not None and chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    batch = torch.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    n, m = a.shape[-2], b.shape[-2]
    if a_mask is not None:
        batch = torch.broadcast_shapes(batch, a_mask.shape[:-1])
    if b_mask is not None:
        batch = torch.broadcast_shapes(batch, b_mask.shape[:-1])
    if _use_kdtree(method, a, b):
        clouds_a, clouds_b = _KdClouds(a, a_mask), _KdClouds(b, b_mask)
        pairs = zip(clouds_a.index(batch).tolist(), clouds_b.index(batch).tolist())
        out = [_kd_pair(clouds_a, i, clouds_b, j) for i, j in pairs]
        return torch.tensor(out, dtype=torch.float64).reshape(batch).to(_result_dtype(a, b)).to(a.device)

    a = a.expand(batch + (n, 3))
    b = b.expand(batch + (m, 3))
    a_mask = torch.ones(batch + (n,), dtype=torch.bool, device=a.device) if a_mask is None else a_mask.expand(batch + (n,))
    b_mask = torch.ones(batch + (m,), dtype=torch.bool, device=b.device) if b_mask is None else b_mask.expand(batch + (m,))
    if chunk is None:
        chunk = max(1, _BLOCK_ELEMENTS // max(1, math.prod(batch) * m))

    # Zero the padding so that garbage (even nan) there cannot leak through the matmul below.
    a = torch.where(a_mask[..., None], a, torch.zeros((), dtype=a.dtype, device=a.device))
    b = torch.where(b_mask[..., None], b, torch.zeros((), dtype=b.dtype, device=b.device))
    # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b is one matmul, but it cancels badly far from the origin:
    # centre both clouds on a common point first.
    offset = 0.5 * (_masked_mean(a, a_mask) + _masked_mean(b, b_mask))
    a = a - offset[..., None, :]
    b = b - offset[..., None, :]
    b_t = b.transpose(-1, -2)
    # Padded points of b are infinitely far, so no min over b picks them.
    b_sq = (b * b).sum(-1).masked_fill(~b_mask, math.inf)

    a_to_b = []  # per chunk: (..., chunk) min over b
    b_to_a = torch.full(batch + (m,), math.inf, dtype=a.dtype, device=a.device)
    for start in range(0, n, chunk):
        a_c = a[..., start : start + chunk, :]
        d = a_c @ b_t  # (..., c, M)
        d.mul_(-2.0).add_((a_c * a_c).sum(-1)[..., None]).add_(b_sq[..., None, :]).clamp_min_(0.0)
        a_to_b.append(d.amin(-1))
        pad = ~a_mask[..., start : start + chunk, None]
        # In place only without autograd: amin's backward needs d as it was.
        d = d.masked_fill(pad, math.inf) if d.requires_grad else d.masked_fill_(pad, math.inf)
        b_to_a = torch.minimum(b_to_a, d.amin(-2))
    a_to_b = torch.cat(a_to_b, -1)

    def masked_avg(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return torch.where(mask, x, torch.zeros_like(x)).sum(-1) / mask.sum(-1)

    return masked_avg(a_to_b, a_mask) + masked_avg(b_to_a, b_mask)


def _check_shape_inputs(part_pcs: torch.Tensor, pose7: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """Validate part_pcs (P, N, 3), pose7 (K, P, 7), valid (P,) | None; return valid as bool (P,)."""
    if part_pcs.dim() != 3 or part_pcs.shape[-1] != 3:
        raise ValueError(f"part_pcs must have shape (P, N, 3), got {tuple(part_pcs.shape)}")
    p = part_pcs.shape[0]
    if pose7.dim() != 3 or pose7.shape[1:] != (p, 7):
        raise ValueError(f"poses must have shape (K, {p}, 7), got {tuple(pose7.shape)}")
    if valid is None:
        return torch.ones(p, dtype=torch.bool, device=part_pcs.device)
    if valid.shape != (p,):
        raise ValueError(f"valid must have shape ({p},), got {tuple(valid.shape)}")
    return valid.bool()


def _check_gt(gt_pose7: torch.Tensor, p: int) -> None:
    if gt_pose7.shape != (p, 7):
        raise ValueError(f"gt_pose7 must have shape ({p}, 7), got {tuple(gt_pose7.shape)}")


def match_equivalent_parts(
    part_pcs: torch.Tensor,
    pred_pose7: torch.Tensor,
    gt_pose7: torch.Tensor,
    geo_part_ids: torch.Tensor,
    valid: torch.Tensor | None = None,
    n_points: int = 128,
) -> torch.Tensor:
    """Match predicted to ground-truth parts inside each group of equivalent parts -> (K, P) long.

    part_pcs (P, N, 3) canonical points; pred_pose7 (K, P, 7); gt_pose7 (P, 7); geo_part_ids (P,)
    int, parts sharing an id are equivalent (identical clouds, or mirror images of one another as
    DGL's box-size criterion groups them); valid (P,) bool (None: all real). Returns
    `perm` such that slot b takes the predicted pose of part perm[k, b] (see `gather_poses`): the
    Hungarian assignment minimising sum of chamfer(part a placed by pred pose a, part b placed by gt
    pose b). Singletons and padded parts keep their own pose. The cost uses a fixed, random-free
    subsample of `n_points` points per part (evenly strided indices), which is plenty to tell parts
    apart and keeps the G x G costs cheap.
    """
    valid = _check_shape_inputs(part_pcs, pred_pose7, valid)
    p, n, _ = part_pcs.shape
    k = pred_pose7.shape[0]
    _check_gt(gt_pose7, p)
    if geo_part_ids.shape != (p,):
        raise ValueError(f"geo_part_ids must have shape ({p},), got {tuple(geo_part_ids.shape)}")

    perm = torch.arange(p, device=part_pcs.device).expand(k, p).clone()
    idx = torch.linspace(0, n - 1, min(n_points, n), device=part_pcs.device).round().long()
    sub = part_pcs[:, idx].to(pred_pose7.dtype)  # (P, n_points, 3)
    ids = geo_part_ids[valid]
    for gid in torch.unique(ids).tolist():
        members = torch.nonzero(valid & (geo_part_ids == gid)).squeeze(-1)  # (G,)
        if members.numel() < 2:
            continue
        pred_placed = apply_pose7(pred_pose7[:, members], sub[members])  # (K, G, n, 3)
        gt_placed = apply_pose7(gt_pose7[members].to(sub.dtype), sub[members])  # (G, n, 3)
        cost = chamfer(pred_placed[:, :, None], gt_placed[None, None])  # (K, G pred, G gt)
        cost = cost.detach().cpu().double().numpy()
        for s in range(k):
            rows, cols = linear_sum_assignment(cost[s])
            perm[s, members[torch.as_tensor(cols)]] = members[torch.as_tensor(rows)]
    return perm


def gather_poses(pose7: torch.Tensor, perm: torch.Tensor) -> torch.Tensor:
    """Reorder poses (K, P, 7) by perm (K, P) from `match_equivalent_parts` -> (K, P, 7)."""
    return torch.gather(pose7, 1, perm[..., None].expand(perm.shape + (pose7.shape[-1],)))


def _assemble(part_pcs: torch.Tensor, pose7: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Real parts (P, N, 3) placed by poses (..., P, 7) -> one cloud (..., V * N, 3), V real parts."""
    placed = apply_pose7(pose7[..., valid, :], part_pcs[valid].to(pose7.dtype))  # (..., V, N, 3)
    return placed.flatten(-3, -2)


def shape_chamfer(
    part_pcs: torch.Tensor, pose7: torch.Tensor, gt_pose7: torch.Tensor, valid: torch.Tensor | None = None
) -> torch.Tensor:
    """Shape Chamfer Distance (SCD) of K assemblies -> (K,) squared distance units.

    part_pcs (P, N, 3); pose7 (K, P, 7) predicted (matched) poses; gt_pose7 (P, 7); valid (P,) bool.
    Chamfer between the whole predicted and the whole ground-truth assembly, real parts only.
    Deviation: the official code averages over 20 padded parts; we mask the padding out instead,
    so the value does not depend on how many padded slots a batch happens to have.
    """
    valid = _check_shape_inputs(part_pcs, pose7, valid)
    _check_gt(gt_pose7, part_pcs.shape[0])
    return chamfer(_assemble(part_pcs, pose7, valid), _assemble(part_pcs, gt_pose7.to(pose7.dtype), valid))


def pairwise_shape_chamfer(
    part_pcs: torch.Tensor,
    pose7: torch.Tensor,
    valid: torch.Tensor | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> torch.Tensor:
    """SCD between every two of K assemblies -> (K, K), symmetric, zero diagonal.

    part_pcs (P, N, 3); pose7 (K, P, 7); valid (P,) bool. The distance D of QDS / WQDS. On the
    KD-tree path (see `chamfer`) each of the K shapes is indexed once and queried once, with the
    points of the other K - 1 shapes stacked (on every core), and `cancelled()` (None: never) is
    asked before each shape's query: raises MetricsCancelled when it is true.
    """
    valid = _check_shape_inputs(part_pcs, pose7, valid)
    k = pose7.shape[0]
    shapes = _assemble(part_pcs, pose7, valid)  # (K, V * N, 3)
    i, j = torch.triu_indices(k, k, 1, device=pose7.device)
    d = torch.zeros(k, k, dtype=shapes.dtype, device=shapes.device)
    if not i.numel():
        return d
    # Chamfer is symmetric: one evaluation per unordered pair.
    if _use_kdtree("auto", shapes):
        clouds = _KdClouds(shapes, None)
        if not all(clouds.ok):
            d_ij = [_kd_pair(clouds, a, clouds, b) for a, b in zip(i.tolist(), j.tolist())]
        else:
            # to[s, t]: mean over shape s's points of the squared distance to the nearest point of t;
            # one query of t's tree answers every s (the same numbers as one query per pair, as
            # `_kd_pair` makes them, in K calls instead of K (K - 1)).
            n = len(clouds.points[0])
            to = np.zeros((k, k))
            for t in range(k):
                _check_cancelled(cancelled)
                others = [s for s in range(k) if s != t]
                dist = clouds.tree(t).query(np.concatenate([clouds.points[s] for s in others]), workers=-1)[0]
                for r, s in enumerate(others):
                    part = dist[r * n : (r + 1) * n]
                    to[s, t] = np.mean(part * part)
            d_ij = [float(to[a, b] + to[b, a]) for a, b in zip(i.tolist(), j.tolist())]
        d_ij = torch.tensor(d_ij, dtype=torch.float64).to(d.dtype)
    else:
        _check_cancelled(cancelled)
        d_ij = chamfer(shapes[i], shapes[j])
    d[i, j] = d_ij
    d[j, i] = d_ij
    return d


def correct_parts(
    part_pcs: torch.Tensor,
    pose7: torch.Tensor,
    gt_pose7: torch.Tensor,
    valid: torch.Tensor | None = None,
    threshold: float = PA_THRESHOLD,
) -> torch.Tensor:
    """Which parts are placed correctly (Part Accuracy) -> (K, P) bool, False for padded parts.

    part_pcs (P, N, 3); pose7 (K, P, 7) matched predicted poses; gt_pose7 (P, 7); valid (P,) bool.
    A part is correct when chamfer(part by predicted pose, part by gt pose) < threshold.
    """
    valid = _check_shape_inputs(part_pcs, pose7, valid)
    _check_gt(gt_pose7, part_pcs.shape[0])
    pcs = part_pcs[valid].to(pose7.dtype)  # real parts only: padded poses may be garbage
    # (K, V): each ground-truth part is broadcast over the K samples, so its tree is built once.
    d = chamfer(apply_pose7(pose7[:, valid], pcs), apply_pose7(gt_pose7[valid].to(pose7.dtype), pcs))
    correct = torch.zeros(pose7.shape[:2], dtype=torch.bool, device=pose7.device)
    correct[:, valid] = d < threshold
    return correct


SWAP_DISTANCE = 0.05  # a misplaced part whose centre is this close to another kind of part's true centre sits in its place


def failure_modes(part_pcs: torch.Tensor, pose7: torch.Tensor, gt_pose7: torch.Tensor, geo_part_ids: torch.Tensor,
                  valid: torch.Tensor | None = None, threshold: float = PA_THRESHOLD) -> dict[str, float]:
    """How the misplaced parts of K matched assemblies (K, P, 7) of one shape are wrong.

    Each part that PA counts as misplaced is put back twice: at its true translation with its
    predicted rotation, and at its predicted translation with its true rotation. Rotation right
    (the first is within `threshold`) means the translation alone is wrong: "translation"; the
    other way round, "rotation"; neither, "both"; each alone fine but not the two together,
    "combined". "swapped" counts, among all misplaced parts, those whose centre lies within
    SWAP_DISTANCE of the true centre of a part of another kind (geo id): seat and back traded.
    Returns the counts, "parts" (K x real parts), and "translation_errors", the predicted-to-true
    centre distance of each misplaced part (shape units: its largest part extent is 1).
    """
    valid = _check_shape_inputs(part_pcs, pose7, valid)
    _check_gt(gt_pose7, part_pcs.shape[0])
    pose7, gt = pose7[:, valid].to(part_pcs.dtype), gt_pose7[valid].to(part_pcs.dtype)
    pcs, ids = part_pcs[valid], geo_part_ids[valid]
    truth = apply_pose7(gt, pcs)
    wrong = chamfer(apply_pose7(pose7, pcs), truth) >= threshold  # (K, V)
    k = pose7.shape[0]
    rot_only = torch.cat([gt[None, :, :3].expand(k, -1, -1), pose7[..., 3:]], -1)  # true place, predicted turn
    trans_only = torch.cat([pose7[..., :3], gt[None, :, 3:].expand(k, -1, -1)], -1)
    rotation_right = chamfer(apply_pose7(rot_only, pcs), truth) < threshold
    translation_right = chamfer(apply_pose7(trans_only, pcs), truth) < threshold
    centre, true_centre = pose7[..., :3], gt[:, :3]
    near = torch.cdist(centre, true_centre[None].expand(k, -1, -1)) < SWAP_DISTANCE  # (K, V, V)
    other_kind = ids[:, None] != ids[None, :]
    swapped = wrong & (near & other_kind[None]).any(-1)
    counts = {
        "parts": int(wrong.numel()), "misplaced": int(wrong.sum()),
        "translation": int((wrong & rotation_right & ~translation_right).sum()),
        "rotation": int((wrong & translation_right & ~rotation_right).sum()),
        "both": int((wrong & ~rotation_right & ~translation_right).sum()),
        "combined": int((wrong & rotation_right & translation_right).sum()),
        "swapped": int(swapped.sum()),
    }
    counts["translation_errors"] = (centre - true_centre[None]).norm(dim=-1)[wrong].tolist()
    return counts


# The 8 sign patterns of a point mirrored across any subset of its frame's axis planes.
_SIGNS = torch.tensor([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=torch.float64)


def _mirror_images(points: torch.Tensor, sym: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror images of points (C, 3) across the planes x_k = 0 in which their parts are symmetric.

    sym (C, 3): 1 where the point's part is mirror-symmetric about x_k = 0. Returns (images (C, 8, 3),
    allowed (C, 8) bool): pattern s is allowed when it flips only axes in which the part is symmetric.
    """
    signs = _SIGNS.to(points.dtype).to(points.device)  # (8, 3)
    flips = signs < 0  # (8, 3)
    allowed = ~(flips[None] & (sym[:, None, :] < 0.5)).any(-1)  # (C, 8)
    return points[:, None, :] * signs[None], allowed


def correct_contacts(
    contact_points: torch.Tensor,
    pose7: torch.Tensor,
    valid: torch.Tensor | None = None,
    threshold: float = CA_THRESHOLD,
    sym: torch.Tensor | None = None,
) -> tuple[torch.Tensor, int]:
    """Correct contact pairs (Connectivity Accuracy) -> (correct (K,) int64, n_contacts int).

    contact_points (P, P, 4): [i, j, 0] is 1 when parts i and j touch, [i, j, 1:] the contact point
    on part i in part i's canonical frame. pose7 (K, P, 7) matched predicted poses; valid (P,) bool;
    sym (P, 3): part i is mirror-symmetric about its plane x_k = 0 where sym[i, k] = 1 (None: no
    part is). Every ordered pair (i, j), i != j, both real, flag set, counts once (so a symmetric
    contact counts twice, as in the official code); it is correct when the smallest squared distance
    between the mirror images of its two contact points, each mirrored only across the planes in
    which its own part is symmetric, each moved by its part's predicted pose, is below `threshold`.
    A box-like part placed correctly but turned a half turn about its own axis is the same shape,
    so its contacts count as correct: what the DGL benchmark's symmetry record is for.
    """
    c = contact_checks(contact_points, pose7, valid, threshold, sym)
    return c.ok.sum(-1), int(c.i.numel())


@dataclass
class ContactChecks:
    """Each ordered contact pair of a shape, checked in K samples (`contact_checks`).

    i, j: (C,) the pair's parts; ok: (K, C) bool, the pair is kept; at_i, at_j: (K, C, 3) its two
    contact points (unmirrored) placed by each part's predicted pose, in the assembly's frame:
    where the two ends of a failed contact are drawn.
    """

    i: torch.Tensor
    j: torch.Tensor
    ok: torch.Tensor
    at_i: torch.Tensor
    at_j: torch.Tensor


def contact_checks(contact_points: torch.Tensor, pose7: torch.Tensor, valid: torch.Tensor | None = None,
                   threshold: float = CA_THRESHOLD, sym: torch.Tensor | None = None) -> ContactChecks:
    """`correct_contacts`, pair by pair: which contacts each sample keeps, and where their points land."""
    p = contact_points.shape[0]
    if contact_points.shape != (p, p, 4):
        raise ValueError(f"contact_points must have shape (P, P, 4), got {tuple(contact_points.shape)}")
    if pose7.dim() != 3 or pose7.shape[1:] != (p, 7):
        raise ValueError(f"pose7 must have shape (K, {p}, 7), got {tuple(pose7.shape)}")
    if sym is None:
        sym = torch.zeros(p, 3, device=pose7.device)
    elif sym.shape != (p, 3):
        raise ValueError(f"sym must have shape ({p}, 3), got {tuple(sym.shape)}")
    valid = torch.ones(p, dtype=torch.bool, device=pose7.device) if valid is None else valid.bool()
    eye = torch.eye(p, dtype=torch.bool, device=pose7.device)
    flags = (contact_points[..., 0] > 0.5) & valid[:, None] & valid[None, :] & ~eye
    i, j = torch.nonzero(flags, as_tuple=True)  # (C,) each
    cp = contact_points[..., 1:].to(pose7.dtype)
    sym = sym.to(pose7.device)
    img_i, ok_i = _mirror_images(cp[i, j], sym[i])  # (C, 8, 3), (C, 8)
    img_j, ok_j = _mirror_images(cp[j, i], sym[j])
    on_i = apply_pose7(pose7[:, i], img_i)  # (K, C, 8, 3)
    on_j = apply_pose7(pose7[:, j], img_j)
    d = ((on_i[:, :, :, None, :] - on_j[:, :, None, :, :]) ** 2).sum(-1)  # (K, C, 8, 8)
    d = d.masked_fill(~(ok_i[:, :, None] & ok_j[:, None, :])[None], math.inf)
    ok = d.flatten(-2).amin(-1) < threshold  # (K, C)
    return ContactChecks(i, j, ok, on_i[:, :, 0], on_j[:, :, 0])  # image 0 is the point itself


def qds_wqds(scd_between: torch.Tensor, ca: torch.Tensor, tau: float = QDS_TAU) -> tuple[torch.Tensor, torch.Tensor]:
    """Quality-Diversity Score and Weighted QDS of K samples -> (qds, wqds), 0-dim tensors.

    scd_between (K, K): D_ij, SCD between assembled samples i and j (zero diagonal); ca (K,) in [0, 1].
    QDS = 1/K^2 sum_ij D_ij 1(CA_i > tau) 1(CA_j > tau); WQDS = 1/K^2 sum_ij D_ij CA_i CA_j, over
    all ordered pairs (paper eqs. QDS / WQDS).
    """
    k = ca.shape[0]
    if ca.shape != (k,) or scd_between.shape != (k, k):
        raise ValueError(f"need scd_between (K, K) and ca (K,), got {tuple(scd_between.shape)} and {tuple(ca.shape)}")
    ca = ca.to(scd_between.dtype)
    good = (ca > tau).to(scd_between.dtype)
    qds = (scd_between * good[:, None] * good[None, :]).sum() / k**2
    wqds = (scd_between * ca[:, None] * ca[None, :]).sum() / k**2
    return qds, wqds


@dataclass(frozen=True)
class AssemblyMetrics:
    """Metrics of K sampled assemblies of one shape (after equivalent-part matching).

    scd: (K,) shape chamfer distance per sample, squared distance units.
    part_correct: (K, P) bool, False for padded parts.
    contact_correct: (K,) int64, correct ordered contact pairs per sample.
    n_parts: real parts of the shape. n_contacts: ordered contact pairs of the shape.
    matched_pose7: (K, P, 7) predicted poses after matching; slot b is scored with matched_pose7[:, b].
    scd_between: (K, K) SCD between samples for QDS / WQDS, or None when not computed.
    """

    scd: torch.Tensor
    part_correct: torch.Tensor
    contact_correct: torch.Tensor
    n_parts: int
    n_contacts: int
    matched_pose7: torch.Tensor
    scd_between: torch.Tensor | None = None

    @property
    def ca(self) -> torch.Tensor:
        """(K,) float connectivity accuracy per sample in [0, 1]; 1 for a shape without contacts."""
        if self.n_contacts == 0:
            # Nothing can be misconnected; 1 lets such samples count in QDS.
            return torch.ones(self.contact_correct.shape, device=self.scd.device, dtype=self.scd.dtype)
        return self.contact_correct.to(self.scd.dtype) / self.n_contacts


def assembly_metrics(
    part_pcs: torch.Tensor,
    pred_pose7: torch.Tensor,
    gt_pose7: torch.Tensor,
    geo_part_ids: torch.Tensor,
    contact_points: torch.Tensor,
    valid: torch.Tensor | None = None,
    match_points: int = 128,
    with_diversity: bool = True,
    cancelled: Callable[[], bool] | None = None,
    sym: torch.Tensor | None = None,
) -> AssemblyMetrics:
    """Score K sampled assemblies of one shape -> AssemblyMetrics.

    part_pcs (P, N, 3) canonical points; pred_pose7 (K, P, 7) and gt_pose7 (P, 7) translation +
    quaternion wxyz; geo_part_ids (P,) int; contact_points (P, P, 4) (see `correct_contacts`);
    valid (P,) bool, False for padded parts (None: all real); sym (P, 3) mirror symmetry flags of
    the parts for CA (see `correct_contacts`; None: no part is symmetric). Computes in part_pcs'
    float dtype.
    Predictions are first matched to the ground truth inside groups of equivalent parts
    (`match_equivalent_parts`, `match_points` points per part for the cost). `with_diversity`
    also computes the K x K SCD between samples (K (K - 1) / 2 whole-shape chamfers).
    `cancelled` (None: never) is asked between the steps and before each between-sample chamfer;
    when it returns True the computation stops with MetricsCancelled (for interactive callers).
    """
    valid = _check_shape_inputs(part_pcs, pred_pose7, valid)
    _check_gt(gt_pose7, part_pcs.shape[0])
    dtype = part_pcs.dtype if part_pcs.is_floating_point() else torch.float32
    part_pcs = part_pcs.to(dtype)
    pred_pose7 = pred_pose7.to(dtype)
    gt_pose7 = gt_pose7.to(dtype)

    _check_cancelled(cancelled)
    perm = match_equivalent_parts(part_pcs, pred_pose7, gt_pose7, geo_part_ids, valid, match_points)
    matched = gather_poses(pred_pose7, perm)
    contact_correct, n_contacts = correct_contacts(contact_points, matched, valid, sym=sym)
    _check_cancelled(cancelled)
    scd = shape_chamfer(part_pcs, matched, gt_pose7, valid)
    _check_cancelled(cancelled)
    part_correct = correct_parts(part_pcs, matched, gt_pose7, valid)
    return AssemblyMetrics(
        scd=scd,
        part_correct=part_correct,
        contact_correct=contact_correct,
        n_parts=int(valid.sum()),
        n_contacts=n_contacts,
        matched_pose7=matched,
        scd_between=pairwise_shape_chamfer(part_pcs, matched, valid, cancelled) if with_diversity else None,
    )


PART_COUNT_BINS = {"2-5": (2, 5), "6-9": (6, 9), "10+": (10, 10**6)}  # shapes by their part count


def per_sample_summary(samples: list[tuple[int, list[int], list[int], int]]) -> dict[str, float]:
    """Quality of every sample, not only the best of K (what a viewer sees), from MetricTotals.samples.

    pa_mean / ca_mean: percent of the parts placed / contacts kept, pooled over every sample;
    success: percent of samples with every part placed; shapes_success: percent of shapes with at
    least one such sample; best_pa: the best-of-K PA of these shapes; shapes: how many.
    """
    def pct(num: float, den: float) -> float:
        return 100.0 * num / den if den else math.nan

    placed = sum(sum(k) for _, k, _, _ in samples)
    parts = sum(n * len(k) for n, k, _, _ in samples)
    kept = sum(sum(c) for _, _, c, nc in samples if nc)
    contacts = sum(nc * len(c) for _, _, c, nc in samples if nc)
    full = [[p == n for p in k] for n, k, _, _ in samples]
    return {"pa_mean": pct(placed, parts), "ca_mean": pct(kept, contacts),
            "success": pct(sum(map(sum, full)), sum(map(len, full))),
            "shapes_success": pct(sum(any(f) for f in full), len(full)),
            "best_pa": pct(sum(max(k) for _, k, _, _ in samples), sum(n for n, _, _, _ in samples)),
            "shapes": len(samples)}


@dataclass
class MetricTotals:
    """Dataset totals with minimum matching over each shape's K samples.

    Each metric takes its own best sample per shape (as in the official code): min SCD, max correct
    parts, max correct contact pairs. `summary()` gives scd (mean over shapes of the min SCD), pa and
    ca in percent (sum over shapes of the best count / sum of the totals; shapes without contacts
    add 0 / 0, i.e. are skipped), qds and wqds (mean over the shapes that have `scd_between`).
    """

    tau: float = QDS_TAU
    n_shapes: int = 0
    scd_sum: float = 0.0
    best_parts: int = 0
    n_parts: int = 0
    best_contacts: int = 0
    n_contacts: int = 0
    qds: list[float] = field(default_factory=list)
    wqds: list[float] = field(default_factory=list)
    # Per sample, one entry per shape: (real parts, (K,) parts placed, (K,) correct contacts, contact pairs).
    samples: list[tuple[int, list[int], list[int], int]] = field(default_factory=list)

    def add(self, metrics: AssemblyMetrics) -> None:
        """Add one shape's `AssemblyMetrics`."""
        self.samples.append((metrics.n_parts, metrics.part_correct.sum(-1).tolist(),
                             metrics.contact_correct.tolist(), metrics.n_contacts))
        self.n_shapes += 1
        self.scd_sum += float(metrics.scd.min())
        self.best_parts += int(metrics.part_correct.sum(-1).max())
        self.n_parts += metrics.n_parts
        self.best_contacts += int(metrics.contact_correct.max())
        self.n_contacts += metrics.n_contacts
        if metrics.scd_between is not None:
            qds, wqds = qds_wqds(metrics.scd_between, metrics.ca, self.tau)
            self.qds.append(float(qds))
            self.wqds.append(float(wqds))

    def counted_contacts(self) -> int:
        """The best-of-K correct contact pairs counted so far (a subclass may count them otherwise)."""
        return self.best_contacts

    def summary(self) -> dict[str, float]:
        """{"scd", "pa", "ca", "qds", "wqds", "n_shapes"}; nan where nothing was counted."""

        def ratio(num: float, den: float) -> float:
            return num / den if den else math.nan

        return {
            "scd": ratio(self.scd_sum, self.n_shapes),
            "pa": 100.0 * ratio(self.best_parts, self.n_parts),
            "ca": 100.0 * ratio(self.counted_contacts(), self.n_contacts),
            "qds": ratio(sum(self.qds), len(self.qds)),
            "wqds": ratio(sum(self.wqds), len(self.wqds)),
            "n_shapes": self.n_shapes,
            **per_sample_summary(self.samples),
            "by_parts": {name: per_sample_summary([s for s in self.samples if lo <= s[0] <= hi])
                         for name, (lo, hi) in PART_COUNT_BINS.items()},
        }
