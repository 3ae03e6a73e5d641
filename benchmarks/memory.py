"""Resident memory of a viewer session driven from the Python API with no browser attached (issue 18).

One `Session` on a `viser.ViserServer` that no client ever connects to, sampling the category's test
shapes one after another (`Session.sample(config, shape, seed=run)` then `wait()`), as a script or a
notebook drives it. Every `--every` runs it prints the process's resident set (VmRSS from
/proc/self/status, or psutil when installed) and the server's persistent message buffer (what viser
keeps to replay to a browser that connects later): its message count and their payload bytes. At
the end: the growth from the end of the warm-up (`--warmup` runs) to the last run, and per run.
`--without-bounds` measures the session as it was before issue 18's fix: its malloc-arena cap, the
trim after each run and the clean-up of viser's replay buffer turned off (session.py).

    python benchmarks/memory.py --runs 200 --json mem.json
    python benchmarks/memory.py --runs 200 --without-bounds
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import torch


def rss_mb() -> float:
    """This process's resident set size, MiB."""
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status and no psutil")


def buffer_stats(server) -> tuple[int, float]:
    """(messages, payload MiB) held in the server's persistent (replay-to-new-clients) buffer."""
    buf = server._websock_server.get_message_buffer()  # no public accessor; diagnostics only
    with buf.buffer_lock:
        messages = list(buf.message_from_id.values())
    return len(messages), sum(_payload(vars(m)) for m in messages) / 2**20


def _payload(v, depth: int = 0) -> int:
    """Bytes of the arrays, bytes and strings inside a message's fields (nested props included)."""
    if hasattr(v, "nbytes"):
        return int(v.nbytes)
    if isinstance(v, (bytes, str)):
        return len(v)
    if depth > 4:
        return 0
    if isinstance(v, dict):
        return sum(_payload(x, depth + 1) for x in v.values())
    if isinstance(v, (list, tuple)):
        return sum(_payload(x, depth + 1) for x in v)
    if hasattr(v, "__dict__"):
        return _payload(vars(v), depth + 1)
    return 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="sampling runs (default 200)")
    ap.add_argument("--every", type=int, default=20, help="print a line every this many runs")
    ap.add_argument("--warmup", type=int, default=20, help="runs before the growth is measured from")
    ap.add_argument("--category", default="chair")
    ap.add_argument("--steps", type=int, default=20,
                    help="sampler N (C_F = N / 5): 20 keeps 200 runs under 3 minutes on 2 cores")
    ap.add_argument("--k", type=int, default=4, help="samples per run")
    ap.add_argument("--shapes", type=int, default=5, help="cycle over the first this many test shapes")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--without-bounds", action="store_true",
                    help="turn off the session's memory bounds (the behaviour before issue 18)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args()
    if args.runs < 1 or args.every < 1 or not 0 <= args.warmup < args.runs:
        sys.exit("memory.py: need --runs >= 1, --every >= 1 and 0 <= --warmup < --runs")
    torch.set_num_threads(args.threads)

    import viser

    from scorepa_viz.app import Session, session as session_module
    from scorepa_viz.app.resources import load_resources
    from scorepa_viz.configs import Source
    from scorepa_viz.samplers import SamplerConfig

    if args.without_bounds:
        for hook in ("limit_malloc_arenas", "return_freed_memory", "drop_spent_removals"):
            setattr(session_module, hook, lambda *a: None)
    res = load_resources(Source(category=args.category), max_fps=30.0)
    config = SamplerConfig.for_category(args.category, steps=args.steps, final_corrector_steps=max(args.steps // 5, 1))
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, res)  # attached to the server: no browser tab, nobody drains the buffer
    n_shapes = min(args.shapes, len(res.shapes))

    samples: list[dict] = []
    start_rss, t0 = rss_mb(), time.perf_counter()
    print(f"start: RSS {start_rss:.1f} MiB; {args.runs} runs of {config.num_updates()} updates x K {args.k}, "
          f"{n_shapes} shapes", flush=True)
    for run in range(1, args.runs + 1):
        session.sample(config, shape=(run - 1) % n_shapes, k=args.k, seed=run)
        if not session.wait(120.0) or session.state != "done":
            sys.exit(f"memory.py: run {run} ended in state {session.state!r}")
        if run % args.every == 0 or run == args.warmup or run == args.runs:
            gc.collect()
            messages, payload = buffer_stats(server)
            row = {"run": run, "rss_mb": round(rss_mb(), 1), "buffer_messages": messages,
                   "buffer_payload_mb": round(payload, 2), "notices": len(session.notices),
                   "seconds": round(time.perf_counter() - t0, 1)}
            samples.append(row)
            if run % args.every == 0 or run == args.runs:
                print(f"run {run:4d}: RSS {row['rss_mb']:7.1f} MiB · buffer {messages} messages, {payload:.2f} MiB"
                      f" · {row['seconds']:.0f} s", flush=True)
    session.close()
    server.stop()

    base = next(r for r in samples if r["run"] == args.warmup) if args.warmup else {"run": 0, "rss_mb": start_rss}
    last = samples[-1]
    growth = last["rss_mb"] - base["rss_mb"]
    per_run_kb = 1024 * growth / max(last["run"] - base["run"], 1)
    run_s = (last["seconds"] - base.get("seconds", 0.0)) / max(last["run"] - base["run"], 1)
    print(f"mean run after warm-up: {run_s:.2f} s")
    print(f"growth after warm-up (run {base['run']} -> {last['run']}): {growth:+.1f} MiB ({per_run_kb:+.1f} KiB/run)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "start_rss_mb": round(start_rss, 1), "samples": samples,
                       "growth_after_warmup_mb": round(growth, 1), "growth_per_run_kb": round(per_run_kb, 1),
                       "mean_run_s": round(run_s, 3),
                       "pid": os.getpid()}, f, indent=1)


if __name__ == "__main__":
    main()
