"""Plot the training loss of runs/<category>/log.jsonl (mean over windows of steps) and, beside it, the
validation PA and CA logged during the run (the EMA weights, FPC on the run's validation shapes), into a PNG.

    python scripts/plot_loss.py --out docs/training_loss.png [--window 100] [runs/chair runs/table ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from scorepa_viz.train import read_log  # noqa: E402


def window_means(log: Path, window: int) -> tuple[list[int], list[float]]:
    """(last step of each window, mean loss over it) from one log.jsonl."""
    losses = [r["loss"] for r in read_log(log)]
    steps, means = [], []
    for start in range(0, len(losses) - window + 1, window):
        steps.append(start + window)
        means.append(sum(losses[start:start + window]) / window)
    return steps, means


def validation(log: Path) -> tuple[list[int], list[float], list[float]]:
    """(step, PA %, CA %) of every validation logged in one log.jsonl."""
    rows = [r for r in read_log(log) if "val" in r]
    return [r["step"] for r in rows], [r["val"]["pa"] for r in rows], [r["val"]["ca"] for r in rows]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="*", default=["runs/chair", "runs/table", "runs/lamp"])
    ap.add_argument("--out", default="docs/training_loss.png")
    ap.add_argument("--window", type=int, default=100)
    args = ap.parse_args()
    fig, (ax, vax) = plt.subplots(1, 2, figsize=(12, 4))
    runs = list(map(Path, args.runs))
    names = [run.name for run in runs]
    for run in runs:
        log = run / "log.jsonl"
        if not log.exists():
            print(f"skip {run}: no log.jsonl")
            continue
        steps, means = window_means(log, args.window)
        # Two runs of one category (runs/v3/lamp, runs/v4/lamp) are told apart by their folder's parent.
        name = run.name if names.count(run.name) == 1 else f"{run.parent.name}/{run.name}"
        line, = ax.plot(steps, means, label=name)
        print(f"{run.name}: " + ", ".join(f"{m:.1f}" for m in means[4::5]) + f" (every {5 * args.window} steps)")
        v_steps, pa, ca = validation(log)
        if v_steps:
            vax.plot(v_steps, pa, "o-", color=line.get_color(), label=f"{name} PA")
            vax.plot(v_steps, ca, "s--", color=line.get_color(), alpha=0.6, label=f"{name} CA")
            print(f"{run.name} validation PA / CA: " + ", ".join(f"{a:.0f}/{c:.0f}" for a, c in zip(pa, ca)))
    ax.set_xlabel("optimiser step")
    ax.set_ylabel(f"DSM loss (mean over {args.window} steps)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    vax.set_xlabel("optimiser step")
    vax.set_ylabel("validation PA / CA % (EMA weights)")
    vax.set_ylim(0, 100)
    vax.grid(alpha=0.3)
    if vax.lines:
        vax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
