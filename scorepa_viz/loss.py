"""Conditional denoising score matching, the Score-PA training objective (paper Eq. 4, Algorithm 1)."""

from __future__ import annotations

import math

import torch

from .model import Condition, ScoreNet
from .sde import VESDE


def sample_times(sde: VESDE, n: int, eps: float = 1e-5, log_std_frac: float = 0.0,
                 min_std: float = 0.01, generator: torch.Generator | None = None) -> torch.Tensor:
    """n training times: t ~ U(eps, T) (Algorithm 1), or with probability log_std_frac a time whose
    marginal std is log-uniform on [min_std, sigma_T].

    Under sigma = 25 only ~1 % of uniform times have sigma_t < 0.1, the regime where a part's exact
    place is decided; the log-uniform share gives that regime a third of its draws. Drawing t from
    another density is the same DSM objective with another weighting over t.
    """
    t = torch.rand(n, generator=generator) * (sde.T - eps) + eps
    if log_std_frac > 0:
        lo, hi = math.log(min_std), math.log(sde.prior_std())
        std = torch.exp(lo + (hi - lo) * torch.rand(n, generator=generator))
        pick = torch.rand(n, generator=generator) < log_std_frac
        t = torch.where(pick, sde.time_of_std(std).clamp(eps, sde.T), t)
    return t


def dsm_loss(model: ScoreNet, cond: Condition, poses: torch.Tensor, noise_levels: int = 1,
             eps: float = 1e-5, generator: torch.Generator | None = None,
             log_std_frac: float = 0.0) -> torch.Tensor:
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
    t = sample_times(model.sde, poses.shape[0], eps, log_std_frac, generator=generator)
    q_t, z, std = model.sde.perturb(poses, t, generator)
    valid = cond.valid[..., None]
    q_t = torch.where(valid, q_t, torch.zeros_like(q_t))
    score = model.score(q_t, t, cond)
    per_shape = ((score * std + z) ** 2 * valid).sum(dim=(1, 2))
    return per_shape.mean()
