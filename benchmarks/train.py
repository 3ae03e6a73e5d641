"""Time training steps of the shipped recipe on generated shapes, broken down by stage.

A step, as `scorepa_viz.train` takes it, split at the part features so that each stage can be
timed on its own (the gradients are the same as one backward through both):
data and collate; PointNet encoder forward; graph (EdgeConv) forward over the chunks of shapes;
graph backward; encoder backward; optimiser step and EMA. Reports denoising examples per second
(shapes x (t, noise) draws), the FLOPs of a step from torch's FLOP counter, the achieved GFLOP/s and
a plain matmul's GFLOP/s measured in the same run. Three recipes side by side, in one process:
"shipped" (both cores in one job, the official graph, the channels-last PointNet and max-with-indices
pooling, bfloat16 autocast where the CPU has it); "session-3" (the same recipe as it ran before those
changes: float32 and the reference layer forms); "previous" (one thread, as the first shipped
checkpoints were trained: two one-thread jobs sharing the machine, the self-loop graph, float32 and
the reference forms).

    python benchmarks/train.py --steps 20 --json t.json
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from dataclasses import replace

import torch
from torch.utils.flop_counter import FlopCounterMode

from scorepa_viz.data.dataset import collate
from scorepa_viz.data.generate import generate_records
from scorepa_viz.loss import dsm_loss
from scorepa_viz.model import EdgeConv
from scorepa_viz.train import CPU_MODEL, OptimConfig, TrainConfig, autocast_dtype, build_network

STAGES = ("data", "encoder_fwd", "graph_fwd", "graph_bwd", "encoder_bwd", "optim_ema")


def matmul_gflops(n: int = 1024, repeats: int = 20) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n**3 * repeats / (time.perf_counter() - t0) / 1e9


def reference_aggregate(conv: EdgeConv, centre, neigh, valid, edges=None):
    """EdgeConv.aggregate as it was before max-with-indices pooling (amax under autograd too)."""
    msg = conv.lin2(torch.relu(centre[:, :, None, :] + neigh[:, None, :, :]))
    if edges is not None:
        msg = msg.masked_fill(~edges[..., None], float("-inf"))
    out = msg.amax(dim=2)
    return out if valid is None else out.masked_fill(~valid[..., None], 0.0)


def one_step(cfg: TrainConfig, net, ema, opt, records, gen, times: dict | None) -> None:
    """One optimiser step of the recipe in `cfg`; adds each stage's seconds to `times` when given."""
    clock = [time.perf_counter()]

    def lap(name):
        now = time.perf_counter()
        if times is not None:
            times[name].append(now - clock[0])
        clock[0] = now

    o = cfg.optim
    idx = torch.randint(len(records), (o.batch_size,), generator=gen).tolist()
    batch = collate([records[i] for i in idx], shuffle=True, generator=gen)
    keep = torch.randperm(batch.part_pcs.shape[2], generator=gen)[: cfg.score_net.encoder_points]
    batch.part_pcs = batch.part_pcs[:, :, keep]
    lap("data")
    amp = autocast_dtype(cfg, torch.device("cpu"))
    autocast = functools.partial(torch.autocast, "cpu", dtype=amp or torch.bfloat16, enabled=amp is not None)
    with autocast():
        feat = net.encode_parts(batch.part_pcs, batch.valid)
    lap("encoder_fwd")
    feat_d = feat.detach().requires_grad_()
    with autocast():
        cond = net.condition_from_features(feat_d, batch.instance, batch.valid)
        counts = batch.valid.sum(1)
        order = torch.argsort(counts)
        loss = batch.poses6.new_zeros(())
        for rows in order.split(o.graph_chunk):
            p = int(counts[rows].max())
            part = dsm_loss(net, cond.subset(rows, p), batch.poses6[rows, :p], o.noise_levels, cfg.training_eps,
                            gen, cfg.log_std_frac)
            loss = loss + part * len(rows)
        loss = loss / len(order)
    lap("graph_fwd")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    lap("graph_bwd")
    feat.backward(feat_d.grad)
    lap("encoder_bwd")
    torch.nn.utils.clip_grad_norm_(net.parameters(), o.grad_clip)
    opt.step()
    with torch.no_grad():
        for pe, p in zip(ema.parameters(), net.parameters()):
            pe.lerp_(p, 1 - o.ema_decay)
    lap("optim_ema")


