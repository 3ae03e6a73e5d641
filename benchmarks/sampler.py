"""Time FPC (N 250 + C_F 50 = 549 updates) before and after the issue-14 speed work, in one run.

Cases, each timed on the same random-weight network in the same process:
  10 samples   K = 10 of one 10-part shape, batched, paper-sized network (the README's number);
  1 sample     K = 1 of the same shape (bound by per-update overhead, not arithmetic);
  eval-shaped  10 shapes of 4 to 18 parts, K = 10 each, one shape after another as `eval` runs
               them, with the network size of the shipped checkpoints; the K x K SCD of QDS per shape
               is timed beside it.
"before" is the pre-issue-14 path: the plain score (`ScoreNet.score_autograd`, run without grad)
and the loop as it was (`_before_fpc` below: sigma, masks and norms recomputed at every update).
"after" is the shipped path (`ScoreNet.score` without grad, `samplers.sample_final`); "after,
--precision bf16" the same with the edge matmuls in bfloat16 (`ScoreNet.set_edge_precision`).
"reference" is the per-edge score computed the official way (`score_reference`).

For each case: seconds (median after a warm-up run; a case's before / after / bf16 runs take turns), ms per update, the FLOPs of one update
(torch.utils.flop_counter), the achieved GFLOP/s, and the per-update overhead: time per update
minus the time a plain matmul (measured in this run) needs for the same FLOPs.
`--compile` adds torch.compile (inductor) of the score, with its warm-up cost.

    python benchmarks/sampler.py --threads 2 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from scorepa_viz.metrics import pairwise_shape_chamfer
from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.samplers import SamplerConfig, ShapeNoise, Step, initial_state, sample_final, time_grid

SHIPPED = ModelConfig(feat_len=128, pointnet_channels=(64, 128, 256), encoder_points=128)  # scripts/train_shipped.sh
EVAL_PARTS = (4, 5, 6, 8, 9, 11, 12, 14, 16, 18)
DIVERSITY_POINTS = 250  # as scorepa_viz.evaluate


# -- the loop as it was before issue 14 (FPC only), kept to time "before" in the same run ---------
def _before_langevin(score_fn, x, t, valid, snr, noise_scale, gen):
    g = score_fn(x, t)
    z = torch.randn(x.shape, generator=gen, dtype=x.dtype) * valid[..., None]
    z_norm = (valid.sum(1).to(x.dtype) * x.shape[-1]).sqrt()[:, None, None]
    g_norm = (g * g * valid[..., None]).sum(dim=(1, 2)).sqrt()[:, None, None]
    step = 2 * (snr * z_norm / g_norm.clamp_min(1e-12)) ** 2
    x_mean = x + step * g * valid[..., None]
    return x_mean + torch.sqrt(2 * step * noise_scale) * z, x_mean


def _before_em(score_fn, sde, x, t, dt, valid, gen, noise=True):
    g2 = sde.diffusion(t)[:, None, None] ** 2
    x_mean = x + g2 * score_fn(x, t) * dt * valid[..., None]
    if not noise:
        return x_mean, x_mean
    z = torch.randn(x.shape, generator=gen, dtype=x.dtype) * valid[..., None]
    return x_mean + torch.sqrt(g2 * dt) * z, x_mean


def _before_step(index, phase, k, t, sde, x, x_mean):
    sigma = float(sde.marginal_std(torch.tensor(float(t), dtype=torch.float64)))
    return Step(index, phase, k, float(t), sigma, x, x_mean)


def _before_fpc(score_fn, sde, x, valid, config, gen):
    ts = time_grid(config.t0, config.eps, config.steps)
    dt = float(ts[0] - ts[1])
    index = 0
    for k, t in enumerate(ts[:-1].tolist()):
        tb = torch.full((x.shape[0],), float(t), dtype=x.dtype)
        for _ in range(config.corrector_steps):
            x, x_mean = _before_langevin(score_fn, x, tb, valid, config.snr, 1.0, gen)
            yield _before_step(index, "corrector", k, t, sde, x, x_mean)
            index += 1
        x, x_mean = _before_em(score_fn, sde, x, tb, dt, valid, gen)
        yield _before_step(index, "predictor", k, t, sde, x, x_mean)
        index += 1
    t = float(ts[-1])
    tb = torch.full((x.shape[0],), t, dtype=x.dtype)
    cf = config.final_corrector_steps
    for i in range(cf):
        x, x_mean = _before_langevin(score_fn, x, tb, valid, config.snr, (1 - i / cf) ** config.decay, gen)
        yield _before_step(index, "final-corrector", config.steps - 1, t, sde, x, x_mean)
        index += 1
    x, x_mean = _before_em(score_fn, sde, x, tb, dt, valid, gen, noise=False)
    yield _before_step(index, "final-predictor", config.steps - 1, t, sde, x, x_mean)


def run_once(path: str, model: ScoreNet, cond, config: SamplerConfig, gen: torch.Generator, score=None):
    """One FPC run of `path` ("before", "after", "reference"); returns the final poses."""
    valid = cond.valid
    if path == "before":
        fn = lambda x, t: model.score_autograd(x, t, cond)  # noqa: E731
        last = None
        for last in _before_fpc(fn, model.sde, initial_state(model.sde, valid, gen), valid, config, gen):
            pass
        return last.x_mean
    score = score or {"after": model.score, "reference": model.score_reference}[path]
    fn = lambda x, t: score(x, t, cond)  # noqa: E731
    return sample_final(fn, model.sde, initial_state(model.sde, valid, gen), valid, config, gen)


def with_precision(model: ScoreNet, precision: str, fn):
    """fn() with the model's edge matmuls in `precision` (ScoreNet.set_edge_precision), fp32 after."""
    model.set_edge_precision(precision)
    try:
        return fn()
    finally:
        model.set_edge_precision("fp32")


