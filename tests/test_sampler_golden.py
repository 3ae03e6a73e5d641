"""A seeded full sampling run of a small fixed network pins its final poses, so that a speed change
cannot change the samples unnoticed (any change beyond 1e-5 fails).

The golden poses were computed from the sampler and score code before the sampling speed work
(issue 14). The run is in float64 so that the 1e-5 bound measures the arithmetic of the sampler and
the network, not float32 rounding amplified by the stochastic updates.
"""

import math

import pytest
import torch

from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.samplers import SamplerConfig, initial_state, sample_final, sample_steps, time_grid
from scorepa_viz.sde import VESDE

CONFIG = ModelConfig(feat_len=32, pointnet_channels=(16, 32), encoder_points=64)
K = 2  # samples of the one shape
SDE_OF_MODEL = VESDE()
SAMPLERS = {
    "fpc": SamplerConfig(steps=20, final_corrector_steps=5, snr=0.2),
    "pc-drawn": SamplerConfig(sampler="pc", steps=15, snr=0.16, noise_norm="drawn"),
    "ode": SamplerConfig(sampler="ode", steps=15),
}


def golden_model() -> ScoreNet:
    """Every parameter drawn from one seeded generator, in state-dict order (independent of torch's init)."""
    model = ScoreNet(CONFIG)
    gen = torch.Generator().manual_seed(1234)
    with torch.no_grad():
        for name, p in sorted(model.state_dict().items()):
            if not p.dtype.is_floating_point:
                continue
            if name.endswith("running_var"):
                p.copy_(1 + torch.rand(p.shape, generator=gen))
            elif p.dim() >= 2:  # weights: unit-variance outputs for unit-variance inputs
                p.copy_(torch.randn(p.shape, generator=gen) / p[0].numel() ** 0.5)
            else:
                p.copy_(torch.randn(p.shape, generator=gen) * 0.1)
    return model.eval().double()


def golden_shape():
    """One shape of 4 real parts and a padded slot; parts 1 and 2 carry instance labels."""
    gen = torch.Generator().manual_seed(99)
    pcs = torch.randn(1, 5, 64, 3, generator=gen).double() * 0.3
    instance = torch.zeros(1, 5, 20, dtype=torch.float64)
    instance[0, 1, 0] = 1
    instance[0, 2, 1] = 1
    valid = torch.tensor([[True, True, True, True, False]])
    return pcs, instance, valid


def sampling_run(config: SamplerConfig):
    """(score_fn, initial x (K, 5, 6) float64, valid (K, 5), generator) of the golden run."""
    model = golden_model()
    pcs, instance, valid = golden_shape()
    with torch.inference_mode():
        cond = model.condition(pcs, instance, valid).repeat(K)
    gen = torch.Generator().manual_seed(7)
    x = initial_state(model.sde, cond.valid, gen).double()
    return (lambda x, t: model.score(x, t, cond)), model.sde, x, cond.valid, gen


GOLDEN = {
    "fpc": [
        [
            [-11.4743737719, 17.0408037585, -41.7915655967, 10.0970222196, 8.03418733986, 52.3763047408],
            [39.7300325891, 8.42111570051, 29.3420661414, 19.7417892989, -8.20247531083, -3.37681442959],
            [34.6142767799, 15.274803058, 52.3973361453, 19.1828969197, -35.5575106026, -3.94409941312],
            [32.3316009362, -31.2942493743, 25.7126461241, 25.4088317447, -27.6255169292, -16.514239354],
        ],
        [
            [10.5871105434, -11.226500845, -33.4806816789, 42.7673693104, -8.32252037498, 70.8621344523],
            [42.2149086845, 10.412798988, -10.9130698265, 32.1004497294, -18.4593241896, 31.1507763119],
            [35.0120980642, -39.537639967, -16.613510272, 48.6771157989, -54.3858199146, 44.3841362973],
            [39.463165611, -14.1285946264, -23.8710467333, 25.023164267, -28.851856432, -4.21719818131],
        ],
    ],
    "pc-drawn": [
        [
            [-6.10492651418, 18.6842337573, -34.7612871701, 9.09171324676, 12.2755216457, 41.2913644226],
            [32.9602255853, 4.48082942784, 26.1917497754, 16.3674400968, -6.64697724568, -1.32520534306],
            [25.293022472, 18.7411518352, 50.1065180603, 12.8152263424, -32.6408993697, -5.82851131647],
            [23.6505594155, -29.8430850875, 16.4367462497, 23.9966481851, -24.7002802964, -16.2906061091],
        ],
        [
            [8.0853357649, -13.5208128315, -30.2443696169, 32.6737439976, -5.09480532431, 67.3790076483],
            [32.7866140719, 5.4108441823, -7.79874172508, 28.4723970138, -22.7431108362, 28.6050176292],
            [33.4915817981, -32.800880377, -15.728290107, 40.7641511445, -45.4379835044, 38.8557563006],
            [28.6897566574, -14.9234007092, -24.8251075721, 19.2187316811, -27.1639975916, -7.92091098598],
        ],
    ],
    "ode": [
        [
            [-8.16507221092, 3.82070119201, 2.38959936447, -5.64363171981, -4.03122466604, 13.9578181475],
            [-0.863169235549, -11.1355072537, 10.9302042245, 1.71172155334, -16.2843591283, 5.1153678765],
            [18.5372694942, 7.32756093459, 0.142978451395, 15.2075624058, -21.9488654731, 6.54849831069],
            [29.0217183014, -5.07282215188, 4.99755195419, 15.4096967362, 2.63021101411, -6.77379178399],
        ],
        [
            [-13.4003442868, -14.0944961429, -7.62712137528, 12.4876318257, -1.06841509365, 37.0999252698],
            [6.82106317418, -8.31704038854, -12.1283388428, 11.9165374971, -17.0788242555, 31.4149343905],
            [24.4230313667, -13.9895112283, -4.77844728849, 16.6187652684, -20.703292769, 9.05143960653],
            [13.7981255823, -3.08333758327, -8.54408768129, 2.40314565419, -19.7337785765, -10.9067182787],
        ],
    ],
}