def bench_recipe(name: str, cfg: TrainConfig, threads: int, records, steps: int, reference: bool = False) -> dict:
    """reference: run the PointNet and EdgeConv pooling in their earlier forms (`forward_reference`,
    `reference_aggregate`), to time the recipe as it was."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    net, ema = build_network(cfg), build_network(cfg)
    if reference:
        net.part_encoder.forward = net.part_encoder.forward_reference
        for conv in net.convs:
            conv.aggregate = functools.partial(reference_aggregate, conv)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.optim.lr)
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):  # warm-up
        one_step(cfg, net, ema, opt, records, gen, None)
    with FlopCounterMode(display=False) as counter:
        one_step(cfg, net, ema, opt, records, gen, None)
    flops = counter.get_total_flops()
    times = {s: [] for s in STAGES}
    for _ in range(steps):
        one_step(cfg, net, ema, opt, records, gen, times)
    per_step = [sum(t) for t in zip(*times.values())]
    step_s = statistics.median(per_step)
    examples = cfg.optim.batch_size * cfg.optim.noise_levels
    return {"recipe": name, "threads": threads, "graph": cfg.score_net.graph, "precision": cfg.precision,
            "reference_forms": reference, "step_s": step_s,
            "stages_s": {s: statistics.median(v) for s, v in times.items()},
            "examples_per_s": examples / step_s, "gflop_per_step": flops / 1e9,
            "achieved_gflops": flops / step_s / 1e9, "matmul_gflops": matmul_gflops()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20, help="timed steps per recipe (median reported)")
    ap.add_argument("--shapes", type=int, default=64, help="generated chairs to draw batches from")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args()
    if args.steps < 1 or args.shapes < 1:
        ap.error("--steps and --shapes must be >= 1")
    records = list(generate_records("chair", args.shapes, seed=5, merge="v4"))  # the part counts of its first rows
    shipped = TrainConfig(score_net=CPU_MODEL, optim=OptimConfig())
    session3 = replace(shipped, precision="fp32")
    previous = replace(session3, score_net=replace(CPU_MODEL, graph="self-loops", instance_label="rank"))
    rows = [bench_recipe("shipped", shipped, 2, records, args.steps),
            bench_recipe("session-3", session3, 2, records, args.steps, reference=True),
            bench_recipe("previous", previous, 1, records, args.steps, reference=True)]
    amp = autocast_dtype(shipped, torch.device("cpu"))
    print(f"shipped precision: {'bfloat16 autocast' if amp else 'float32'} (--precision {shipped.precision})")
    head = f"{'recipe':<10}{'thr':>4}" + "".join(f"{s:>12}" for s in STAGES) + f"{'step s':>9}{'ex/s':>8}{'GFLOP':>7}{'GF/s':>7}{'mm GF/s':>9}"
    print(head)
    for r in rows:
        print(f"{r['recipe']:<10}{r['threads']:>4}" + "".join(f"{r['stages_s'][s] * 1e3:>10.1f}ms" for s in STAGES)
              + f"{r['step_s']:>9.3f}{r['examples_per_s']:>8.0f}{r['gflop_per_step']:>7.1f}"
              + f"{r['achieved_gflops']:>7.1f}{r['matmul_gflops']:>9.1f}")
    ratio = rows[0]["examples_per_s"] / rows[2]["examples_per_s"]
    ratio_s3 = rows[0]["examples_per_s"] / rows[1]["examples_per_s"]
    print(f"examples/s, shipped over previous: {ratio:.2f}x; over session-3: {ratio_s3:.2f}x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "ratio": ratio, "ratio_session3": ratio_s3, "steps": args.steps,
                       "shapes": args.shapes}, f, indent=2)


if __name__ == "__main__":
    main()