def timed_together(fns: dict, repeats: int) -> dict:
    """Median seconds of each fn(r) over `repeats` rounds after one warm-up round, the fns taking turns
    within each round: on a shared machine whose speed drifts by tens of percent over minutes, rows
    timed side by side compare fairly where rows timed one block after another do not."""
    times = {name: [] for name in fns}
    for r in range(repeats + 1):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(r)
            if r:
                times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def timed(fn, repeats: int) -> float:
    """Median seconds of `repeats` calls of fn(r) after one warm-up call (`timed_together` of one fn)."""
    return timed_together({"fn": fn}, repeats)["fn"]


def update_flops(model: ScoreNet, cond) -> int:
    """FLOPs of one score evaluation (the sampler's own arithmetic is negligible beside it)."""
    x = torch.zeros(cond.valid.shape + (6,))
    t = torch.full((x.shape[0],), 0.5)
    cond.cache.clear()
    with FlopCounterMode(display=False) as counter:
        model.score(x, t, cond)
    cond.cache.clear()
    return counter.get_total_flops()


def matmul_gflops(threads: int) -> float:
    """The rate of a plain (1000, 256) @ (256, 256) matmul, the shape of the edge MLP at K = 10."""
    a, w = torch.randn(1000, 256), torch.randn(256, 256)
    for _ in range(20):
        a @ w
    n = 300
    t0 = time.perf_counter()
    for _ in range(n):
        a @ w
    return 2 * 1000 * 256 * 256 * n / (time.perf_counter() - t0) / 1e9


