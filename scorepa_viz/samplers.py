"""Reverse-SDE samplers as generators that yield every update (PC, FPC, probability-flow ODE).

A sampler takes a score function `score_fn(x (B, P, 6), t (B,)) -> (B, P, 6)`, the SDE, the initial
state x_T (B, P, 6), a valid mask (B, P) and its knobs, and yields one frozen `Step` per update.
Padded parts (valid False) never move. Norms of the Langevin step size are taken per shape (per
batch row) over its real parts, as in Song et al.'s corrector.

Time grid: t_k = linspace(t0, eps, N), k = 0 .. N-1, dt = (t0 - eps) / (N - 1).
The knobs (`SamplerConfig`), their ranges and wording live in sampler_settings.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator, Literal

import torch

from .sampler_settings import SamplerConfig
from .sde import VESDE

ScoreFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
Phase = Literal["corrector", "predictor", "final-corrector", "final-predictor", "ode"]
@dataclass(frozen=True)
class Step:
    """One update of a sampler. x: current poses (B, P, 6); x_mean: the noise-free mean of this update.

    The optional fields say what the update was made of (None where it has no such term, or a
    producer that does not tell), all (B, P, 6) and zero on padding, x_prev being the state the
    update started from (the previous Step's x, or x_T):
      score: the score s(x_prev, t) the update was computed from;
      drift: a predictor's deterministic term, g(t)^2 s dt (probability-flow ODE: 1/2 g(t)^2 s dt);
      langevin: a corrector's Langevin step eps s, eps = 2 (r ||z|| / ||s||)^2;
      noise: the injected noise, sqrt(g(t)^2 dt) z (predictor) or sqrt(2 eps scale) z (corrector).
    x_mean = x_prev + (drift or langevin), x = x_mean + noise, each the same float sum the sampler
    made. The terms are the sampler's own intermediates: keeping them costs no arithmetic.
    """

    index: int  # 0-based update counter
    phase: Phase
    step: int  # k of the time grid, 0 .. N-1 (N for the final stage)
    t: float
    sigma: float  # marginal std sigma_t at t
    x: torch.Tensor
    x_mean: torch.Tensor
    score: torch.Tensor | None = None
    drift: torch.Tensor | None = None
    langevin: torch.Tensor | None = None
    noise: torch.Tensor | None = None


class ShapeNoise:
    """Noise for shapes batched together, each shape drawing from its own generator.

    Shape s owns `rows[s]` consecutive batch rows and its first `parts[s]` part slots; its noise is
    torch.randn((rows[s], parts[s], D), generator=generators[s]) and padding gets zeros, so a shape
    draws exactly what it draws when sampled alone with that generator, whatever it is batched with.
    Pass it wherever a sampler takes `generator`.
    """

    def __init__(self, generators: list[torch.Generator], rows: list[int], parts: list[int]):
        if not len(generators) == len(rows) == len(parts):
            raise ValueError("need one generator, row count and part count per shape")
        self.generators, self.rows, self.parts = list(generators), list(rows), list(parts)

    def randn(self, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
        """(B, P, D) noise, B = sum(rows), P >= max(parts)."""
        B, P, D = shape
        if B != sum(self.rows) or P < max(self.parts, default=0):
            raise ValueError(f"noise of shape {tuple(shape)} does not fit rows {self.rows}, parts {self.parts}")
        out = torch.zeros(shape, dtype=dtype)
        start = 0
        for gen, r, n in zip(self.generators, self.rows, self.parts):
            out[start : start + r, :n] = torch.randn((r, n, D), generator=gen, dtype=dtype)
            start += r
        return out


Noise = torch.Generator | ShapeNoise | None


def randn(shape: tuple[int, ...], generator: Noise, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Standard normal noise of `shape` from a torch.Generator (None: the global one) or a ShapeNoise."""
    if isinstance(generator, ShapeNoise):
        return generator.randn(tuple(shape), dtype)
    return torch.randn(shape, generator=generator, dtype=dtype)


def time_grid(t0: float, eps: float, n: int) -> torch.Tensor:
    """The N sampling times from t0 down to eps (float64 for exact steps)."""
    return torch.linspace(t0, eps, n, dtype=torch.float64)


def _per_shape_norm(v: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """||v|| over the real parts of each shape: (B, P, D), mask (B, P) or (B, P, 1) | None -> (B, 1, 1)."""
    sq = v * v
    if valid is not None:
        sq = sq * (valid[..., None] if valid.dim() == 2 else valid)
    return sq.sum(dim=(1, 2)).sqrt()[:, None, None]


@dataclass(frozen=True)
class _Run:
    """What a sampling run computes once instead of at every update (issue 14).

    mask: (B, P, 1) float valid mask, None when every part is real (multiplying by 1 is exact, so
    skipping it changes nothing); z_norm: sqrt(D x real parts) per shape (B, 1, 1), the "official"
    noise norm.
    """

    mask: torch.Tensor | None
    z_norm: torch.Tensor

    @staticmethod
    def of(x: torch.Tensor, valid: torch.Tensor) -> "_Run":
        valid = valid.bool()
        mask = None if bool(valid.all()) else valid[..., None].to(x.dtype)
        z_norm = (valid.sum(1).to(x.dtype) * x.shape[-1]).sqrt()[:, None, None]
        return _Run(mask, z_norm)

    def masked(self, v: torch.Tensor) -> torch.Tensor:
        return v if self.mask is None else v * self.mask


@dataclass(frozen=True)
class _Terms:
    """What one update added: x_mean = x + move, x = x_mean + noise (noise None: none added); score it used."""

    x: torch.Tensor
    x_mean: torch.Tensor
    score: torch.Tensor
    move: torch.Tensor
    noise: torch.Tensor | None


def _langevin(score_fn: ScoreFn, x: torch.Tensor, t: torch.Tensor, snr: float, noise_scale: float,
              generator: Noise, noise_norm: str, run: _Run) -> _Terms:
    g = score_fn(x, t)
    z = run.masked(randn(x.shape, generator, x.dtype))
    z_norm = run.z_norm if noise_norm == "official" else _per_shape_norm(z, run.mask)
    step = 2 * (snr * z_norm / _per_shape_norm(g, run.mask).clamp_min(1e-12)) ** 2
    move = run.masked(step * g)
    x_mean = x + move
    # 2 * step * noise_scale as one product: doubling is exact, so this is the same float.
    noise = torch.sqrt(step * (2 * noise_scale)) * z
    return _Terms(x_mean + noise, x_mean, g, move, noise)


def _euler_maruyama(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float,
                    generator: Noise, noise: bool, run: _Run) -> _Terms:
    g2 = sde.diffusion(t)[:, None, None] ** 2
    s = score_fn(x, t)
    move = run.masked(g2 * s * dt)
    x_mean = x + move
    if not noise:
        return _Terms(x_mean, x_mean, s, move, None)
    z = run.masked(randn(x.shape, generator, x.dtype))
    kick = torch.sqrt(g2 * dt) * z
    return _Terms(x_mean + kick, x_mean, s, move, kick)


def langevin_update(score_fn: ScoreFn, x: torch.Tensor, t: torch.Tensor, valid: torch.Tensor,
                    snr: float, noise_scale: float, generator: Noise,
                    noise_norm: str = "official", run: _Run | None = None):
    """One Langevin corrector step; eps = 2 (r ||z|| / ||g||)^2. Returns (x, x_mean).

    ||z||: sqrt(D x real parts) per shape for noise_norm "official", the drawn noise's norm for "drawn".
    `run`: the run's precomputed masks (computed here when None).
    """
    run = _Run.of(x, valid) if run is None else run
    u = _langevin(score_fn, x, t, snr, noise_scale, generator, noise_norm, run)
    return u.x, u.x_mean


def euler_maruyama_update(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float,
                          valid: torch.Tensor, generator: Noise, noise: bool = True, run: _Run | None = None):
    """Reverse-time Euler-Maruyama predictor from t to t - dt. Returns (x, x_mean)."""
    run = _Run.of(x, valid) if run is None else run
    u = _euler_maruyama(score_fn, sde, x, t, dt, generator, noise, run)
    return u.x, u.x_mean


def _ode(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float, run: _Run) -> _Terms:
    g2 = sde.diffusion(t)[:, None, None] ** 2
    s = score_fn(x, t)
    move = run.masked(0.5 * g2 * s * dt)
    x = x + move
    return _Terms(x, x, s, move, None)


def ode_update(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, t: torch.Tensor, dt: float, valid: torch.Tensor,
               run: _Run | None = None):
    """Probability-flow ODE Euler step: dx = -1/2 g^2 score dt (deterministic). Returns (x, x)."""
    run = _Run.of(x, valid) if run is None else run
    u = _ode(score_fn, sde, x, t, dt, run)
    return u.x, u.x


def _step(index: int, phase: Phase, k: int, t: float, sigma: float, u: _Terms) -> Step:
    """The Step record of update `u`: a predictor's move is its drift, a corrector's its Langevin step."""
    corrector = phase in ("corrector", "final-corrector")
    return Step(index, phase, k, t, sigma, u.x, u.x_mean, score=u.score,
                drift=None if corrector else u.move, langevin=u.move if corrector else None, noise=u.noise)


def _batch_t(t: float, x: torch.Tensor) -> torch.Tensor:
    return torch.full((x.shape[0],), float(t), dtype=x.dtype)


def _sigma(sde: VESDE, t: float) -> float:
    """sigma_t of a Step record, in float64 (once per time of the grid, not per update)."""
    return float(sde.marginal_std(torch.tensor(float(t), dtype=torch.float64)))


def _pc_loop(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, ts: list[float], dt: float,
             config: SamplerConfig, generator: Noise, run: _Run) -> Iterator[Step]:
    """C correctors then one predictor at each time of ts; shared by PC and FPC's first stage."""
    index = 0
    for k, t in enumerate(ts):
        tb = _batch_t(t, x)
        sigma = _sigma(sde, t)
        for _ in range(config.corrector_steps):
            u = _langevin(score_fn, x, tb, config.snr, 1.0, generator, config.noise_norm, run)
            x = u.x
            yield _step(index, "corrector", k, float(t), sigma, u)
            index += 1
        u = _euler_maruyama(score_fn, sde, x, tb, dt, generator, True, run)
        x = u.x
        yield _step(index, "predictor", k, float(t), sigma, u)
        index += 1


def pc_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
               generator: Noise = None) -> Iterator[Step]:
    """Predictor-Corrector sampling (Song et al. 2021, Alg. PC): C Langevin + one Euler-Maruyama per step."""
    ts = time_grid(config.t0, config.eps, config.steps)
    valid = valid.bool()
    yield from _pc_loop(score_fn, sde, x, valid, ts.tolist(), float(ts[0] - ts[1]), config, generator,
                        _Run.of(x, valid))


def fpc_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                generator: Noise = None) -> Iterator[Step]:
    """Fast Predictor-Corrector (Score-PA Alg. 2): PC for N-1 steps, C_F decaying correctors, one noise-free predictor."""
    ts = time_grid(config.t0, config.eps, config.steps)
    dt = float(ts[0] - ts[1])
    valid = valid.bool()
    run = _Run.of(x, valid)
    index = 0
    for rec in _pc_loop(score_fn, sde, x, valid, ts[:-1].tolist(), dt, config, generator, run):
        x = rec.x
        index = rec.index + 1
        yield rec
    t = float(ts[-1])
    tb = _batch_t(t, x)
    sigma = _sigma(sde, t)
    k = config.steps - 1
    decay = config.decay if config.sampler != "fpc-nodecay" else 0.0
    cf = config.final_corrector_steps
    for i in range(cf):
        u = _langevin(score_fn, x, tb, config.snr, (1 - i / cf) ** decay, generator, config.noise_norm, run)
        x = u.x
        yield _step(index, "final-corrector", k, t, sigma, u)
        index += 1
    yield _step(index, "final-predictor", k, t, sigma, _euler_maruyama(score_fn, sde, x, tb, dt, generator, False, run))


