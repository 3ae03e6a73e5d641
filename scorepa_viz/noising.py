"""Forward noising and the one-step denoised estimate: the training objective of Score-PA, made visible.

The VE SDE's perturbation kernel (paper §3.3, appendix) noises a clean 6-D pose Q_0 to time t:

    Q_t = Q_0 + sigma_t z,   z ~ N(0, I),   sigma_t^2 = (sigma^(2t) - 1) / (2 ln sigma)

on the same 6-D state the sampler moves (translation xyz, then Euler xyz radians), each coordinate
alike; padded parts stay at zero. The network's score S(Q_t, t) gives the one-step (Tweedie)
estimate of the clean pose, E[Q_0 | Q_t] = Q_t + sigma_t^2 S(Q_t, t); the training loss at that draw
is lambda(t) ||S - grad log p_0t||^2 = ||sigma_t S + z||^2 (loss.dsm_loss), zero exactly when the
estimate lands on Q_0. No viser and no file I/O here: the viewer (app/teaching/forward_noising.py) draws these.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from .sde import VESDE

ScoreFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class OneStep:
    """One noising of B assemblies of P parts and the network's answer to it.

    t, sigma: (B,) time and marginal std; x_t, z, score, x0_hat: (B, P, 6) noised poses, unit noise,
    score and Tweedie estimate (translation xyz then Euler xyz radians); loss: (B,) ||sigma S + z||^2
    summed over the real parts (the per-shape DSM loss of loss.dsm_loss at this draw).
    """

    t: torch.Tensor
    sigma: torch.Tensor
    x_t: torch.Tensor
    z: torch.Tensor
    score: torch.Tensor
    x0_hat: torch.Tensor
    loss: torch.Tensor


def unit_noise(valid: torch.Tensor, generator: torch.Generator | None = None,
               dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """z ~ N(0, I) of shape (B, P, 6) for a valid mask (B, P), zero on padded parts."""
    B, P = valid.shape
    z = torch.randn((B, P, 6), generator=generator, dtype=dtype)
    return z * valid[..., None].to(dtype)


def noise_poses(x0: torch.Tensor, sigma: torch.Tensor | float, z: torch.Tensor) -> torch.Tensor:
    """The perturbation kernel's draw Q_t = Q_0 + sigma z: x0, z (B, P, 6); sigma a float or (B,)."""
    if x0.shape != z.shape or x0.shape[-1] != 6:
        raise ValueError(f"x0 and z must both be (B, P, 6), got {tuple(x0.shape)} and {tuple(z.shape)}")
    sigma = torch.as_tensor(sigma, dtype=x0.dtype).reshape(-1, 1, 1)
    return x0 + sigma * z


def tweedie(x_t: torch.Tensor, sigma: torch.Tensor | float, score: torch.Tensor) -> torch.Tensor:
    """The one-step denoised estimate E[Q_0 | Q_t] = Q_t + sigma^2 S: x_t, score (B, P, 6); sigma float or (B,)."""
    if x_t.shape != score.shape:
        raise ValueError(f"x_t and score must have one shape, got {tuple(x_t.shape)} and {tuple(score.shape)}")
    sigma = torch.as_tensor(sigma, dtype=x_t.dtype).reshape(-1, 1, 1)
    return x_t + sigma**2 * score


def one_step(score_fn: ScoreFn, sde: VESDE, x0: torch.Tensor, valid: torch.Tensor, sigma: float,
             z: torch.Tensor) -> OneStep:
    """Noise x0 (B, P, 6) to marginal std `sigma` with unit noise z and ask `score_fn(x, t)` for the estimate.

    t is the time whose marginal std is sigma (sde.time_of_std); valid (B, P) masks the real parts.
    Raises ValueError unless 0 < sigma <= the prior's std (the SDE does not reach beyond t = T).
    """
    if not 0.0 < sigma <= sde.prior_std() * (1 + 1e-6):
        raise ValueError(f"sigma must be in (0, {sde.prior_std():.3f}] (the SDE's range), got {sigma}")
    B = x0.shape[0]
    mask = valid[..., None].to(x0.dtype)  # (B, P, 1)
    std = torch.full((B,), float(sigma), dtype=torch.float64)
    t = sde.time_of_std(std).to(x0.dtype)  # (B,)
    x_t = noise_poses(x0, std.to(x0.dtype), z) * mask
    score = score_fn(x_t, t) * mask
    x0_hat = tweedie(x_t, std.to(x0.dtype), score)
    loss = (((std.to(x0.dtype)[:, None, None] * score + z) ** 2) * mask).sum(dim=(1, 2))
    return OneStep(t, std.to(x0.dtype), x_t, z, score, x0_hat, loss)


def pose_error(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root-mean-square differences over real parts of poses (B, P, 6): (translation (B,), Euler angles (B,) radians).

    The angles are compared as the 6-D state holds them (no wrapping): the distance the score must close.
    """
    mask = valid[..., None].to(a.dtype)
    n = valid.sum(1).clamp(min=1).to(a.dtype) * 3
    d2 = (a - b) ** 2 * mask
    return (d2[..., :3].sum(dim=(1, 2)) / n).sqrt(), (d2[..., 3:].sum(dim=(1, 2)) / n).sqrt()