@pytest.mark.parametrize("name", list(SAMPLERS))
def test_seeded_run_reproduces_the_golden_final_poses(name):
    score_fn, sde, x, valid, gen = sampling_run(SAMPLERS[name])
    with torch.inference_mode():
        out = sample_final(score_fn, sde, x, valid, SAMPLERS[name], gen)
    assert out.dtype == torch.float64
    golden = torch.tensor(GOLDEN[name], dtype=torch.float64)
    assert (out[:, :4] - golden).abs().max() <= 1e-5
    assert torch.all(out[:, 4] == 0)  # the padded slot never moves


def test_step_stream_of_the_golden_run_is_unchanged():
    config = SAMPLERS["fpc"]
    score_fn, sde, x, valid, gen = sampling_run(config)
    with torch.inference_mode():
        steps = list(sample_steps(score_fn, sde, x, valid, config, gen))
    N, CF = config.steps, config.final_corrector_steps
    assert len(steps) == config.num_updates() == 2 * (N - 1) + CF + 1
    assert [s.index for s in steps] == list(range(len(steps)))
    assert [s.phase for s in steps] == ["corrector", "predictor"] * (N - 1) + ["final-corrector"] * CF + ["final-predictor"]
    ts = time_grid(config.t0, config.eps, N).tolist()
    expected_k = [k for k in range(N - 1) for _ in range(2)] + [N - 1] * (CF + 1)
    assert [s.step for s in steps] == expected_k
    for s in steps:
        assert type(s.t) is float and type(s.sigma) is float
        assert s.t == ts[s.step]
        assert math.isclose(s.sigma, float(sde.marginal_std(torch.tensor(s.t, dtype=torch.float64))), rel_tol=1e-12)
        assert s.x.shape == s.x_mean.shape == (K, 5, 6)
    assert steps[0].sigma == pytest.approx(9.845214562989446, rel=1e-12)
    assert steps[-1].sigma == pytest.approx(0.031673739823351046, rel=1e-12)
    assert torch.equal(steps[-1].x, steps[-1].x_mean)  # the final predictor is noise-free
    golden = torch.tensor(GOLDEN["fpc"], dtype=torch.float64)
    assert (steps[-1].x_mean[:, :4] - golden).abs().max() <= 1e-5


def test_inference_score_equals_the_autograd_score_and_its_time_cache_follows_t():
    model = golden_model().float()
    pcs, instance, valid = golden_shape()
    with torch.no_grad():
        cond = model.condition(pcs.float(), instance.float(), valid).repeat(3)
    poses = torch.randn(3, 5, 6, generator=torch.Generator().manual_seed(3)) * cond.valid[..., None]
    for t_value in (0.9, 0.9, 0.05, 0.9):  # a repeated t reuses the cached time terms, a new one replaces them
        t = torch.full((3,), t_value)
        with torch.no_grad():
            fast = model.score(poses, t, cond)
        with torch.enable_grad():
            plain = model.score_autograd(poses, t, cond)
        assert torch.allclose(fast, plain.detach(), rtol=1e-5, atol=1e-6)
        assert torch.all(fast[:, 4] == 0)


