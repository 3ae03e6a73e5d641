"""Evaluation in the form of the paper's Table 1 (methods) and Table 2 (samplers).

Each method samples K assemblies per test shape; quality uses minimum matching over the K samples
(min SCD, best PA, best CA per shape), diversity uses QDS / WQDS over the K x K sample pairs.
Method names follow the paper: FPC-S means FPC with N + C_F = S update steps, e.g. fpc-300 is
N = 250, C_F = 50.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal, Optional

import torch
from tqdm import tqdm

from .assemble import assemble
from .baselines import BGlobal
from .checkpoint import load_checkpoint
from .data.dataset import collate
from .data.h5format import ShapeFile
from .geometry import pose6_to_pose7
from .metrics import AssemblyMetrics, MetricTotals, assembly_metrics, pairwise_shape_chamfer
from .model import ScoreNet
from .paths import default_checkpoint, test_split
from .samplers import SamplerConfig, default_snr

DIVERSITY_POINTS = 250  # points per part for the K x K SCD of QDS / WQDS (cost: K^2 / 2 chamfers)


@dataclass(frozen=True)
class Method:
    name: str
    sampler: SamplerConfig | None  # None: a deterministic regressor (B-Global)


def table1_methods(category: str) -> list[Method]:
    return [Method("fpc-300", SamplerConfig(steps=250, final_corrector_steps=50, snr=default_snr(category)))]


def table2_methods(category: str, pc_steps: tuple[int, ...] = (300, 400, 500)) -> list[Method]:
    r = default_snr(category)
    methods = [Method(f"pc-{n}", SamplerConfig(sampler="pc", steps=n, snr=r)) for n in pc_steps]
    methods.append(Method("fpc-nodecay-300", SamplerConfig(sampler="fpc-nodecay", steps=250, final_corrector_steps=50, snr=r)))
    methods += [Method(f"fpc-{n + 50}", SamplerConfig(steps=n, final_corrector_steps=50, snr=r)) for n in (150, 200, 250)]
    return methods


def shape_metrics(batch, pred7: torch.Tensor) -> AssemblyMetrics:
    """Metrics of K predictions (K, P, 7) of the single shape in `batch`, with diversity on a point subset."""
    m = assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                         batch.contact_points[0], batch.valid[0], with_diversity=False)
    if pred7.shape[0] > 1:
        sub = batch.part_pcs[0][:, :DIVERSITY_POINTS]
        between = pairwise_shape_chamfer(sub, m.matched_pose7, batch.valid[0])
    else:
        between = torch.zeros(1, 1)  # a single answer: its only pair is itself, at distance 0
    return replace(m, scd_between=between)


def evaluate_method(model: torch.nn.Module, file: ShapeFile, method: Method, samples: int, seed: int,
                    max_shapes: int | None = None, progress: bool = True) -> dict:
    """One row of a table: {"method", "scd", "pa", "ca", "qds", "wqds", "seconds_per_shape", ...}."""
    n = len(file) if max_shapes is None else min(max_shapes, len(file))
    totals = MetricTotals()
    gen = torch.Generator().manual_seed(seed)
    shuffle_gen = torch.Generator().manual_seed(seed + 1)
    sampling_time = 0.0
    for i in tqdm(range(n), desc=method.name, disable=not progress):
        # The input parts come in random order, as in the paper's test protocol.
        batch = collate([file[i]], shuffle=True, generator=shuffle_gen)
        t0 = time.perf_counter()
        with torch.inference_mode():
            if method.sampler is None:
                pred7 = model.predict(batch.part_pcs, batch.instance, batch.valid)
            else:
                pred7 = pose6_to_pose7(assemble(model, batch, method.sampler, samples, gen)[0])
        sampling_time += time.perf_counter() - t0
        totals.add(shape_metrics(batch, pred7))
    s = totals.summary()
    return {"method": method.name, **{k: s[k] for k in ("scd", "pa", "ca", "qds", "wqds")},
            "seconds_per_shape": sampling_time / n, "shapes": n,
            "samples": samples if method.sampler is not None else 1,
            "sampler": asdict(method.sampler) if method.sampler else None}


def format_table(results: list[dict]) -> str:
    head = f"{'method':<18}{'SCD':>9}{'PA %':>8}{'CA %':>8}{'QDS 1e-5':>10}{'WQDS 1e-4':>11}{'s/shape':>9}"
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(f"{r['method']:<18}{r['scd']:>9.4f}{r['pa']:>8.2f}{r['ca']:>8.2f}"
                     f"{r['qds'] * 1e5:>10.3f}{r['wqds'] * 1e4:>11.3f}{r['seconds_per_shape']:>9.3f}")
    return "\n".join(lines)


def eval_cmd(category: Literal["chair", "table", "lamp"] = "chair", checkpoint: Optional[Path] = None,
             bglobal_checkpoint: Optional[Path] = None, data: Optional[Path] = None, samples: int = 10,
             sampler_sweep: bool = False, shapes: Optional[int] = None, seed: int = 0,
             json_out: Optional[Path] = None, threads: Optional[int] = None,
             methods: Optional[tuple[str, ...]] = None) -> None:
    """Evaluate on the fixed test split: Table 1 form (Score-PA FPC-300 and B-Global), or Table 2 (--sampler-sweep).

    Args:
        category: chair, table or lamp.
        checkpoint: Score-PA checkpoint (default: the shipped one).
        bglobal_checkpoint: B-Global checkpoint (default: the shipped one, if it exists).
        data: an HDF5 dataset file (default: the fixed test split). Contacts are computed when absent.
        samples: K assemblies per shape (minimum matching over them).
        sampler_sweep: the Table 2 form: PC at several N, FPC without decay, FPC-200/250/300.
        shapes: evaluate only the first this many shapes.
        seed: sampling seed.
        json_out: write every number and the exact settings here.
        threads: torch CPU threads.
        methods: run only these rows (e.g. fpc-300 b-global pc-300); default: all rows of the form.
    """
    if threads:
        torch.set_num_threads(threads)
    if samples < 1:
        raise ValueError(f"--samples must be >= 1, got {samples}")
    data = data or test_split(category)
    file = ShapeFile(data, category=category, load_meshes=False)
    ckpt = checkpoint or default_checkpoint(category)
    loaded = load_checkpoint(ckpt, category=category, kind="score")
    _check_part_count(file, loaded.model, data)
    results = []
    rows = table2_methods(category) if sampler_sweep else table1_methods(category)
    known = [m.name for m in rows] + ([] if sampler_sweep else ["b-global"])
    unknown = sorted(set(methods or ()) - set(known))
    if unknown:
        raise ValueError(f"unknown method(s) {', '.join(unknown)} for this form; choose from {', '.join(known)}")
    wanted = lambda name: methods is None or name in methods  # noqa: E731
    for method in rows:
        if wanted(method.name):
            results.append(evaluate_method(loaded.model, file, method, samples, seed, shapes))
    bg_path = bglobal_checkpoint or default_checkpoint(category, "bglobal")
    if not sampler_sweep and wanted("b-global") and (bglobal_checkpoint or bg_path.exists()):
        bg = load_checkpoint(bg_path, category=category, kind="bglobal")
        results.append(evaluate_method(bg.model, file, Method("b-global", None), 1, seed, shapes))
    print(format_table(results))
    if json_out:
        settings = {"category": category, "data": str(data), "checkpoint": str(ckpt),
                    "bglobal_checkpoint": str(bg_path) if any(r["method"] == "b-global" for r in results) else None,
                    "samples": samples, "seed": seed, "shapes": results[0]["shapes"] if results else 0,
                    "threads": torch.get_num_threads(), "diversity_points_per_part": DIVERSITY_POINTS,
                    "form": "table2" if sampler_sweep else "table1"}
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps({"results": results, "settings": settings}, indent=2) + "\n")
        print(f"wrote {json_out}")


def _check_part_count(file: ShapeFile, model: torch.nn.Module, where: Path) -> None:
    """The instance one-hot caps how many equivalent parts the model can tell apart."""
    dim = model.config.instance_dim
    # Headers only: reading whole records here would repeat the evaluation's I/O (and its contact
    # computation for files that store none) just to count parts.
    for key, n in zip(file.keys, file.part_counts()):
        if n > dim:
            raise ValueError(f"{where}: shape {key} has {n} parts; the model takes at most {dim}")
