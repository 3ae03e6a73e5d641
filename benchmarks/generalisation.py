"""Leave-one-out generalisation: train without one grammar option, then score shapes with and without it.

For each held-out tag (e.g. support=pedestal), in runs/generalisation/<category>/<tag>/:

1. generate a training split of the compositional generator that never draws the tag
   (`data generate --hold-out TAG`, --train-shapes shapes, both cores);
2. generate two test splits from the test seed: "seen" (the same hold-out, the option never
   appears) and "held-out" (`--require TAG`: every shape has it), --test-shapes shapes each.
   All three are merged `--merge to-count`, as the first rows were, so that rows stay comparable;
3. train the shipped checkpoints' recipe (the part-attention net, `--net edgeconv` for the paper's)
   for a fixed wall-time budget (--minutes), resumable: a second run of this command goes on from
   the saved state instead of starting again. `--stretch S` trains with each shape stretched per
   world axis by exp(U(-S, S)) (run folder run_stretch<S>, beside the unstretched run, on the same
   three files), to see whether the augmentation carries over to the held-out option. `--steps N`
   trains exactly N steps instead (its cosine over the steps, run folder run_<N>steps): a slower
   machine's row then compares with the 15-minute rows of a faster one by steps (they trained
   3600-4750), not by minutes;
4. evaluate both test splits (FPC N 250 + C_F 50, K --samples, our protocol) and print one row:
   seen and held-out best-of-K PA, their ratio (the target is >= 0.75), and the share of samples
   with every part placed. The rows are appended to --json.

    python benchmarks/generalisation.py --category chair --hold-out support=pedestal back=ladder --minutes 20

Every tag costs the training budget plus a few minutes of generation and evaluation on this
machine; run nothing else heavy beside it.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from dataclasses import replace
from pathlib import Path

from scorepa_viz.configs import Source
from scorepa_viz.data.commands import GenerateConfig, generate_file
from scorepa_viz.evaluate import EvalConfig, run_evaluation
from scorepa_viz.paths import REPO_ROOT, TEST_SPLIT_SEED
from scorepa_viz.train import CPU_MODEL, TrainConfig, read_log, run_training, train

ROOT = REPO_ROOT / "runs" / "generalisation"


def split(category: str, out: Path, num: int, seed: int, hold_out=(), require=(), name="train") -> Path:
    if not out.exists():
        generate_file(GenerateConfig(category=category, out=out, split=name, num=num, seed=seed, workers=2,
                                     hold_out=tuple(hold_out), require=tuple(require), merge="to-count"))
    return out


def evaluate(category: str, checkpoint: Path, data: Path, samples: int, out: Path) -> dict:
    rows = run_evaluation(EvalConfig(source=Source(category=category, checkpoint=checkpoint, data=data),
                                     samples=samples, methods=("fpc-300",), json_out=out))
    return rows[0]


def one(args, tag: str) -> dict:
    folder = ROOT / args.category / re.sub(r"[^a-z0-9_=]+", "_", tag)
    folder.mkdir(parents=True, exist_ok=True)
    train_file = split(args.category, folder / "train.h5", args.train_shapes, 0, hold_out=(tag,))
    seen = split(args.category, folder / "test_seen.h5", args.test_shapes, TEST_SPLIT_SEED, hold_out=(tag,), name="test")
    held = split(args.category, folder / "test_held_out.h5", args.test_shapes, TEST_SPLIT_SEED, require=(tag,),
                 name="test")
    suffix = f"_stretch{args.stretch:g}" if args.stretch else ""
    run = folder / (f"run{suffix}" if args.steps is None else f"run_{args.steps}steps{suffix}")
    budget = {"steps": 10**6, "time_budget_min": args.minutes} if args.steps is None else \
        {"steps": args.steps, "time_budget_min": None}
    cfg = TrainConfig(category=args.category, data=str(train_file), out=str(run), **budget,
                      resume=(run / "last.pt").exists(), threads=2,
                      score_net=replace(CPU_MODEL, net=args.net), stretch=args.stretch)
    start = time.perf_counter()
    checkpoint = run_training(cfg) if not cfg.resume else train(cfg)
    minutes = (time.perf_counter() - start) / 60
    a = evaluate(args.category, checkpoint, seen, args.samples, folder / f"seen{suffix}.json")
    b = evaluate(args.category, checkpoint, held, args.samples, folder / f"held_out{suffix}.json")
    row = {"category": args.category, "held_out": tag, "net": args.net, "stretch": args.stretch,
           "minutes": round(minutes, 1), "steps": read_log(run / "log.jsonl")[-1]["step"],
           **({} if args.steps is None else {"fixed_steps": args.steps}),
           "train_shapes": args.train_shapes, "test_shapes": args.test_shapes, "samples": args.samples,
           "seen_pa": a["pa"], "held_out_pa": b["pa"], "ratio": round(b["pa"] / max(a["pa"], 1e-9), 3),
           "seen_success": a.get("success"), "held_out_success": b.get("success"),
           "seen_ca": a["ca"], "held_out_ca": b["ca"]}
    print(f"{tag}: seen PA {row['seen_pa']:.1f}, held-out PA {row['held_out_pa']:.1f} (x{row['ratio']:.2f}); "
          f"samples whole {row['seen_success']}% / {row['held_out_success']}%", flush=True)
    return row


def row_key(row: dict) -> tuple:
    """What makes two rows the same measurement: a new one replaces the old (rows before --stretch have none)."""
    return row["category"], row["held_out"], row["net"], row.get("stretch", 0.0), row.get("fixed_steps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--category", default="chair", choices=("chair", "table", "lamp"))
    ap.add_argument("--hold-out", nargs="+", required=True, help="grammar tags, one run each (e.g. support=pedestal)")
    ap.add_argument("--minutes", type=float, default=20.0, help="training wall time per held-out tag")
    ap.add_argument("--steps", type=int, default=None, help="train exactly this many steps instead of --minutes")
    ap.add_argument("--net", default="attention", choices=("attention", "edgeconv"), help="the score net trained")
    ap.add_argument("--stretch", type=float, default=0.0,
                    help="training-time stretch per world axis, exp(U(-S, S)); 0 is off (the rows before)")
    ap.add_argument("--train-shapes", type=int, default=3000)
    ap.add_argument("--test-shapes", type=int, default=48)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--json", default=str(REPO_ROOT / "docs" / "results" / "generalisation.json"))
    args = ap.parse_args()
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    rows = [one(args, tag) for tag in args.hold_out]
    path = Path(args.json)
    kept = json.loads(path.read_text())["rows"] if path.exists() else []
    kept = [r for r in kept if row_key(r) not in {row_key(x) for x in rows}]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rows": kept + rows}, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
