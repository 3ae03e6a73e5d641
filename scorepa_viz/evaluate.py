"""Evaluation in the form of the paper's Table 1 (methods) and Table 2 (samplers).

Each method samples K assemblies per test shape; quality uses minimum matching over the K samples
(min SCD, best PA, best CA per shape), diversity uses QDS / WQDS over the K x K sample pairs.
Method names follow the paper: FPC-S means FPC with N + C_F = S update steps, e.g. fpc-300 is
N = 250, C_F = 50.

Two protocols score the same predictions: "ours" (`scorepa_viz.metrics`) and "official"
(`scorepa_viz.metrics_official`, the authors' test code with its quirks). `--predictions-out` keeps
every predicted pose so that others can score them with their own code.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Literal, Optional

import h5py
import numpy as np
import torch
import tyro
from tqdm import tqdm

from .constants import MAX_SAMPLES
from .assemble import assemble
from .atomic import OutputError, atomic_path, check_output_path, write_text
from .checkpoint import load_checkpoint
from .configs import SamplerFlags, Source, SourceField, sampler_config
from .data.dataset import collate
from .data.h5format import ShapeFile
from .geometry import pose6_to_pose7
from .metrics import AssemblyMetrics, MetricTotals, assembly_metrics, pairwise_shape_chamfer
from .metrics_official import BATCH_SIZE, OfficialTotals, official_batch_metrics
from .paths import REPO_ROOT, default_checkpoint, test_split
from .samplers import SamplerConfig

DIVERSITY_POINTS = 250  # points per part for the K x K SCD of QDS / WQDS (cost: K^2 / 2 chamfers)
PROTOCOLS = ("ours", "official")
PREDICTIONS_FORMAT = "scorepa-viz-predictions"


@dataclass(frozen=True)
class Method:
    name: str
    sampler: SamplerConfig | None  # None: a deterministic regressor (B-Global)


def method_name(cfg: SamplerConfig) -> str:
    """A row's name: the sampler and its network evaluations per sample, N + C_F for FPC (fpc-300)."""
    return f"{cfg.sampler}-{cfg.steps + (cfg.final_corrector_steps if cfg.sampler.startswith('fpc') else 0)}"


def table1_methods(category: str, sampler: SamplerConfig | None = None) -> list[Method]:
    """Score-PA with `sampler` (default: the category's, FPC N 250 + C_F 50: fpc-300)."""
    cfg = sampler or SamplerConfig.for_category(category)
    return [Method(method_name(cfg), cfg)]


def table2_methods(category: str, pc_steps: tuple[int, ...] = (300, 400, 500),
                   sampler: SamplerConfig | None = None) -> list[Method]:
    """PC at several N, FPC without decay, FPC at three N; the other knobs from `sampler` (default: the category's)."""
    base = sampler or SamplerConfig.for_category(category)
    fpc = replace(base, sampler="fpc", final_corrector_steps=50)
    methods = [Method(f"pc-{n}", replace(base, sampler="pc", steps=n)) for n in pc_steps]
    methods.append(Method("fpc-nodecay-300", replace(fpc, sampler="fpc-nodecay", steps=250)))
    methods += [Method(f"fpc-{n + 50}", replace(fpc, steps=n)) for n in (150, 200, 250)]
    return methods


def shape_metrics(batch, pred7: torch.Tensor) -> AssemblyMetrics:
    """Metrics of K predictions (K, P, 7) of the single shape in `batch`, with diversity on a point subset."""
    m = assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                         batch.contact_points[0], batch.valid[0], with_diversity=False, sym=batch.sym[0])
    if pred7.shape[0] > 1:
        sub = batch.part_pcs[0][:, :DIVERSITY_POINTS]
        between = pairwise_shape_chamfer(sub, m.matched_pose7, batch.valid[0])
    else:
        between = torch.zeros(1, 1)  # a single answer: its only pair is itself, at distance 0
    return replace(m, scd_between=between)


def in_dataset_order(record, batch, pred7: torch.Tensor):
    """The unshuffled one-shape Batch of `record` and predictions (K, P, 7) of the shuffled `batch`
    put back in the record's part order -> (Batch, (K, n, 7))."""
    n = record.num_parts
    order = batch.order[0, :n]  # record part index at each shuffled slot
    out = torch.empty(pred7.shape[0], n, 7, dtype=pred7.dtype)
    out[:, order] = pred7[:, :n]
    return collate([record]), out