def ode_sampler(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                generator: Noise = None) -> Iterator[Step]:
    """Probability-flow ODE (Song et al. 2021 §4.3), Euler steps; all diversity comes from x_T alone."""
    ts = time_grid(config.t0, config.eps, config.steps)
    dt = float(ts[0] - ts[1])
    valid = valid.bool()
    run = _Run.of(x, valid)
    for k, t in enumerate(ts.tolist()):
        u = _ode(score_fn, sde, x, _batch_t(t, x), dt, run)
        x = u.x
        yield _step(k, "ode", k, float(t), _sigma(sde, t), u)


def sample_steps(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                 generator: Noise = None) -> Iterator[Step]:
    """Dispatch on config.sampler: 'fpc', 'fpc-nodecay', 'pc' or 'ode'."""
    fn = {"fpc": fpc_sampler, "fpc-nodecay": fpc_sampler, "pc": pc_sampler, "ode": ode_sampler}[config.sampler]
    return fn(score_fn, sde, x, valid, config, generator)


def sample_final(score_fn: ScoreFn, sde: VESDE, x: torch.Tensor, valid: torch.Tensor, config: SamplerConfig,
                 generator: Noise = None) -> torch.Tensor:
    """Run a sampler to the end keeping no per-step records; returns the noise-free poses (B, P, 6)."""
    last = None
    for last in sample_steps(score_fn, sde, x, valid, config, generator):
        pass
    return last.x_mean


def initial_state(sde: VESDE, valid: torch.Tensor, generator: Noise = None) -> torch.Tensor:
    """x_T ~ N(0, sigma_1^2 I) on the real parts, zeros on padding: (B, P) -> (B, P, 6)."""
    B, P = valid.shape
    if isinstance(generator, ShapeNoise):
        x = generator.randn((B, P, 6), torch.float32) * sde.prior_std()  # as sde.prior_sampling draws it
    else:
        x = sde.prior_sampling((B, P, 6), generator)
    return x * valid[..., None]