def _unpadded_condition(model: ScoreNet, rows: int, parts: int = 5):
    """A shape of `parts` real parts (no padding; seeded random clouds of 64 points, two equivalent
    parts), its condition repeated `rows` times."""
    gen = torch.Generator().manual_seed(11)
    pcs = torch.randn(1, parts, 64, 3, generator=gen)
    instance = torch.zeros(1, parts, 20)
    instance[0, 1, 0] = instance[0, 2, 1] = 1
    with torch.no_grad():
        return model.condition(pcs, instance, torch.ones(1, parts, dtype=torch.bool)).repeat(rows)


def test_inference_score_without_padding_blocks_only_the_self_loops_and_equals_the_autograd_score():
    model = golden_model().float()
    cond = _unpadded_condition(model, rows=3)
    poses = torch.randn(3, 5, 6, generator=torch.Generator().manual_seed(4))
    t = torch.full((3,), 0.4)
    with torch.no_grad():
        fast = model.score(poses, t, cond)
    assert cond.cache["no_self"] and cond.cache["blocked"] is None  # the diagonal is written, no (B, P, P) mask
    with torch.enable_grad():
        plain = model.score_autograd(poses, t, cond)
    assert torch.allclose(fast, plain.detach(), rtol=1e-5, atol=1e-6)


def test_bf16_edges_stay_close_to_fp32_and_apply_only_to_large_batches():
    from scorepa_viz.model import BF16_MIN_EDGES

    model = golden_model().float()
    rows = BF16_MIN_EDGES // 25 + 1  # 5 parts: rows x 25 edges, just over the threshold
    big, small = _unpadded_condition(model, rows), _unpadded_condition(model, 1)
    poses = torch.randn(rows, 5, 6, generator=torch.Generator().manual_seed(5))
    t = torch.full((rows,), 0.3)
    with torch.no_grad():
        exact = model.score(poses, t, big)
        model.set_edge_precision("bf16")
        try:
            low = model.score(poses, t, big)
            assert big.cache["edge_weights"][0].dtype == torch.bfloat16 and low.dtype == torch.float32
            one = model.score(poses[:1], t[:1], small)
            assert small.cache["edge_dtype"] is None  # 25 edges: float32, the casts would cost more
        finally:
            model.set_edge_precision("fp32")
        again = model.score(poses, t, big)
    assert torch.allclose(one, exact[:1], rtol=1e-5, atol=1e-6)  # float32 (another batch size: rounding only)
    assert torch.equal(again, exact)  # back to the exact function
    err = (low - exact).norm() / exact.norm()
    assert 0 < err < 0.03, err  # bfloat16 keeps 8 bits of mantissa: about 1 % through three layers
    with pytest.raises(ValueError, match="precision"):
        model.set_edge_precision("fp16")


def test_shapes_batched_with_their_own_noise_sample_what_they_sample_alone():
    from scorepa_viz.samplers import ShapeNoise

    alone = {}
    for name in ("official", "drawn"):
        cfg = SamplerConfig(steps=20, final_corrector_steps=5, snr=0.2, noise_norm=name)
        score = lambda x, t: -x / (1 + t[:, None, None])  # noqa: E731
        # Shape a: 2 samples of 3 parts; shape b: 1 sample of 5 parts; batched, a is padded to 5.
        outs = []
        for rows, parts in ((2, 3), (1, 5)):
            gen = torch.Generator().manual_seed(10 + parts)
            valid = torch.ones(rows, parts, dtype=torch.bool)
            outs.append(sample_final(score, SDE_OF_MODEL, initial_state(SDE_OF_MODEL, valid, gen), valid, cfg, gen))
        valid = torch.zeros(3, 5, dtype=torch.bool)
        valid[:2, :3] = True
        valid[2] = True
        noise = ShapeNoise([torch.Generator().manual_seed(13), torch.Generator().manual_seed(15)], [2, 1], [3, 5])
        both = sample_final(score, SDE_OF_MODEL, initial_state(SDE_OF_MODEL, valid, noise), valid, cfg, noise)
        assert torch.allclose(both[:2, :3], outs[0], atol=1e-5)
        assert torch.all(both[:2, 3:] == 0)
        assert torch.allclose(both[2], outs[1][0], atol=1e-5)
        alone[name] = both
    assert not torch.allclose(alone["official"], alone["drawn"])
