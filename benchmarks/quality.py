"""Quality per CPU hour: train a named recipe for fixed minutes on a fixed file, then score it in full.

    python benchmarks/quality.py --recipe shipped --minutes 20
    python benchmarks/quality.py --recipe uniform_t --minutes 20 --category chair
    python benchmarks/quality.py --recipe attention --steps 3430

--steps N trains exactly N steps instead (its cosine over the steps, no time budget): rows from
machines of different speed compare at equal steps, not at equal minutes. 3430 steps is what the
`attention` row's 20 minutes gave on the machine of its first rows.

The training file (--train-shapes shapes of the compositional generator, seed 0) and the validation
split (--val-shapes shapes, seed 4242, never used for training), both `--merge v4` as the first rows'
files were made before merge modes existed, are generated once under
runs/quality/ and reused, so every recipe sees the same data. Each run trains from scratch for
--minutes of wall time (both cores, nothing else heavy beside it), then samples K (--samples)
assemblies of every validation shape with FPC N 250 + C_F 50 and prints one row:

- the share of samples with every part placed (success), mean per-sample PA and best-of-K PA, CA,
  and best-of-K SCD;
- the training examples per second and the loss at the start, middle and end of the run;
- how the misplaced parts are wrong (`metrics.failure_modes`): translation only, rotation only,
  both, swapped with another kind of part, and the median distance of a misplaced part's centre
  from its place (shape units).

The row is appended to --json (docs/results/quality.json by default), one per recipe and budget.
A recipe is a set of TrainConfig overrides (RECIPES). "shipped" is TrainConfig's defaults, the paper's
EdgeConv net, as the first shipped checkpoints were trained; those shipped now are the part-attention
net, the `attention` recipe, trained longer.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from scorepa_viz import collate, load_checkpoint
from scorepa_viz.assemble import assemble
from scorepa_viz.data.commands import GenerateConfig, generate_file
from scorepa_viz.data.h5format import ShapeFile
from scorepa_viz.geometry import pose6_to_pose7
from scorepa_viz.metrics import assembly_metrics, failure_modes
from scorepa_viz.paths import REPO_ROOT
from scorepa_viz.sampler_settings import SamplerConfig
from scorepa_viz.train import CPU_MODEL, OptimConfig, TrainConfig, read_log, run_training

ROOT = REPO_ROOT / "runs" / "quality"
VAL_SEED = 4242

ATTENTION_NET = replace(CPU_MODEL, net="attention")  # the part-attention net at the CPU sizes

# name -> (what it changes, TrainConfig overrides)
RECIPES = {
    "shipped": ("TrainConfig's defaults: the paper's EdgeConv net", {}),
    "uniform_t": ("t ~ U(eps, 1) as the paper draws it (shipped: 70 % log-uniform in sigma)", {"log_std_frac": 0.0}),
    "all_small_sigma": ("every training time log-uniform in sigma", {"log_std_frac": 1.0}),
    "points_256": ("the encoder sees 256 points per part (shipped: 128)",
                   {"score_net": replace(CPU_MODEL, encoder_points=256)}),
    "wide_net": ("feature width 192 (shipped: 128)", {"score_net": replace(CPU_MODEL, feat_len=192)}),
    "attention": ("part attention: 4 self-attention blocks over part tokens with a relative-translation bias "
                  "(shipped: the paper's 3 EdgeConv layers)", {"score_net": ATTENTION_NET}),
    "attention_no_rel": ("part attention without the relative-translation bias",
                         {"score_net": replace(ATTENTION_NET, relative_bias=False)}),
    "attention_rel_values": ("part attention whose messages also carry the sender's translation from the receiver "
                             "(relative values; shipped: the logit bias only)",
                             {"score_net": replace(ATTENTION_NET, relative_values=True)}),
    "stretch_0.15": ("each training shape stretched per axis by up to 15 % (labels kept true; shipped: none)",
                     {"stretch": 0.15}),
    "attention_stretch": ("part attention, and each training shape stretched per axis by up to 15 %",
                          {"score_net": ATTENTION_NET, "stretch": 0.15}),
    "many_parts": ("shapes drawn with probability proportional to their part count (shipped: uniform)",
                   {"part_count_power": 1.0}),
    "attention_many_parts": ("part attention, shapes drawn with probability proportional to their part count",
                             {"score_net": ATTENTION_NET, "part_count_power": 1.0}),
    "attention_small_sigma": ("part attention, every training time log-uniform in sigma (shipped: 70 %)",
                              {"score_net": ATTENTION_NET, "log_std_frac": 1.0}),
    "ema_0.9995": ("EMA decay 0.9995 (shipped: 0.999)", {"optim": replace(OptimConfig(), ema_decay=0.9995)}),
    "lr_3e-4": ("learning rate 3e-4 (shipped: 1e-3)", {"optim": replace(OptimConfig(), lr=3e-4)}),
}


def data(category: str, name: str, num: int, seed: int) -> Path:
    path = ROOT / f"{category}_{name}_{num}.h5"
    if not path.exists():  # merge v4: the part counts of the files the first rows were measured on
        generate_file(GenerateConfig(category=category, out=path, split=name, num=num, seed=seed, workers=2,
                                     merge="v4"))
    return path


def train(args, train_file: Path) -> tuple[Path, Path]:
    what, overrides = RECIPES[args.recipe]
    if args.steps is None:
        run = ROOT / f"{args.category}_{args.recipe}_{args.minutes:g}min"
        budget = {"steps": 10**6, "time_budget_min": args.minutes}
    else:
        run = ROOT / f"{args.category}_{args.recipe}_{args.steps}steps"
        budget = {"steps": args.steps, "time_budget_min": None}
    cfg = TrainConfig(category=args.category, data=str(train_file), out=str(run), overwrite=True,
                      **budget, **overrides)
    print(f"recipe {args.recipe}: {what}", flush=True)
    return run_training(cfg), run


def score(args, checkpoint: Path, val_file: Path) -> dict:
    model = load_checkpoint(checkpoint, category=args.category, kind="score").model
    shapes = ShapeFile(val_file, category=args.category, load_meshes=False)
    config = SamplerConfig.for_category(args.category)
    gen, shuffle = torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)
    whole = placed = best_placed = parts = best_ca = 0
    scd, modes = [], {}
    samples = 0
    for i in tqdm(range(len(shapes)), desc="score"):
        batch = collate([shapes[i]], shuffle=True, generator=shuffle)
        pred7 = pose6_to_pose7(assemble(model, batch, config, args.samples, gen)[0])
        m = assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                             batch.contact_points[0], batch.valid[0], with_diversity=False, sym=batch.sym[0])
        per_sample = m.part_correct.sum(-1)
        whole += int((per_sample == m.n_parts).sum())
        placed += int(per_sample.sum())
        best_placed += int(per_sample.max())
        parts += m.n_parts
        samples += args.samples
        best_ca += float(m.ca.max())
        scd.append(float(m.scd.min()))
        f = failure_modes(batch.part_pcs[0], m.matched_pose7, batch.poses7[0], batch.geo_part_ids[0], batch.valid[0])
        for k, v in f.items():
            modes[k] = modes.get(k, [] if isinstance(v, list) else 0) + v
    wrong = max(modes["misplaced"], 1)
    return {"success": 100 * whole / samples, "pa_mean": 100 * placed / (parts * args.samples),
            "pa": 100 * best_placed / parts, "ca": 100 * best_ca / len(shapes), "scd": statistics.mean(scd),
            "misplaced": modes["misplaced"], "parts_scored": modes["parts"],
            "translation_only": round(100 * modes["translation"] / wrong, 1),
            "rotation_only": round(100 * modes["rotation"] / wrong, 1),
            "both": round(100 * modes["both"] / wrong, 1), "combined": round(100 * modes["combined"] / wrong, 1),
            "swapped": round(100 * modes["swapped"] / wrong, 1),
            "median_centre_error": statistics.median(modes["translation_errors"]) if modes["translation_errors"] else 0.0}


def curve(run: Path) -> dict:
    lines = read_log(run / "log.jsonl")
    losses = [r["loss"] for r in lines]
    third = max(len(losses) // 10, 1)
    return {"steps": lines[-1]["step"], "seconds": lines[-1]["elapsed_s"],
            "loss_start": statistics.mean(losses[:third]), "loss_middle": statistics.mean(losses[len(losses) // 2:][:third]),
            "loss_end": statistics.mean(losses[-third:])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="shipped", choices=sorted(RECIPES))
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--steps", type=int, default=None, help="train exactly this many steps instead of --minutes")
    ap.add_argument("--category", default="chair", choices=("chair", "table", "lamp"))
    ap.add_argument("--train-shapes", type=int, default=6000)
    ap.add_argument("--val-shapes", type=int, default=48)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--json", default=str(REPO_ROOT / "docs" / "results" / "quality.json"))
    args = ap.parse_args()
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    train_file = data(args.category, "train", args.train_shapes, 0)
    val_file = data(args.category, "val", args.val_shapes, VAL_SEED)
    start = time.perf_counter()
    checkpoint, run = train(args, train_file)
    c = curve(run)
    optim = RECIPES[args.recipe][1].get("optim", OptimConfig())
    batch = optim.batch_size * optim.noise_levels  # denoising examples a step
    row = {"recipe": args.recipe, "category": args.category,
           **({"minutes": args.minutes} if args.steps is None else {"fixed_steps": args.steps}),
           "train_shapes": args.train_shapes, "val_shapes": args.val_shapes, "samples": args.samples,
           "examples_per_s": round(c["steps"] * batch / max(c["seconds"], 1e-9), 1), **c,
           **score(args, checkpoint, val_file), "wall_minutes": round((time.perf_counter() - start) / 60, 1)}
    print(" · ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)
    path = Path(args.json)
    rows = json.loads(path.read_text())["rows"] if path.exists() else []
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rows": rows + [row]}, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
