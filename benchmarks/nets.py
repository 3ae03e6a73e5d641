"""Time the viewer's sampling (FPC N 250 + C_F 50, K 4 of one shape) for each score net, and a training step.

The viewer's target (issue 26): K = 4 assemblies of one shape in under 1 s on this machine. Both
networks at the shipped CPU sizes (constants.CPU_NET), random weights (speed does not depend on
them), shapes of 5, 10 and 20 parts with 128 points per part; the median of --repeats runs after a
warm-up. The training step is one forward and backward of the DSM loss on 8 shapes of 10 parts
with 8 noise draws each (the shipped recipe's graph chunk), so the two nets' costs per example compare.

    python benchmarks/nets.py --threads 2
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from scorepa_viz.constants import CPU_NET
from scorepa_viz.loss import dsm_loss
from scorepa_viz.model import NETS, ModelConfig, ScoreNet
from scorepa_viz.samplers import SamplerConfig, initial_state, sample_final

PARTS = (5, 10, 20)
K = 4


def _shape(parts: int, batch: int = 1, points: int = 128):
    g = torch.Generator().manual_seed(parts)
    pcs = torch.randn(batch, parts, points, 3, generator=g) * 0.1
    return pcs, torch.zeros(batch, parts, 20), torch.ones(batch, parts, dtype=torch.bool)


def time_sampling(model: ScoreNet, parts: int, repeats: int) -> float:
    pcs, inst, valid = _shape(parts)
    config = SamplerConfig.for_category("chair")
    times = []
    for r in range(repeats + 1):
        g = torch.Generator().manual_seed(r)
        start = time.perf_counter()
        with torch.no_grad():
            cond = model.condition(pcs, inst, valid).repeat(K)
            v = valid.repeat_interleave(K, 0)
            score = lambda x, t: model.score(x, t, cond)  # noqa: E731
            sample_final(score, model.sde, initial_state(model.sde, v, g), v, config, g)
        if r:  # the first run warms up
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def time_training_step(model: ScoreNet, repeats: int) -> float:
    pcs, inst, valid = _shape(10, batch=8)
    poses = torch.randn(8, 10, 6, generator=torch.Generator().manual_seed(1)) * 0.3
    model.train()
    times = []
    for r in range(repeats + 1):
        start = time.perf_counter()
        cond = model.condition(pcs, inst, valid)
        dsm_loss(model, cond, poses, noise_levels=8, log_std_frac=0.7).backward()
        if r:
            times.append(time.perf_counter() - start)
    model.eval()
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for net in NETS:
        torch.manual_seed(0)
        model = ScoreNet(ModelConfig(**CPU_NET, net=net)).eval()
        params = sum(p.numel() for p in model.parameters())
        cells = [f"{p} parts {time_sampling(model, p, args.repeats):.2f} s" for p in PARTS]
        step = time_training_step(model, args.repeats)
        print(f"{net:9s} {params / 1e3:.0f}k params · K {K} FPC 250+50: {' · '.join(cells)} · "
              f"train step (8 shapes x 8 draws, 10 parts) {1000 * step:.0f} ms", flush=True)


if __name__ == "__main__":
    main()
