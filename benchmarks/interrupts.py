"""Interrupt `eval`, `train`, `record` and `still` at many moments and count how each one exits (issue 23).

Every run is the real command in a subprocess. Each command first runs once to the end, to learn how
long it takes (T); then it is started again and again, and sent SIGINT or SIGTERM (taking turns) at
moments spread evenly over 0.1 s .. 1.1 T, so the signal lands in the imports, the loading, the work
and the writing alike. A clean exit is 130 (SIGINT) or 143 (SIGTERM) with exactly one line on stderr
("scorepa-viz: interrupted (SIGINT)"), no traceback, and no partial output file. A run the signal
reached after it had finished counts as "finished" (exit 0), not as a failure.

    python benchmarks/interrupts.py                        # 12 interrupts a command, 48 in all
    python benchmarks/interrupts.py --runs 4 --commands eval still
    python benchmarks/interrupts.py --json docs/results/interrupts.json

Exit status: 0 when every interrupted run was clean, 1 otherwise (the unclean ones are printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--score-net.feat-len", "16", "--score-net.pointnet-channels", "8", "16", "--score-net.encoder-points", "32",
        "--optim.batch-size", "4", "--optim.noise-levels", "2", "--optim.warmup-steps", "2",
        "--val-shapes", "1", "--val-samples", "1", "--val-every", "1000", "--threads", "1"]
# tqdm's bars, with a total ("eval: 40%|####  | 2/5 [00:01<00:01, 2.0it/s]") or without ("render: 3frame [00:02, 1.2frame/s]")
PROGRESS = re.compile(r"[^\r\n]*?\d+%\|[^|\r\n]*\|[^\]\r\n]*\]|[^\r\n]*?\d+\s?[A-Za-z]+ \[\d+:\d+[^\]\r\n]*\]")


def commands(work: Path) -> dict[str, tuple[list[str], Path | None]]:
    """name -> (the command's arguments, the output file it writes, if any)."""
    return {
        "eval": (["eval", "--category", "chair", "--samples", "4", "--shapes", "4", "--sampler.steps", "40",
                  "--json", str(work / "e.json")], work / "e.json"),
        "train": (["train", "--category", "chair", "--data", str(work / "train.h5"), "--out", str(work / "run"),
                   "--steps", "60", "--save-every", "20", "--overwrite", *TINY], None),
        "record": (["record", "--category", "chair", "--shape", "0", "--samples", "2", "--sampler.steps", "20",
                    "--sampler.final-corrector-steps", "4", "--duration", "2", "--size", "320x240",
                    "--out", str(work / "r.mp4")], work / "r.mp4"),
        "still": (["still", "--category", "chair", "--shape", "0", "--sampler.steps", "20",
                   "--sampler.final-corrector-steps", "4", "--sigmas", "5,0.3", "--panel", "200x200",
                   "--out", str(work / "s.png")], work / "s.png"),
    }


def message_lines(stderr: str) -> list[str]:
    return [rest for line in stderr.splitlines() if (rest := PROGRESS.sub("", line).strip())]


def run(args: list[str], delay: float | None, signum: int) -> tuple[int, str, float]:
    """(exit status, stderr, seconds): the command, sent `signum` after `delay` s (None: left to finish)."""
    start = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    try:
        if delay is not None:
            try:
                p.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                p.send_signal(signum)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, err, time.perf_counter() - start


def verdict(status: int, err: str, signum: int, output: Path | None, before: bytes | None) -> str:
    """"clean", "finished" (it ended before the signal), or what was wrong."""
    if status == 0:
        return "finished"
    lines = message_lines(err)
    if status != 128 + signum:
        return f"exit {status}" + (f" (killed by {signal.Signals(-status).name})" if status < 0 else "")
    if "Traceback" in err or lines != [f"scorepa-viz: interrupted ({signal.Signals(signum).name})"]:
        return f"stderr: {' | '.join(lines)[:300]}"
    if output is not None:
        now = output.read_bytes() if output.exists() else None
        if now != before:
            return "the output changed"
        partial = [p.name for p in output.parent.iterdir() if ".tmp-" in p.name]
        if partial:
            return f"left {partial[0]}"
    return "clean"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="interrupted runs per command")
    ap.add_argument("--commands", nargs="+", default=["eval", "train", "record", "still"])
    ap.add_argument("--json", type=Path, help="write every run's moment, signal and verdict here")
    args = ap.parse_args()
    rows, unclean = [], []
    with tempfile.TemporaryDirectory(prefix="scorepa-interrupts-") as tmp:
        work = Path(tmp)
        cmds = commands(work)
        if "train" in args.commands:
            subprocess.run([sys.executable, "-m", "scorepa_viz", "data", "generate", "--category", "chair",
                            "--num", "24", "--out", str(work / "train.h5")], cwd=ROOT, check=True,
                           capture_output=True)
        for name in args.commands:
            argv, output = cmds[name]
            status, err, took = run(argv, None, signal.SIGINT)
            if status != 0:
                print(f"{name}: the uninterrupted run failed ({status}): {err[-500:]}", file=sys.stderr)
                return 1
            counts: Counter[str] = Counter()
            for i in range(args.runs):
                delay = 0.1 + (1.1 * took - 0.1) * (i + 0.5) / args.runs
                signum = signal.SIGINT if i % 2 == 0 else signal.SIGTERM
                before = output.read_bytes() if output is not None and output.exists() else None
                status, err, _ = run(argv, delay, signum)
                v = verdict(status, err, signum, output, before)
                counts["clean" if v == "clean" else "finished" if v == "finished" else "unclean"] += 1
                rows.append({"command": name, "delay_s": round(delay, 2), "signal": signal.Signals(signum).name,
                             "status": status, "verdict": v})
                if v not in ("clean", "finished"):
                    unclean.append(rows[-1])
                print(f"  {name:6s} {signal.Signals(signum).name:7s} at {delay:6.2f} s of {took:5.1f} s: {v}", flush=True)
            print(f"{name}: {counts['clean']} clean, {counts['finished']} finished before the signal, "
                  f"{counts['unclean']} unclean (T = {took:.1f} s)", flush=True)
    total = Counter(r["verdict"] if r["verdict"] in ("clean", "finished") else "unclean" for r in rows)
    print(f"all: {total['clean']} clean, {total['finished']} finished, {total['unclean']} unclean of {len(rows)}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"runs": rows, "totals": dict(total), "cpu_count": os.cpu_count()}, indent=1))
    for r in unclean:
        print(f"UNCLEAN {r}", file=sys.stderr)
    return 0 if not unclean else 1


if __name__ == "__main__":
    sys.exit(main())
