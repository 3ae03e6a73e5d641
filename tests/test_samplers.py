"""Samplers on an analytic Gaussian whose score is known exactly, and the step-record contract."""

import math

import pytest
import torch

from scorepa_viz.samplers import SamplerConfig, initial_state, sample_final, sample_steps
from scorepa_viz.sde import VESDE

SDE = VESDE()
B, P = 3000, 2
MU = torch.tensor([0.5, -1.0, 2.0, 0.0, 0.3, -0.2] * P).reshape(P, 6)
SCALES = torch.tensor([0.3, 0.5, 0.2, 0.4, 0.6, 0.25] * P).reshape(P, 6)


def gaussian_score(x, t):
    """Exact score of p_t = N(MU, SCALES^2 + sigma_t^2) (independent coordinates)."""
    var = SCALES**2 + SDE.marginal_std(t)[:, None, None] ** 2
    return -(x - MU) / var


def run(config, seed=0, valid=None):
    valid = torch.ones(B, P, dtype=torch.bool) if valid is None else valid
    gen = torch.Generator().manual_seed(seed)
    x = initial_state(SDE, valid, gen)
    return sample_final(gaussian_score, SDE, x, valid, config, gen)


@pytest.mark.parametrize("config", [
    # A small Langevin step (snr) keeps the corrector's discretisation bias on the variance small.
    SamplerConfig(sampler="pc", steps=300, snr=0.05),
    SamplerConfig(sampler="ode", steps=300),
    SamplerConfig(sampler="fpc-nodecay", steps=300, final_corrector_steps=50, snr=0.05),
], ids=["pc", "ode", "fpc-nodecay"])
def test_sampler_recovers_mean_and_std_of_a_gaussian(config):
    x = run(config)
    assert torch.allclose(x.mean(0), MU, atol=0.05)
    assert torch.allclose(x.std(0), SCALES, rtol=0.1)


def test_fpc_recovers_the_mean_and_its_decay_concentrates_the_samples():
    x_decay = run(SamplerConfig(sampler="fpc", steps=300, final_corrector_steps=50, decay=1.0, snr=0.16))
    x_flat = run(SamplerConfig(sampler="fpc", steps=300, final_corrector_steps=50, decay=0.0, snr=0.16))
    assert torch.allclose(x_decay.mean(0), MU, atol=0.05)
    # Noise decay anneals the final Langevin chain toward the mode: never wider than without decay.
    assert torch.all(x_decay.std(0) < x_flat.std(0))


def final_stage_noise(decay, cf=20):
    """Std of the noise term (x - x_mean) at each final-stage update of FPC on a Gaussian."""
    valid = torch.ones(4000, 1, dtype=torch.bool)
    gen = torch.Generator().manual_seed(0)
    x = initial_state(SDE, valid, gen)
    # The drawn noise norm keeps the step size a property of each chain's score alone, so the
    # ratio below isolates the decay schedule (the official norm is pinned in its own test).
    cfg = SamplerConfig(sampler="fpc", steps=50, final_corrector_steps=cf, decay=decay, noise_norm="drawn")
    score = lambda x, t: -(x - MU[:1]) / (SCALES[:1] ** 2 + SDE.marginal_std(t)[:, None, None] ** 2)  # noqa: E731
    steps = [s for s in sample_steps(score, SDE, x, valid, cfg, gen) if s.phase.startswith("final")]
    assert [s.phase for s in steps] == ["final-corrector"] * cf + ["final-predictor"]
    return torch.tensor([float((s.x - s.x_mean).std()) for s in steps])


def test_fpc_final_stage_noise_follows_the_decay_schedule_to_zero():
    cf = 20
    noise = final_stage_noise(decay=1.0, cf=cf)
    schedule = torch.tensor([(1 - i / cf) ** 0.5 for i in range(cf)])  # sqrt of (1 - i / C_F)^d
    ratio = noise[:-1] / (noise[0] * schedule)
    # The Langevin step size itself moves a little as the chain settles, hence the loose band.
    assert torch.all((ratio > 0.6) & (ratio < 1.6)), ratio
    assert noise[-2] < 0.35 * noise[0]
    assert noise[-1] == 0.0  # the final predictor is noise-free


def test_fpc_without_decay_keeps_its_final_noise():
    noise = final_stage_noise(decay=0.0)
    assert noise[-2] > 0.6 * noise[0]
    assert noise[-1] == 0.0


@pytest.mark.parametrize("sampler,N,C,CF", [("pc", 5, 1, 0), ("pc", 4, 2, 0), ("fpc", 5, 1, 3), ("fpc", 6, 2, 4),
                                            ("fpc-nodecay", 3, 0, 2), ("ode", 7, 1, 0)])