def make_condition(model: ScoreNet, parts: int, samples: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    pcs = torch.randn(1, parts, 1000, 3, generator=gen)
    instance = torch.zeros(1, parts, 20)
    instance[0, 1, 0] = instance[0, 2, 1] = 1  # two equivalent parts, as most shapes have
    return model.condition(pcs, instance, torch.ones(1, parts, dtype=torch.bool)).repeat(samples), pcs[0]


def part_count_buckets(parts: list[int], max_waste: float = 1.3) -> list[list[int]]:
    """Shape indices grouped by part count: sorted, a group grows while its padded edge count
    (members x max parts^2) stays within max_waste of its real edge count (sum of parts^2)."""
    order = sorted(range(len(parts)), key=lambda i: parts[i])
    groups: list[list[int]] = []
    for i in order:
        g = groups[-1] if groups else None
        if g and (len(g) + 1) * parts[i] ** 2 <= max_waste * (sum(parts[j] ** 2 for j in g) + parts[i] ** 2):
            g.append(i)
        else:
            groups.append([i])
    return groups


def batched_condition(model: ScoreNet, members: list[int], samples: int):
    """One padded Condition for shapes `members` of EVAL_PARTS (as make_condition draws them), K each."""
    P = max(EVAL_PARTS[i] for i in members)
    pcs = torch.zeros(len(members), P, 1000, 3)
    instance = torch.zeros(len(members), P, 20)
    valid = torch.zeros(len(members), P, dtype=torch.bool)
    for b, i in enumerate(members):
        n = EVAL_PARTS[i]
        pcs[b, :n] = torch.randn(1, n, 1000, 3, generator=torch.Generator().manual_seed(i))[0]
        instance[b, 1, 0] = instance[b, 2, 1] = 1
        valid[b, :n] = True
    return model.condition(pcs, instance, valid).repeat(samples)


def run_batched(model: ScoreNet, groups, conds, config: SamplerConfig, seed: int, samples: int):
    """Each group in one pass, every shape with its own generator (ShapeNoise)."""
    out = []
    for members, cond in zip(groups, conds):
        noise = ShapeNoise([torch.Generator().manual_seed(seed * 1000 + i) for i in members],
                           [samples] * len(members), [EVAL_PARTS[i] for i in members])
        fn = lambda x, t: model.score(x, t, cond)  # noqa: E731
        out.append(sample_final(fn, model.sde, initial_state(model.sde, cond.valid, noise), cond.valid, config, noise))
    return out


def row(name: str, seconds: float, updates: int, flops: int, gflops_mm: float) -> dict:
    per_update = seconds / updates
    return {"case": name, "seconds": round(seconds, 4), "ms_per_update": round(per_update * 1e3, 4),
            "mflop_per_update": round(flops / 1e6, 2), "gflops": round(flops / per_update / 1e9, 1),
            "overhead_ms_per_update": round((per_update - flops / (gflops_mm * 1e9)) * 1e3, 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reference-repeats", type=int, default=2)
    ap.add_argument("--compile", action="store_true", help="also time torch.compile (inductor) of the score")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    config = SamplerConfig(sampler="fpc", steps=250, final_corrector_steps=50)
    U = config.num_updates()
    rows, notes = [], {}
    gf_mm = matmul_gflops(args.threads)
    with torch.inference_mode():
        model = ScoreNet(ModelConfig()).eval()  # paper-sized: PointNet 64-64-64-128-1024, feat 256
        for K, name in ((10, "10 samples"), (1, "1 sample")):
            cond, _ = make_condition(model, 10, K, seed=0)
            flops = update_flops(model, cond)
            runs = {path: (lambda r, path=path: run_once(path, model, cond, config, torch.Generator().manual_seed(r)))
                    for path in ("before", "after")}
            runs["after, --precision bf16"] = lambda r: with_precision(
                model, "bf16", lambda: run_once("after", model, cond, config, torch.Generator().manual_seed(r)))
            for path, s in timed_together(runs, args.repeats).items():
                rows.append(row(f"{name}, {path}", s, U, flops, gf_mm))
            if K == 10:
                s = timed(lambda r: run_once("reference", model, cond, config, torch.Generator().manual_seed(r)),
                          args.reference_repeats)
                rows.append(row(f"{name}, per-edge reference", s, U, update_flops_reference(model, cond), gf_mm))
            if args.compile:
                compiled = torch.compile(model.score, dynamic=False)
                t0 = time.perf_counter()
                try:
                    compiled(torch.zeros(cond.valid.shape + (6,)), torch.full((K,), 0.5), cond)
                except Exception as e:  # noqa: BLE001 - report a failed compile, keep the other rows
                    notes[f"compile_failed_k{K}"] = f"{type(e).__name__}: {e}"[:200]
                    continue
                notes[f"compile_warmup_seconds_k{K}"] = round(time.perf_counter() - t0, 2)
                s = timed(lambda r: run_once("after", model, cond, config, torch.Generator().manual_seed(r),
                                             score=compiled), args.repeats)
                rows.append(row(f"{name}, after + torch.compile", s, U, flops, gf_mm))

        # eval-shaped: 10 shapes of mixed part counts, K = 10, one shape after another.
        small = ScoreNet(SHIPPED).eval()
        shapes = [make_condition(small, p, 10, seed=i) for i, p in enumerate(EVAL_PARTS)]
        flops = sum(update_flops(small, c) for c, _ in shapes)
        runs = {path: (lambda r, path=path: [run_once(path, small, c, config, torch.Generator().manual_seed(r))
                                             for c, _ in shapes]) for path in ("before", "after")}
        runs["after, --precision bf16"] = lambda r: with_precision(small, "bf16", lambda: runs["after"](r))
        for path, s in timed_together(runs, max(1, args.repeats // 2)).items():
            rows.append(row(f"eval-shaped (10 shapes, K 10), {path}", s, U, flops, gf_mm))
        groups = part_count_buckets(list(EVAL_PARTS))
        conds = [batched_condition(small, g, 10) for g in groups]
        flops_b = sum(update_flops(small, c) for c in conds)
        s = timed(lambda r: run_batched(small, groups, conds, config, r, 10), max(1, args.repeats // 2))
        rows.append(row(f"eval-shaped, after, {len(groups)} padded batches", s, U, flops_b, gf_mm))
        notes["eval_batches_part_counts"] = [[EVAL_PARTS[i] for i in g] for g in groups]
        poses = [torch.cat([run_once("after", small, c, config, torch.Generator().manual_seed(0))[..., :3],
                            torch.ones(10, c.valid.shape[1], 1), torch.zeros(10, c.valid.shape[1], 3)], -1)
                 for c, _ in shapes]  # sampled translations, identity rotations: a realistic spread
        subs = [pcs[:, :DIVERSITY_POINTS] for _, pcs in shapes]
        s = timed(lambda r: [pairwise_shape_chamfer(sub, p) for sub, p in zip(subs, poses)], 2)
        notes["qds_scd_seconds_10_shapes_kdtree"] = round(s, 4)
    before = {r["case"].rsplit(", ", 1)[0]: r["seconds"] for r in rows if r["case"].endswith("before")}
    after = {r["case"].rsplit(", ", 1)[0]: r["seconds"] for r in rows if r["case"].endswith("after")}
    bf16 = {r["case"].split(", after")[0]: r["seconds"] for r in rows if r["case"].endswith("bf16")}
    batched = [r["seconds"] for r in rows if "padded batches" in r["case"]]
    after["eval-shaped (10 shapes, K 10)"] = min([after["eval-shaped (10 shapes, K 10)"]] + batched)
    speedups = {k: round(before[k] / after[k], 2) for k in before}  # eval-shaped: the faster of its "after" rows
    speedups_bf16 = {k: round(before[k] / bf16[k], 2) for k in before}
    targets, misses = {}, {}
    for label, times, ups in (("fp32 (default)", after, speedups), ("--precision bf16", bf16, speedups_bf16)):
        for goal, met, miss in (
                ("10 samples <= 0.9 s", times["10 samples"] <= 0.9, f"{times['10 samples'] - 0.9:+.3f} s"),
                ("1 sample <= 0.2 s", times["1 sample"] <= 0.2, f"{times['1 sample'] - 0.2:+.3f} s"),
                ("eval-shaped >= 1.5x", ups["eval-shaped (10 shapes, K 10)"] >= 1.5,
                 f"{ups['eval-shaped (10 shapes, K 10)'] - 1.5:+.2f}x")):
            targets[f"{goal}, {label}"] = met
            misses[f"{goal}, {label}"] = miss  # time over the target (+) or under it (-); speed-up over 1.5x
    result = {"rows": rows, "speedup_after_over_before": speedups, "speedup_bf16_over_before": speedups_bf16,
              "targets_met": targets, "target_margins": misses,
              "matmul_gflops": round(gf_mm, 1), "updates": U, "threads": args.threads, **notes,
              "torch": torch.__version__, "cpu_count": os.cpu_count()}
    head = f"{'case':<48}{'s':>8}{'ms/upd':>9}{'MFLOP/upd':>11}{'GFLOP/s':>9}{'overhead ms/upd':>17}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:<48}{r['seconds']:>8.3f}{r['ms_per_update']:>9.3f}{r['mflop_per_update']:>11.1f}"
              f"{r['gflops']:>9.1f}{r['overhead_ms_per_update']:>17.3f}")
    print(f"plain matmul: {gf_mm:.1f} GFLOP/s; {U} updates; {args.threads} threads")
    print("speed-up after / before:", speedups)
    print("speed-up after bf16 / before:", speedups_bf16)
    for k, v in targets.items():
        print(f"target {k}: {'met' if v else 'MISSED'} ({misses[k]})")
    for k, v in notes.items():
        print(f"{k}: {v}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


def update_flops_reference(model: ScoreNet, cond) -> int:
    x = torch.zeros(cond.valid.shape + (6,))
    with FlopCounterMode(display=False) as counter:
        model.score_reference(x, torch.full((x.shape[0],), 0.5), cond)
    return counter.get_total_flops()


if __name__ == "__main__":
    main()
