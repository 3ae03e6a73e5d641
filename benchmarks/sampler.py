"""Time FPC (N=250, C_F=50) for 10 samples of one 10-part shape with the paper-sized network.

Compares the shipped fast path (per-node EdgeConv, cached part/instance terms) against a per-edge
reference computed the way the official implementation does (concatenate, then MLP on every edge),
in the same process. Prints the numbers; --json writes them.

    python benchmarks/sampler.py --threads 2 --repeats 5 --json bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.samplers import SamplerConfig, initial_state, sample_final


def time_sampling(model, cond, valid, config, reference: bool, repeats: int) -> float:
    score = model.score_reference if reference else model.score
    fn = lambda x, t: score(x, t, cond)  # noqa: E731
    times = []
    with torch.inference_mode():
        for r in range(repeats + 1):  # the first run is the warm-up
            gen = torch.Generator().manual_seed(r)
            t0 = time.perf_counter()
            sample_final(fn, model.sde, initial_state(model.sde, valid, gen), valid, config, gen)
            if r:
                times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--parts", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = ScoreNet(ModelConfig()).eval()  # paper-sized: PointNet 64-64-64-128-1024, feat 256
    P, K = args.parts, args.samples
    pcs = torch.randn(1, P, 1000, 3)
    instance = torch.zeros(1, P, 20)
    instance[..., 0] = 1
    valid = torch.ones(1, P, dtype=torch.bool)
    config = SamplerConfig(sampler="fpc", steps=250, final_corrector_steps=50)
    with torch.inference_mode():
        cond = model.condition(pcs, instance, valid).repeat(K)
    valid_k = cond.valid
    fast = time_sampling(model, cond, valid_k, config, reference=False, repeats=args.repeats)
    ref = time_sampling(model, cond, valid_k, config, reference=True, repeats=args.reference_repeats)
    result = {"fpc300_k10_seconds": round(fast, 4), "reference_seconds": round(ref, 4),
              "speedup": round(ref / fast, 2), "updates": config.num_updates(), "samples": K, "parts": P,
              "threads": args.threads, "torch": torch.__version__, "cpu_count": os.cpu_count()}
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