def test_number_and_order_of_updates(sampler, N, C, CF):
    cfg = SamplerConfig(sampler=sampler, steps=N, corrector_steps=C, final_corrector_steps=CF)
    valid = torch.ones(2, 3, dtype=torch.bool)
    x = initial_state(SDE, valid, torch.Generator().manual_seed(0))
    recs = list(sample_steps(gaussian_score_small, SDE, x, valid, cfg, torch.Generator().manual_seed(0)))
    phases = [r.phase for r in recs]
    if sampler == "ode":
        expected = ["ode"] * N
    elif sampler == "pc":
        expected = (["corrector"] * C + ["predictor"]) * N
    else:
        expected = (["corrector"] * C + ["predictor"]) * (N - 1) + ["final-corrector"] * CF + ["final-predictor"]
    assert phases == expected
    assert len(recs) == cfg.num_updates()
    assert [r.index for r in recs] == list(range(len(recs)))
    ts = [r.t for r in recs]
    assert all(a >= b for a, b in zip(ts, ts[1:])), "time never increases"
    assert math.isclose(ts[0], 1.0) and math.isclose(ts[-1], cfg.eps)
    assert all(math.isclose(r.sigma, float(SDE.marginal_std(torch.tensor(r.t, dtype=torch.float64)))) for r in recs)


def gaussian_score_small(x, t):
    return -x / (1 + SDE.marginal_std(t)[:, None, None] ** 2)


@pytest.mark.parametrize("sampler", ["pc", "fpc", "ode"])
def test_seed_reproduces_exactly(sampler):
    cfg = SamplerConfig(sampler=sampler, steps=20, final_corrector_steps=5)
    valid = torch.ones(4, 3, dtype=torch.bool)

    def once(seed):
        gen = torch.Generator().manual_seed(seed)
        return sample_final(gaussian_score_small, SDE, initial_state(SDE, valid, gen), valid, cfg, gen)

    assert torch.equal(once(7), once(7))
    assert not torch.equal(once(7), once(8))


@pytest.mark.parametrize("sampler", ["pc", "fpc", "ode"])
def test_masked_parts_never_move(sampler):
    cfg = SamplerConfig(sampler=sampler, steps=10, final_corrector_steps=4)
    valid = torch.tensor([[True, True, False], [True, False, False]])
    gen = torch.Generator().manual_seed(0)
    x = initial_state(SDE, valid, gen)
    assert torch.all(x[~valid] == 0)
    for rec in sample_steps(gaussian_score_small, SDE, x, valid, cfg, gen):
        assert torch.all(rec.x[~valid] == 0) and torch.all(rec.x_mean[~valid] == 0)


def test_step_records_are_frozen():
    cfg = SamplerConfig(sampler="pc", steps=2)
    valid = torch.ones(1, 1, dtype=torch.bool)
    rec = next(iter(sample_steps(gaussian_score_small, SDE, initial_state(SDE, valid), valid, cfg)))
    with pytest.raises(Exception):
        rec.t = 0.0


@pytest.mark.parametrize("kwargs", [dict(steps=1), dict(sampler="ddim"), dict(snr=0.0), dict(decay=-1.0),
                                    dict(eps=2.0)])
def test_bad_knobs_raise(kwargs):
    with pytest.raises(ValueError):
        SamplerConfig(**kwargs)


def test_official_langevin_step_uses_sqrt_of_dims_times_parts_as_the_noise_norm():
    from scorepa_viz.samplers import langevin_update

    x = torch.zeros(2, 4, 6)
    valid = torch.tensor([[1, 1, 1, 1], [1, 1, 0, 0]], dtype=torch.bool)
    grad = torch.ones(2, 4, 6) * 2.0
    score_fn = lambda x, t: grad * valid[..., None]  # noqa: E731
    _, mean = langevin_update(score_fn, x, torch.ones(2), valid, 0.1, 1.0, torch.Generator().manual_seed(0))
    for b, n in enumerate((4, 2)):
        step = 2 * (0.1 * math.sqrt(6 * n) / math.sqrt(4 * 6 * n)) ** 2  # ||g|| = 2 sqrt(6 n)
        assert torch.allclose(mean[b, :n], torch.full((n, 6), step * 2.0))
    assert SamplerConfig().noise_norm == "official"


def test_drawn_noise_norm_is_still_available():
    from scorepa_viz.samplers import langevin_update

    x = torch.zeros(1, 3, 6)
    valid = torch.ones(1, 3, dtype=torch.bool)
    score_fn = lambda x, t: torch.ones_like(x)  # noqa: E731
    gen = torch.Generator().manual_seed(0)
    _, mean = langevin_update(score_fn, x, torch.ones(1), valid, 0.1, 1.0, gen, "drawn")
    z = torch.randn(x.shape, generator=torch.Generator().manual_seed(0))
    step = 2 * (0.1 * z.norm() / math.sqrt(18)) ** 2
    assert torch.allclose(mean, torch.full_like(mean, float(step)), atol=1e-6)