def evaluate_method(model: torch.nn.Module, file: ShapeFile, method: Method, samples: int, seed: int,
                    max_shapes: int | None = None, progress: bool = True, protocols: tuple[str, ...] = ("ours",),
                    official_batch_size: int = BATCH_SIZE, predictions: dict | None = None) -> list[dict]:
    """Rows of a table, one per protocol: {"method", "protocol", "scd", "pa", "ca", "qds", "wqds",
    "seconds_per_shape", ...}. `predictions`, when given, receives shape id -> (K, P, 7) float32
    predicted poses in the dataset's part order."""
    unknown = sorted(set(protocols) - set(PROTOCOLS))
    if unknown:
        raise ValueError(f"unknown protocol(s) {', '.join(unknown)}; choose from {', '.join(PROTOCOLS)}")
    n = len(file) if max_shapes is None else min(max_shapes, len(file))
    totals = MetricTotals()
    official = OfficialTotals(batch_size=official_batch_size)
    gen = torch.Generator().manual_seed(seed)
    shuffle_gen = torch.Generator().manual_seed(seed + 1)
    match_gen = torch.Generator().manual_seed(seed + 2)  # the official matching's random subsamples
    sampling_time = 0.0
    for i in tqdm(range(n), desc=method.name, disable=not progress):
        record = file[i]
        # The input parts come in random order, as in the paper's test protocol.
        batch = collate([record], shuffle=True, generator=shuffle_gen)
        t0 = time.perf_counter()
        with torch.inference_mode():
            if method.sampler is None:
                pred7 = model.predict(batch.part_pcs, batch.instance, batch.valid)
            else:
                pred7 = pose6_to_pose7(assemble(model, batch, method.sampler, samples, gen)[0])
        sampling_time += time.perf_counter() - t0
        if "ours" in protocols:
            totals.add(shape_metrics(batch, pred7))
        if "official" in protocols or predictions is not None:
            # The official code scores (and we store) predictions in the dataset's part order.
            plain, pred_plain = in_dataset_order(record, batch, pred7)
            if predictions is not None:
                predictions[record.shape_id] = pred_plain.float().numpy()
            if "official" in protocols:
                official.add(official_batch_metrics(plain.part_pcs, plain.poses7, plain.valid, plain.geo_part_ids,
                                                    plain.contact_points, pred_plain[:, None], match_gen))
    common = {"seconds_per_shape": sampling_time / n, "shapes": n,
              "samples": samples if method.sampler is not None else 1,
              "sampler": asdict(method.sampler) if method.sampler else None}
    rows = []
    for protocol in PROTOCOLS:
        if protocol in protocols:
            s = (totals if protocol == "ours" else official).summary()
            extra = {"official_batch_size": official_batch_size} if protocol == "official" else {}
            per_sample = ({k: s[k] for k in ("pa_mean", "ca_mean", "success", "shapes_success", "by_parts")}
                          if protocol == "ours" else {})  # what a viewer sees: every sample, scored as ours
            rows.append({"method": method.name, "protocol": protocol,
                         **{k: s[k] for k in ("scd", "pa", "ca", "qds", "wqds")}, **per_sample, **common, **extra})
    return rows


