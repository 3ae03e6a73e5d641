"""The math of the teaching aids, with no viser: the denoised estimate (ghost), one update split into its
terms, the PA verdict of each drawn part, and one colour per semantic label. aids.py draws them."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np
import torch

from ...geometry import pose6_to_pose7
from ...metrics import PA_THRESHOLD, correct_parts, gather_poses, match_equivalent_parts
from ..trace import RunTrace, ShapeTruth


def tweedie_pose6(rec: RunTrace, frame: int) -> torch.Tensor | None:
    """The denoised estimate of update `frame`: x_{frame-1} + σ(t)² score, (K, P, 6); None at frame 0 (no score yet)."""
    if frame < 1 or rec.score is None:
        return None
    sigma2 = float(rec.sigma[frame]) ** 2
    return rec.x[frame - 1] + sigma2 * rec.score[frame]


def ghost_pose7(rec: RunTrace, frame: int) -> np.ndarray | None:
    """`tweedie_pose6` as poses (K, P, 7) float32, translation + wxyz (rotation from its Euler xyz part)."""
    x0 = tweedie_pose6(rec, frame)
    return None if x0 is None else pose6_to_pose7(x0).numpy().astype(np.float32)


@dataclass(frozen=True)
class Term:
    """One term of one update: frame i, kind ("drift", "langevin" or "noise"), vector (K, P, 6)."""

    frame: int
    kind: str
    vector: torch.Tensor


def step_frames(rec: RunTrace, frame: int) -> list[int]:
    """The updates of the PC step `frame` belongs to, up to and including it (a final-stage or ODE update: itself)."""
    if frame < 1:
        return []
    if rec.phase[frame] not in ("corrector", "predictor"):
        return [frame]
    first, k = frame, rec.step[frame]
    while rec.phase[first - 1] == "corrector" and rec.step[first - 1] == k:  # frame 0 is the prior: stops there
        first -= 1
    return list(range(first, frame + 1))


def split_terms(rec: RunTrace, frame: int) -> list[Term]:
    """The terms of the PC step so far at `frame`, in the order the sampler added them.

    A predictor adds its drift then its noise, a corrector its Langevin step then its noise (a noise-free
    update, none). x[frame] = x[first - 1] + the sum of the terms, first the step's first update.
    """
    out = []
    for f in step_frames(rec, frame):
        corrector = rec.phase[f] in ("corrector", "final-corrector")
        out.append(Term(f, "langevin" if corrector else "drift", rec.move[f]))
        if rec.phase[f] not in ("final-predictor", "ode"):
            out.append(Term(f, "noise", rec.noise[f]))
    return out


def placed_parts(truth: ShapeTruth, pose7: torch.Tensor) -> torch.Tensor:
    """Whether each drawn part passes the PA test: (K, P) bool for poses (K, P, 7), False on padding.

    As `metrics.assembly_metrics` scores PA: predictions are matched to the truth inside groups of
    equivalent parts, then slot b is correct when part b placed by its matched pose is within
    PA_THRESHOLD (chamfer) of part b placed by the truth. The part drawn with pose a fills the slot b
    that was matched to it, so it takes that slot's verdict.
    """
    pcs = truth.part_pcs
    pose7 = pose7.to(pcs.dtype)
    gt = truth.gt_pose7.to(pcs.dtype)
    perm = match_equivalent_parts(pcs, pose7, gt, truth.geo_part_ids, truth.valid)  # slot b takes pose perm[k, b]
    slot_ok = correct_parts(pcs, gather_poses(pose7, perm), gt, truth.valid, PA_THRESHOLD)  # (K, P) per slot
    drawn = torch.zeros_like(slot_ok)
    drawn.scatter_(1, perm, slot_ok)  # drawn part perm[k, b] gets slot b's verdict
    return drawn


def label_colors(labels: list[str]) -> tuple[np.ndarray, dict[str, tuple[int, int, int]]]:
    """(P, 3) uint8 RGB, one hue per distinct label in order of first appearance, and {label: rgb} for a legend."""
    legend: dict[str, tuple[int, int, int]] = {}
    for label in labels:
        if label not in legend:
            hue = (0.58 + len(legend) * 0.6180339887) % 1.0  # golden-ratio steps keep labels apart
            r, g, b = colorsys.hls_to_rgb(hue, 0.52, 0.75)
            legend[label] = (round(r * 255), round(g * 255), round(b * 255))
    return np.array([legend[label] for label in labels], dtype=np.uint8).reshape(-1, 3), legend
