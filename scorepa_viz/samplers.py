"""Reverse-SDE samplers as generators that yield every update (PC, FPC, probability-flow ODE).

A sampler takes a score function `score_fn(x (B, P, 6), t (B,)) -> (B, P, 6)`, the SDE, the initial
state x_T (B, P, 6), a valid mask (B, P) and its knobs, and yields one frozen `Step` per update.
Padded parts (valid False) never move. Norms of the Langevin step size are taken per shape (per
batch row) over its real parts, as in Song et al.'s corrector.

Time grid: t_k = linspace(t0, eps, N), k = 0 .. N-1, dt = (t0 - eps) / (N - 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator, Literal

import torch

from .sde import VESDE

ScoreFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
Phase = Literal["corrector", "predictor", "final-corrector", "final-predictor", "ode"]
SamplerName = Literal["fpc", "pc", "fpc-nodecay", "ode"]
SAMPLERS: tuple[str, ...] = ("fpc", "pc", "fpc-nodecay", "ode")
NOISE_NORMS: tuple[str, ...] = ("official", "drawn")


@dataclass(frozen=True)
class SamplerConfig:
    """Sampler knobs; defaults are the paper's (§3.4, appendix)."""

    sampler: str = "fpc"
    steps: int = 250  # N
    corrector_steps: int = 1  # C
    final_corrector_steps: int = 50  # C_F (FPC only)
    decay: float = 1.0  # d: final-stage noise scale (1 - i / C_F) ** d; 0 means no decay
    snr: float = 0.2  # r, the paper's (0.12 for lamp); default_snr(category) gives the tuned value
    t0: float = 1.0
    eps: float = 1e-3
    # The noise norm in the Langevin step size: "official" is sqrt(D x real parts), the expected norm,
    # as the official sampler computes it; "drawn" is the norm of the noise actually drawn (Song et al.).
    noise_norm: str = "official"

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; choose one of {', '.join(SAMPLERS)}")
        if self.steps < 2:
            raise ValueError(f"steps (N) must be >= 2, got {self.steps}")
        if self.corrector_steps < 0 or self.final_corrector_steps < 0:
            raise ValueError("corrector step counts must be >= 0")
        if self.decay < 0:
            raise ValueError(f"decay d must be >= 0, got {self.decay}")
        if self.snr <= 0:
            raise ValueError(f"snr r must be > 0, got {self.snr}")
        if self.noise_norm not in NOISE_NORMS:
            raise ValueError(f"unknown noise_norm {self.noise_norm!r}; choose one of {', '.join(NOISE_NORMS)}")
        if not 0 < self.eps < self.t0:
            raise ValueError(f"need 0 < eps < t0, got eps={self.eps}, t0={self.t0}")

    def num_updates(self) -> int:
        """How many Step records the sampler yields."""
        N, C, CF = self.steps, self.corrector_steps, self.final_corrector_steps
        return {"pc": N * (C + 1), "fpc": (N - 1) * (C + 1) + CF + 1,
                "fpc-nodecay": (N - 1) * (C + 1) + CF + 1, "ode": N}[self.sampler]


PAPER_SNR = {"chair": 0.2, "table": 0.2, "lamp": 0.12}
# r for the shipped checkpoints, picked on 24 generated validation shapes per category (not the
# test split) from r in {0.08, 0.12, 0.16, 0.2, 0.26, 0.34, 0.45}, FPC N 250 + C_F 50, K = 4.
TUNED_SNR = {"chair": 0.26, "table": 0.26, "lamp": 0.2}


def default_snr(category: str) -> float:
    """The signal-to-noise ratio r the viewer and the evaluation start from, per category (TUNED_SNR)."""
    return TUNED_SNR.get(category.lower(), 0.2)


@dataclass(frozen=True)
class Step:
    """One update of a sampler. x: current poses (B, P, 6); x_mean: the noise-free mean of this update."""

    index: int  # 0-based update counter
    phase: Phase
    step: int  # k of the time grid, 0 .. N-1 (N for the final stage)
    t: float
    sigma: float  # marginal std sigma_t at t
    x: torch.Tensor
    x_mean: torch.Tensor


def time_grid(t0: float, eps: float, n: int) -> torch.Tensor:
    """The N sampling times from t0 down to eps (float64 for exact steps)."""
    return torch.linspace(t0, eps, n, dtype=torch.float64)


