"""Release a training run as the shipped checkpoint of its category, keeping the history.

    python scripts/release_checkpoint.py --category chair --run runs/long/chair_attention5 \
        --eval docs/results/chair_table1.json --eval-command "scorepa-viz eval ..." \
        --train-command "scorepa-viz train ..." --data-command "scorepa-viz data generate ..." \
        --data-note "what the data was" [--dry-run]

The run's own JSON (config, steps, wall time, validation) becomes checkpoints/C.json. From the old
checkpoint JSON it carries over the training history (one entry appended for this run), the total
wall time (this run's added), and the old release's steps, net, snr and v3 evaluation, nested under
training.previous_release. The evaluation block is rebuilt from the eval JSON (Table 1 form), its r
from the sampler the eval ran. The run's weights are copied over checkpoints/C.safetensors. --dry-run
prints the JSON and writes nothing.
"""

import argparse
import json
import shutil
import sys
from pathlib import Path

# The per-sample keys exist only for our protocol; the official protocol scores the best of K alone.
ROW_KEYS = ("ca", "pa", "scd", "qds", "wqds", "protocol", "samples", "shapes")
PER_SAMPLE_KEYS = ("pa_mean", "ca_mean", "success", "shapes_success")


def evaluation_rows(results: list[dict]) -> list[dict]:
    rows = []
    for r in results:
        row = {k: r[k] for k in ROW_KEYS}
        row.update({k: r[k] for k in PER_SAMPLE_KEYS if k in r})
        rows.append(row)
    return rows


def total_wall_time_s(training: dict) -> float:
    """Training minutes of every run behind a checkpoint, in seconds (a first release has one run)."""
    return training.get("total_wall_time_s", training["wall_time_s"])


def previous_release(old: dict) -> dict:
    training, evaluation = old["training"], old.get("evaluation", {})
    ours = [r for r in evaluation.get("rows", []) if r.get("protocol") == "ours"]
    entry = {
        "net": training["config"]["score_net"]["net"],
        "steps": training["steps"],
        "total_wall_time_s": total_wall_time_s(training),
        "snr": evaluation.get("snr"),
    }
    if ours:
        entry["evaluation_v3_ours"] = ours[0]
    if "previous_release" in training:
        entry["previous_release"] = training["previous_release"]
    return entry


def release(old: dict, new: dict, results: dict, args: argparse.Namespace) -> dict:
    training = new["training"]
    cfg = training["config"]
    entry = {
        "run": args.run.as_posix(),
        "init": args.init_note,
        "data": args.data_note,
        "data_commands": args.data_command,
        "lr": cfg["optim"]["lr"],
        "precision": args.precision,
        "steps": training["steps"],
        "wall_time_s": training["wall_time_s"],
        "command": args.train_command,
    }
    old_training = old["training"]
    training["history"] = [*old_training.get("history", []), entry]
    training["total_wall_time_s"] = round(total_wall_time_s(old_training) + training["wall_time_s"], 1)
    training["previous_release"] = previous_release(old)
    new["evaluation"] = {
        "command": args.eval_command,
        "data": args.eval_data,
        "method": results["results"][0]["method"],
        "snr": results["results"][0]["sampler"]["snr"],
        "rows": evaluation_rows(results["results"]),
    }
    return new


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--category", required=True, choices=("chair", "table", "lamp"))
    p.add_argument("--run", type=Path, required=True, help="the run folder, holding C.json and C.safetensors")
    p.add_argument("--eval", type=Path, required=True, help="the eval JSON (scorepa-viz eval --json) of this run")
    p.add_argument("--eval-command", required=True)
    p.add_argument("--eval-data", default="the fixed test split v3")
    p.add_argument("--train-command", required=True)
    p.add_argument("--data-command", action="append", default=[], help="one per training file")
    p.add_argument("--data-note", required=True)
    p.add_argument("--init-note", default="checkpoints/C.safetensors of the previous release (the runs above)")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--checkpoints", type=Path, default=Path("checkpoints"))
    p.add_argument("--dry-run", action="store_true")
    args = p.parse_args(argv)
    args.init_note = args.init_note.replace("C.safetensors", f"{args.category}.safetensors")

    run_json, run_weights = args.run / f"{args.category}.json", args.run / f"{args.category}.safetensors"
    for path in (run_json, run_weights, args.eval):
        if not path.is_file():
            print(f"error: {path} does not exist", file=sys.stderr)
            return 2
    old_path = args.checkpoints / f"{args.category}.json"
    old, new = json.loads(old_path.read_text()), json.loads(run_json.read_text())
    results = json.loads(args.eval.read_text())
    if results["settings"]["category"] != args.category:
        print(f"error: {args.eval} is an eval of {results['settings']['category']}", file=sys.stderr)
        return 2
    text = json.dumps(release(old, new, results, args), indent=1) + "\n"
    if args.dry_run:
        print(text)
        return 0
    old_path.write_text(text)
    shutil.copyfile(run_weights, args.checkpoints / f"{args.category}.safetensors")
    print(f"released {args.run} as {old_path} (+ {args.category}.safetensors)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