def format_table(results: list[dict]) -> str:
    """Table 1's best-of-K columns, then the per-sample ones (ours only) and, below, success by part count."""
    head = (f"{'method':<18}{'SCD':>9}{'PA %':>8}{'CA %':>8}{'QDS 1e-5':>10}{'WQDS 1e-4':>11}{'s/shape':>9}"
            f"{'PA/smp':>8}{'CA/smp':>8}{'success':>9}")
    lines = [head, "-" * len(head)]

    def num(v, width: int, digits: int = 2) -> str:
        return f"{'-':>{width}}" if v is None else f"{v:>{width}.{digits}f}"

    for r in results:
        lines.append(f"{r['method']:<18}{r['scd']:>9.4f}{r['pa']:>8.2f}{r['ca']:>8.2f}"
                     f"{r['qds'] * 1e5:>10.3f}{r['wqds'] * 1e4:>11.3f}{r['seconds_per_shape']:>9.3f}"
                     f"{num(r.get('pa_mean'), 8, 1)}{num(r.get('ca_mean'), 8, 1)}"
                     + (f"{r['success']:>8.1f}%" if r.get("success") is not None else f"{'-':>9}"))
    for r in results:
        if r.get("by_parts"):
            cells = [f"{name} parts: {b['success']:.1f}% of samples whole, PA/smp {b['pa_mean']:.1f} ({b['shapes']} shapes)"
                     for name, b in r["by_parts"].items() if b["shapes"]]
            lines.append(f"  {r['method']}: " + "; ".join(cells))
    return "\n".join(lines)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluate on the fixed test split: Table 1 form (Score-PA FPC-300 and B-Global), or Table 2 (--sampler-sweep)."""

    source: SourceField = Source()
    samples: int = 10  # K assemblies per shape (minimum matching over them).
    sampler_sweep: bool = False  # the Table 2 form: PC at several N, FPC without decay, FPC-200/250/300.
    shapes: Optional[int] = None  # evaluate only the first this many shapes.
    seed: int = 0  # sampling seed.
    json_out: Annotated[Optional[Path], tyro.conf.arg(aliases=("--json",))] = None  # write every number and the exact settings here (paths relative to the project root).
    threads: Optional[int] = None  # torch CPU threads.
    methods: Optional[tuple[str, ...]] = None  # run only these rows (e.g. fpc-300 b-global pc-300); default: all rows of the form.
    protocol: Literal["ours", "official", "both"] = "ours"  # ours (scorepa_viz.metrics), official (the authors' test code, quirks included) or both.
    official_batch_size: int = BATCH_SIZE  # shapes per batch of the official protocol, whose CA takes the best of K per batch.
    predictions_out: Optional[Path] = None  # write every sample's predicted poses to this HDF5 file (written atomically).
    sampler: SamplerFlags = SamplerFlags()  # the Score-PA rows' knobs (Table 2 varies the sampler and N around them).


def run_evaluation(config: EvalConfig = EvalConfig()) -> list[dict]:
    """Evaluate on the fixed test split, print the tables, write what was asked; returns the result rows.

    The outputs (--json, --predictions-out) are checked before anything is loaded.
    """
    check_outputs(config.json_out, config.predictions_out)
    category, checkpoint, bglobal_checkpoint, data = (config.source.category, config.source.checkpoint,
                                                      config.source.bglobal_checkpoint, config.source.data)
    samples, sampler_sweep, shapes, seed = config.samples, config.sampler_sweep, config.shapes, config.seed
    json_out, threads, methods, protocol = config.json_out, config.threads, config.methods, config.protocol
    official_batch_size, predictions_out = config.official_batch_size, config.predictions_out
    precision, sampler = config.source.precision, sampler_config(config.sampler, category)
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"--samples must be in [1, {MAX_SAMPLES}] (the paper's K is 10), got {samples}")
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    if shapes is not None and shapes < 1:
        raise ValueError(f"--shapes must be >= 1, got {shapes}")
    if threads is not None and threads < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    if threads:
        torch.set_num_threads(threads)
    if official_batch_size < 1:
        raise ValueError(f"--official-batch-size must be >= 1, got {official_batch_size}")
    protocols = PROTOCOLS if protocol == "both" else (protocol,)
    data = data or test_split(category)
    file = ShapeFile(data, category=category, load_meshes=False)
    if shapes is not None and shapes > len(file):
        raise ValueError(f"--shapes {shapes}: {data} holds {len(file)} shapes; pass at most {len(file)}, "
                         f"or leave --shapes out for all of them")
    ckpt = checkpoint or default_checkpoint(category)
    loaded = load_checkpoint(ckpt, category=category, kind="score")
    loaded.model.set_edge_precision(precision)
    _check_part_count(file, loaded.model, data)
    results = []
    rows = table2_methods(category, sampler=sampler) if sampler_sweep else table1_methods(category, sampler)
    known = [m.name for m in rows] + ([] if sampler_sweep else ["b-global"])
    unknown = sorted(set(methods or ()) - set(known))
    if unknown:
        raise ValueError(f"unknown method(s) {', '.join(unknown)} for this form; choose from {', '.join(known)}")
    wanted = lambda name: methods is None or name in methods  # noqa: E731
    predictions: dict[str, dict] = {}  # method -> {"poses": {shape id: (K, P, 7)}, "attrs": {...}}

    def run(model, method, k, path):
        poses = {} if predictions_out else None
        results.extend(evaluate_method(model, file, method, k, seed, shapes, protocols=protocols,
                                       official_batch_size=official_batch_size, predictions=poses))
        if predictions_out:
            predictions[method.name] = {"poses": poses, "attrs": {
                "samples": k, "sampler": json.dumps(asdict(method.sampler) if method.sampler else None),
                "checkpoint": project_path(path), "checkpoint_sha256": sha256_file(path)}}

    for method in rows:
        if wanted(method.name):
            run(loaded.model, method, samples, ckpt)
    bg_path = bglobal_checkpoint or default_checkpoint(category, "bglobal")
    if not sampler_sweep and wanted("b-global") and (bglobal_checkpoint or bg_path.exists()):
        bg = load_checkpoint(bg_path, category=category, kind="bglobal")
        run(bg.model, Method("b-global", None), 1, bg_path)
    for p in protocols:
        print(f"protocol: {p}")
        print(format_table([r for r in results if r["protocol"] == p]))
    commit = git_commit()
    used_bglobal = any(r["method"] == "b-global" for r in results)
    if predictions_out:
        write_predictions(predictions_out, predictions, {
            "format": PREDICTIONS_FORMAT, "version": 1, "category": category, "data": project_path(data),
            "seed": seed, "shuffle_seed": seed + 1, "checkpoint": project_path(ckpt),
            "checkpoint_sha256": sha256_file(ckpt), "git_commit": commit or "",
            "poses": "per method group, one (K, P, 7) float32 dataset per shape id: tx ty tz qw qx qy qz, "
                     "parts in the dataset's order"})
        print(f"wrote {predictions_out}")
    if json_out:
        settings = {"category": category, "data": project_path(data), "checkpoint": project_path(ckpt),
                    "checkpoint_sha256": sha256_file(ckpt),
                    "bglobal_checkpoint": project_path(bg_path) if used_bglobal else None,
                    "bglobal_checkpoint_sha256": sha256_file(bg_path) if used_bglobal else None,
                    "samples": samples, "seed": seed, "shapes": results[0]["shapes"] if results else 0,
                    "threads": torch.get_num_threads(), "precision": precision, "diversity_points_per_part": DIVERSITY_POINTS,
                    "form": "table2" if sampler_sweep else "table1", "protocols": list(protocols),
                    "official_batch_size": official_batch_size, "official_match_seed": seed + 2,
                    "predictions_out": project_path(predictions_out) if predictions_out else None,
                    "git_commit": commit}
        write_text(json_out, json.dumps({"results": results, "settings": settings}, indent=2) + "\n")
        print(f"wrote {json_out}")
    return results


def project_path(path: Path) -> str:
    """`path` relative to the project root; just its file name when it lies outside (no machine paths)."""
    path = Path(path).resolve()
    try:
        return path.relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return path.name


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def git_commit() -> str | None:
    """`git rev-parse HEAD` of the project, or None when it is not a git checkout (or git is missing)."""
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return (r.stdout.strip() or None) if r.returncode == 0 else None


def write_predictions(path: Path, predictions: dict[str, dict], attrs: dict) -> None:
    """Write {method: {"poses": {shape id: (K, P, 7)}, "attrs": {...}}} to HDF5 at `path`, atomically:
    /<method>/<shape id> datasets, `attrs` on the file and each method's attrs on its group."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(attrs)
        for name, entry in predictions.items():
            g = f.create_group(name)
            g.attrs.update(entry["attrs"])
            for shape_id, poses in entry["poses"].items():
                if "/" in shape_id:
                    raise ValueError(f"shape id {shape_id!r} cannot name an HDF5 dataset")
                g.create_dataset(shape_id, data=np.asarray(poses, dtype=np.float32))


def check_outputs(json_out: Optional[Path] = None, predictions_out: Optional[Path] = None) -> None:
    """Before an evaluation starts: the --json and --predictions-out files can be written (their
    folders exist or can be made, are writable, have room), and are two different files.
    Raises OutputError (one line); call it before loading anything."""
    outs = [Path(p) for p in (json_out, predictions_out) if p is not None]
    for p in outs:
        check_output_path(p)
    if len(outs) == 2 and outs[0].resolve() == outs[1].resolve():
        raise OutputError(f"{outs[0]}: given as both --json and --predictions-out")


def _check_part_count(file: ShapeFile, model: torch.nn.Module, where: Path) -> None:
    """The instance one-hot caps how many equivalent parts the model can tell apart."""
    dim = model.config.instance_dim
    # Headers only: reading whole records here would repeat the evaluation's I/O (and its contact
    # computation for files that store none) just to count parts.
    for key, n in zip(file.keys, file.part_counts()):
        if n > dim:
            raise ValueError(f"{where}: shape {key} has {n} parts; the model takes at most {dim}")
