"""Conditional denoising score matching, the Score-PA training objective (paper Eq. 4, Algorithm 1)."""

from __future__ import annotations

import torch

from .model import Condition, ScoreNet


def dsm_loss(model: ScoreNet, cond: Condition, poses: torch.Tensor, noise_levels: int = 1,
             eps: float = 1e-5, generator: torch.Generator | None = None) -> torch.Tensor:
    """lambda(t) ||S(Q_t, t) - grad log p_0t(Q_t | Q_0)||^2, summed over real parts, mean over shapes.

    poses: (B, P, 6) clean poses Q_0 of B shapes; cond: their Condition (B rows).
    noise_levels: M independent (t, noise) draws per shape that share one encoder pass, a cheap
    way to get more supervision per PointNet forward (the paper draws one).
    With lambda(t) = sigma_t^2 and target -z / sigma_t the summand is ||sigma_t S + z||^2.
    """
    B, P, _ = poses.shape
    if noise_levels > 1:
        cond = cond.repeat(noise_levels)
        poses = poses.repeat_interleave(noise_levels, dim=0)
    t = torch.rand(poses.shape[0], generator=generator) * (model.sde.T - eps) + eps  # t ~ U(eps, 1)
    q_t, z, std = model.sde.perturb(poses, t, generator)
    valid = cond.valid[..., None]
    q_t = torch.where(valid, q_t, torch.zeros_like(q_t))
    score = model.score(q_t, t, cond)
    per_shape = ((score * std + z) ** 2 * valid).sum(dim=(1, 2))
    return per_shape.mean()