def _per_shape_norm(v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """||v|| over the real parts of each shape: (B, P, D), (B, P) -> (B, 1, 1)."""
    sq = (v * v * valid[..., None]).sum(dim=(1, 2))
    return sq.sqrt()[:, None, None]


def langevin_update(score_fn: ScoreFn, x: torch.Tensor, t: torch.Tensor, valid: torch.Tensor,
                    snr: float, noise_scale: float, generator: torch.Generator | None,
                    noise_norm: str = "official"):
    """One Langevin corrector step; eps = 2 (r ||z|| / ||g||)^2. Returns (x, x_mean).

    ||z||: sqrt(D x real parts) per shape for noise_norm "official", the drawn noise's norm for "drawn".
    """
    g = score_fn(x, t)
    z = torch.randn(x.shape, generator=generator, dtype=x.dtype) * valid[..., None]
    if noise_norm == "official":
        z_norm = (valid.sum(1).to(x.dtype) * x.shape[-1]).sqrt()[:, None, None]
    else:
        z_norm = _per_shape_norm(z, valid)
    step = 2 * (snr * z_norm / _per_shape_norm(g, valid).clamp_min(1e-12)) ** 2
    x_mean = x + step * g * valid[..., None]
    return x_mean + torch.sqrt(2 * step * noise_scale) * z, x_mean


def euler_maruyama_update(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float,
                          valid: torch.Tensor, generator: torch.Generator | None, noise: bool = True):
    """Reverse-time Euler-Maruyama predictor from t to t - dt. Returns (x, x_mean)."""
    g2 = sde.diffusion(t)[:, None, None] ** 2
    x_mean = x + g2 * score_fn(x, t) * dt * valid[..., None]
    if not noise:
        return x_mean, x_mean
    z = torch.randn(x.shape, generator=generator, dtype=x.dtype) * valid[..., None]
    return x_mean + torch.sqrt(g2 * dt) * z, x_mean


def ode_update(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float, valid: torch.Tensor):
    """Probability-flow ODE Euler step: dx = -1/2 g^2 score dt (deterministic). Returns (x, x)."""
    g2 = sde.diffusion(t)[:, None, None] ** 2
    x = x + 0.5 * g2 * score_fn(x, t) * dt * valid[..., None]
    return x, x


def _batch_t(t: float, x: torch.Tensor) -> torch.Tensor:
    return torch.full((x.shape[0],), float(t), dtype=x.dtype)


def _step(index, phase, k, t, sde, x, x_mean) -> Step:
    sigma = float(sde.marginal_std(torch.tensor(float(t), dtype=torch.float64)))
    return Step(index, phase, k, float(t), sigma, x, x_mean)


def _pc_loop(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, ts: list[float], dt: float,
             config: SamplerConfig, generator: torch.Generator | None) -> Iterator[Step]:
    """C correctors then one predictor at each time of ts; shared by PC and FPC's first stage."""
    index = 0
    for k, t in enumerate(ts):
        tb = _batch_t(t, x)
        for _ in range(config.corrector_steps):
            x, x_mean = langevin_update(score_fn, x, tb, valid, config.snr, 1.0, generator, config.noise_norm)
            yield _step(index, "corrector", k, t, sde, x, x_mean)
            index += 1
        x, x_mean = euler_maruyama_update(score_fn, sde, x, tb, dt, valid, generator)
        yield _step(index, "predictor", k, t, sde, x, x_mean)
        index += 1


def pc_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
               generator: torch.Generator | None = None) -> Iterator[Step]:
    """Predictor-Corrector sampling (Song et al. 2021, Alg. PC): C Langevin + one Euler-Maruyama per step."""
    ts = time_grid(config.t0, config.eps, config.steps)
    yield from _pc_loop(score_fn, sde, x, valid.bool(), ts.tolist(), float(ts[0] - ts[1]), config, generator)


def fpc_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                generator: torch.Generator | None = None) -> Iterator[Step]:
    """Fast Predictor-Corrector (Score-PA Alg. 2): PC for N-1 steps, C_F decaying correctors, one noise-free predictor."""
    ts = time_grid(config.t0, config.eps, config.steps)
    dt = float(ts[0] - ts[1])
    valid = valid.bool()
    index = 0
    for rec in _pc_loop(score_fn, sde, x, valid, ts[:-1].tolist(), dt, config, generator):
        x = rec.x
        index = rec.index + 1
        yield rec
    t = float(ts[-1])
    tb = _batch_t(t, x)
    k = config.steps - 1
    decay = config.decay if config.sampler != "fpc-nodecay" else 0.0
    cf = config.final_corrector_steps
    for i in range(cf):
        x, x_mean = langevin_update(score_fn, x, tb, valid, config.snr, (1 - i / cf) ** decay, generator,
                                    config.noise_norm)
        yield _step(index, "final-corrector", k, t, sde, x, x_mean)
        index += 1
    x, x_mean = euler_maruyama_update(score_fn, sde, x, tb, dt, valid, generator, noise=False)
    yield _step(index, "final-predictor", k, t, sde, x, x_mean)


def ode_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                generator: torch.Generator | None = None) -> Iterator[Step]:
    """Probability-flow ODE (Song et al. 2021 §4.3), Euler steps; all diversity comes from x_T alone."""
    ts = time_grid(config.t0, config.eps, config.steps)
    dt = float(ts[0] - ts[1])
    valid = valid.bool()
    for k, t in enumerate(ts.tolist()):
        x, x_mean = ode_update(score_fn, sde, x, _batch_t(t, x), dt, valid)
        yield _step(k, "ode", k, t, sde, x, x_mean)


def sample_steps(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                 generator: torch.Generator | None = None) -> Iterator[Step]:
    """Dispatch on config.sampler: 'fpc', 'fpc-nodecay', 'pc' or 'ode'."""
    fn = {"fpc": fpc_sampler, "fpc-nodecay": fpc_sampler, "pc": pc_sampler, "ode": ode_sampler}[config.sampler]
    return fn(score_fn, sde, x, valid, config, generator)


def sample_final(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                 generator: torch.Generator | None = None) -> torch.Tensor:
    """Run a sampler to the end keeping no per-step records; returns the noise-free poses (B, P, 6)."""
    last = None
    for last in sample_steps(score_fn, sde, x, valid, config, generator):
        pass
    return last.x_mean


def initial_state(sde: VESDE, valid: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """x_T ~ N(0, sigma_1^2 I) on the real parts, zeros on padding: (B, P) -> (B, P, 6)."""
    B, P = valid.shape
    return sde.prior_sampling((B, P, 6), generator) * valid[..., None]
