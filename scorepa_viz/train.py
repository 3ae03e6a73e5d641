"""Training: Score-PA by conditional denoising score matching (Algorithm 1), or the B-Global baseline.

Single process, or data-parallel under torchrun (DistributedDataParallel; gloo on the CPU, nccl on
CUDA). Resumable: `<out>/last.pt` holds model, EMA, optimiser and step; the shipped artefact is the
EMA weights as safetensors + JSON (`<out>/<category>.safetensors`). `--overwrite` moves the earlier
run's state and log into `<out>/.replaced/` and deletes them only once the new run has saved its
first state (a new run that fails or is killed before that gives them back); its exported checkpoint
stays until the new export replaces it, atomically.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import nn
from tqdm import tqdm

from .assemble import assemble
from .atomic import OutputError, atomic_path, check_output_path, write_text
from .baselines import BGlobal, BGlobalConfig, bglobal_loss
from .checkpoint import load_checkpoint, save_checkpoint
from .data.dataset import Batch, collate, stretch_shapes
from .data.generate import Merge, generate_records
from .data.h5format import ShapeFile
from .data.process import ShapeRecord
from .geometry import pose6_to_pose7
from .loss import dsm_loss
from .metrics import MetricTotals, assembly_metrics
from .model import ModelConfig, ScoreNet
from .constants import CPU_NET, Category
from .samplers import SamplerConfig
from .sde import VESDE

# The CPU recipe (constants.CPU_NET); the paper's sizes are ModelConfig().
CPU_MODEL = ModelConfig(**CPU_NET)
CPU_BGLOBAL = BGlobalConfig(**CPU_NET)
VAL_SEED = 777  # validation shapes are generated in memory from their own seed
RUN_FILES = ("last.pt", "log.jsonl")  # what makes a run directory "hold a run"
REPLACED = ".replaced"  # <out>/.replaced/: the run --overwrite set aside until the new one has saved


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-3  # the paper uses 1e-4 for 2000 epochs; a short CPU run needs a larger step
    min_lr: float = 2e-5
    warmup_steps: int = 200
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    ema_decay: float = 0.999  # Song et al.'s EMA; the shipped weights are the EMA
    batch_size: int = 32  # shapes per step (per process); the paper uses 16
    noise_levels: int = 8  # (t, noise) draws per shape per encoder pass
    graph_chunk: int = 8  # shapes per graph pass, grouped by part count to cut padding

    def validate(self) -> None:
        """Raise ValueError (one line, named as the CLI flag) for a setting out of range."""
        _at_least(self, 1, "batch_size", "noise_levels", "graph_chunk")
        _at_least(self, 0, "warmup_steps", "weight_decay", "min_lr")
        if not self.lr > 0 or not self.grad_clip > 0:
            raise ValueError(f"--optim.lr and --optim.grad-clip must be > 0, got {self.lr}, {self.grad_clip}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"--optim.ema-decay must be in [0, 1), got {self.ema_decay}")


def _at_least(cfg, low, *names) -> None:
    """One-line errors for numeric settings below `low`, named as their CLI flags."""
    for name in names:
        value = getattr(cfg, name)
        if value is not None and value < low:
            prefix = "optim." if isinstance(cfg, OptimConfig) else ""
            raise ValueError(f"--{prefix}{name.replace('_', '-')} must be >= {low}, got {value}")


@dataclass(frozen=True)
class TrainConfig:
    category: Category = "chair"
    model: Literal["score", "bglobal"] = "score"  # Score-PA, or the B-Global baseline
    # HDF5 training split, or several joined by commas (a.h5,b.h5: their shapes pooled); default
    # data/generated/<category>_train.h5
    data: str | None = None
    out: str | None = None  # run directory; default runs/<category> (runs/<category>_bglobal)
    steps: int = 4000  # optimiser steps (batches of optim.batch_size shapes)
    time_budget_min: float | None = None  # stop early (and save) after this wall time
    stop_at: int | None = None  # pause at this step (saving last.pt, not exporting); --resume goes on
    seed: int = 0
    val_every: int = 500
    val_shapes: int = 8
    val_samples: int = 2
    # Which generator makes the validation shapes: grammar (as data split v4 on) or families (v1-v3,
    # for a run resumed from before the grammar, whose curve must stay comparable).
    val_generator: Literal["grammar", "families"] = "grammar"
    # How the grammar's validation shapes are merged (data.generate.MERGES), pinned here rather than
    # taken from `data generate`'s default, so that a change of that default leaves the curve comparable.
    val_merge: Merge = "two-way"
    save_every: int = 250  # steps between saves of the resumable state (last.pt)
    resume: bool = False  # go on from the run directory's last.pt
    # Start from the weights of a checkpoint (e.g. checkpoints/chair.safetensors) with a fresh optimiser
    # and schedule: how a later session trains a shipped model further once its run directory is gone.
    init: str | None = None
    # Start over in an --out that already holds a run: the earlier run is set aside and deleted once
    # this one has saved its first state (given back if this one fails before that).
    overwrite: bool = False
    threads: int | None = None  # torch's CPU threads; default torch's own (one per core)
    score_net: ModelConfig = CPU_MODEL
    bglobal_net: BGlobalConfig = CPU_BGLOBAL
    sde: VESDE = VESDE()
    optim: OptimConfig = OptimConfig()
    training_eps: float = 1e-5  # t ~ U(1e-5, 1)
    # Share of training times drawn log-uniform in sigma_t on [0.01, sigma_1] instead of U(eps, 1):
    # uniform t almost never trains the small-sigma regime that places parts exactly (loss.sample_times).
    # 0 is the paper's t ~ U(eps, 1).
    log_std_frac: float = 0.7
    # Augmentation: each training shape stretched per world axis by exp(U(-stretch, stretch))
    # (`data.dataset.stretch_shapes`, labels kept true); 0 is off (the shipped checkpoints).
    stretch: float = 0.0
    # The batch's part-count mix: shapes drawn with probability proportional to (part count) ** this,
    # so that many-part shapes (where samples fail most) come more often; 0 draws every shape alike.
    part_count_power: float = 0.0
    # Forward and backward under bfloat16 autocast ("bf16"): about 1.4x the steps per second on a CPU
    # with AVX512-BF16 or AMX, at the same loss per step (benchmarks/train.py, README). Weights,
    # optimiser and EMA stay float32; sampling runs in float32. "auto" picks bf16 where the CPU (or
    # GPU) computes it natively, fp32 elsewhere (emulated bf16 is slower than fp32).
    precision: Literal["auto", "fp32", "bf16"] = "auto"

    def validate(self) -> None:
        """Raise ValueError (one line, named as the CLI flag) for a setting out of range."""
        self.optim.validate()
        _at_least(self, 1, "steps", "val_every", "val_shapes", "val_samples", "save_every", "threads", "stop_at")
        if self.time_budget_min is not None and not self.time_budget_min > 0:
            raise ValueError(f"--time-budget-min must be > 0, got {self.time_budget_min}")
        if not 0 <= self.log_std_frac <= 1:
            raise ValueError(f"--log-std-frac must be in [0, 1], got {self.log_std_frac}")
        if not 0 <= self.part_count_power <= 4:
            raise ValueError(f"--part-count-power must be in [0, 4], got {self.part_count_power}")
        if not 0 <= self.stretch <= 1:
            raise ValueError(f"--stretch must be in [0, 1], got {self.stretch}")
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite contradict each other; pass one")
        if self.init is not None and not Path(self.init).is_file():
            raise ValueError(f"--init {self.init}: no such checkpoint file")

    def check_out_dir(self) -> None:
        """Refuse to start over in a run directory that holds a run, unless --overwrite says so; and
        check that the directory can be written and has room, before any work."""
        out = self.out_dir()
        check_output_path(out / "last.pt")
        held = [name for name in RUN_FILES if (out / name).exists()]
        if (out / REPLACED).is_dir() and not (out / "last.pt").exists():
            held.append(f"the run an interrupted --overwrite set aside in {REPLACED}/")
        if held and not (self.resume or self.overwrite):
            raise ValueError(f"{out} already holds a training run ({', '.join(held)}); pass --resume to continue "
                             "it, or --overwrite to start over and replace it")

    def out_dir(self) -> Path:
        if self.out:
            return Path(self.out)
        return Path("runs") / (self.category if self.model == "score" else f"{self.category}_{self.model}")

    def data_paths(self) -> list[Path]:
        """The training files: --data split on commas, or the category's default file."""
        if not self.data:
            return [Path("data/generated") / f"{self.category}_train.h5"]
        return [Path(p.strip()) for p in self.data.split(",") if p.strip()]


class _LossModule(nn.Module):
    """Wraps the network so DistributedDataParallel sees one forward per step."""

    def __init__(self, net: nn.Module, cfg: TrainConfig):
        super().__init__()
        self.net = net
        self.cfg = cfg

    def forward(self, batch: Batch, generator: torch.Generator) -> torch.Tensor:
        if isinstance(self.net, ScoreNet):
            if self.cfg.stretch > 0:
                batch = stretch_shapes(batch, self.cfg.stretch, generator)
            # One encoder pass for the whole batch (BatchNorm sees every part); the graph part runs
            # on chunks of shapes with similar part counts, because its cost grows with P^2 of the
            # padded batch. The sum over chunks is the same loss as one padded pass.
            cond = self.net.condition(batch.part_pcs, batch.instance, batch.valid)
            counts = batch.valid.sum(1)
            order = torch.argsort(counts)
            total = batch.poses6.new_zeros(())
            for rows in order.split(self.cfg.optim.graph_chunk):
                p = int(counts[rows].max())
                loss = dsm_loss(self.net, cond.subset(rows, p), batch.poses6[rows, :p],
                                self.cfg.optim.noise_levels, self.cfg.training_eps, generator,
                                self.cfg.log_std_frac)
                total = total + loss * len(rows)
            return total / len(order)
        pred = self.net.predict(batch.part_pcs, batch.instance, batch.valid)
        return bglobal_loss(pred, batch.poses7, batch.part_pcs, batch.valid, batch.geo_part_ids)


def native_bf16(device: torch.device) -> bool:
    """Whether `device` computes bfloat16 matmuls natively (CPU: AVX512-BF16 or AMX flags)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "").split()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def autocast_dtype(cfg: "TrainConfig", device: torch.device) -> torch.dtype | None:
    """The autocast dtype of training's forward and backward, or None for float32 (always for the
    B-Global baseline, whose matching loss needs float32)."""
    if cfg.model != "score":
        return None
    if cfg.precision == "bf16" or (cfg.precision == "auto" and native_bf16(device)):
        return torch.bfloat16
    return None


def lr_at(step: int, cfg: OptimConfig, total: int, time_frac: float = 0.0) -> float:
    """Linear warm-up then cosine decay to min_lr.

    time_frac: the fraction of a wall-time budget used; the decay follows whichever of steps and
    time is further along, so a run cut short by its budget still ends annealed.
    """
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = min(1.0, max(time_frac, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)))
    return cfg.min_lr + 0.5 * (cfg.lr - cfg.min_lr) * (1 + math.cos(math.pi * frac))


def _dist_info() -> tuple[int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def load_records(path: Path, category: str) -> list[ShapeRecord]:
    f = ShapeFile(path, category=category, load_meshes=False)
    return [f[i] for i in tqdm(range(len(f)), desc=f"loading {path.name}", leave=False, disable=_dist_info()[0] != 0)]


@torch.no_grad()
def validate(net: nn.Module, records: list[ShapeRecord], cfg: TrainConfig) -> dict:
    """FPC as in Table 1 (N=250, C_F=50) on a few validation shapes.

    Not fewer steps for speed: a network that has learned the small-sigma score (log-std time
    sampling) needs the fine end of the time grid; at N=100 with C_F=20 its samples lag the noise
    level and the last noise-free predictor overshoots, so a coarse validation would mislead.
    """
    was_training = net.training
    net.eval()
    totals = MetricTotals()
    gen = torch.Generator().manual_seed(cfg.seed)
    sampler = SamplerConfig.for_category(cfg.category)
    for rec in records:
        batch = collate([rec])
        if isinstance(net, ScoreNet):
            pred7 = pose6_to_pose7(assemble(net, batch, sampler, cfg.val_samples, gen)[0])
        else:
            pred7 = net.predict(batch.part_pcs, batch.instance, batch.valid)
        totals.add(assembly_metrics(batch.part_pcs[0], pred7, batch.poses7[0], batch.geo_part_ids[0],
                                    batch.contact_points[0], batch.valid[0], with_diversity=False,
                                    sym=batch.sym[0]))
    net.train(was_training)
    s = totals.summary()
    return {k: s[k] for k in ("scd", "pa", "ca")}


def _init_weights(cfg: TrainConfig) -> nn.Module:
    """The network of `cfg.init`, refused (one line) unless it is this run's category, kind and sizes."""
    loaded = load_checkpoint(cfg.init, category=cfg.category, kind=cfg.model)
    want = cfg.score_net if cfg.model == "score" else cfg.bglobal_net
    if loaded.model.config != want:
        raise ValueError(f"{cfg.init}: its network {loaded.model.config} is not this run's {want}; "
                         "pass the same --score-net sizes")
    return loaded.model


def build_network(cfg: TrainConfig) -> nn.Module:
    return ScoreNet(cfg.score_net, cfg.sde) if cfg.model == "score" else BGlobal(cfg.bglobal_net)


def run_training(cfg: TrainConfig) -> Path:
    """`scorepa-viz train`: check the settings, the run directory and the data, then train.

    The checks come before any work: a forgotten --resume must not replace hours of training.
    """
    cfg.validate()
    cfg.check_out_dir()
    for path in cfg.data_paths():
        if not path.exists():
            raise FileNotFoundError(f"{path}: no training data; make it with "
                                    f"`scorepa-viz data generate --category {cfg.category} --out {path}`")
    return train(cfg)


def train(cfg: TrainConfig) -> Path:
    """Run (or resume) training; returns the path of the exported safetensors checkpoint."""
    rank, world = _dist_info()
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0))) if torch.cuda.is_available() else torch.device("cpu")
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    out = cfg.out_dir()
    cfg.validate()
    cfg.check_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    aside = None  # the earlier run, while --overwrite holds it aside
    if rank == 0:
        if _give_back_aside(out):
            print(f"{out}: the --overwrite run that was to replace the earlier run saved nothing; "
                  "its state and log are back in place")
        if cfg.overwrite:
            aside = _set_aside(out)
            if aside is not None:
                print(f"--overwrite: the earlier run is kept in {aside} until this one saves its first state")
    if world > 1:
        torch.distributed.barrier()  # every process sees the run directory as rank 0 left it
    try:
        return _train(cfg, out, rank, world, device, aside)
    except BaseException:
        if aside is not None and aside.is_dir():
            _give_back_aside(out)  # this run saved no state: the earlier run is still the one to keep
        raise


@dataclass
class _Run:
    """What one training process holds while it trains: the networks, the optimiser, the count and the clock."""

    net: nn.Module
    ema: nn.Module
    opt: torch.optim.Optimizer
    step: int = 0
    elapsed: float = 0.0


def _train(cfg: TrainConfig, out: Path, rank: int, world: int, device: torch.device, aside: Path | None) -> Path:
    """Algorithm 1 in named steps: start (or resume), then step, validate and save, and export at the end."""
    records = [rec for path in cfg.data_paths() for rec in load_records(path, cfg.category)]
    weights = draw_weights(records, cfg.part_count_power)
    val_records = list(generate_records(cfg.category, cfg.val_shapes, VAL_SEED, generator=cfg.val_generator,
                                        merge=cfg.val_merge))
    run = _start(cfg, out, rank, device)
    loss_module = _LossModule(run.net, cfg)
    if world > 1:
        loss_module = nn.parallel.DistributedDataParallel(loss_module)
    # Each process draws its own batches: seed by (seed, rank, step) so a resume continues the stream.
    gen = torch.Generator()
    bar = tqdm(total=cfg.steps, initial=run.step, desc=f"train {cfg.model} {cfg.category}", disable=rank != 0)
    t_start = time.time() - run.elapsed
    val_metrics: dict = {}
    stop = False
    while run.step < cfg.steps and not stop:
        batch = _draw_batch(records, weights, cfg, gen, rank, run.step, device)
        time_frac = (time.time() - t_start) / (60 * cfg.time_budget_min) if cfg.time_budget_min else 0.0
        lr = lr_at(run.step, cfg.optim, cfg.steps, time_frac)
        loss, gnorm = _step(run, loss_module, batch, gen, cfg, lr, device)
        run.elapsed = time.time() - t_start
        stop = cfg.time_budget_min is not None and run.elapsed > 60 * cfg.time_budget_min
        paused = cfg.stop_at is not None and cfg.stop_at <= run.step < cfg.steps
        if rank == 0:
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.3f}", lr=f"{lr:.1e}")
            val_metrics = _log_validate_save(run, cfg, out, val_records, loss, gnorm, lr, stop, paused) or val_metrics
            if aside is not None and (out / "last.pt").exists():  # this run can now be resumed: the earlier one goes
                shutil.rmtree(aside, ignore_errors=True)
                aside = None
        if paused:
            bar.close()
            print(f"paused at step {run.step}; continue with --resume")
            _leave_group(world)
            return out / "last.pt"
    bar.close()
    export = _export(run, cfg, out, len(records), world, device, val_metrics) if rank == 0 else _export_path(cfg, out)
    _leave_group(world)
    return export


def _start(cfg: TrainConfig, out: Path, rank: int, device: torch.device) -> _Run:
    """The networks and optimiser: fresh, from --init, or resumed from out/last.pt (--resume)."""
    net = build_network(cfg).to(device)
    ema = build_network(cfg).to(device)
    last = out / "last.pt"
    if cfg.init and not (cfg.resume and last.exists()):
        net.load_state_dict(_init_weights(cfg).state_dict())
        print(f"initialised from {cfg.init}")
    ema.load_state_dict(net.state_dict())
    ema.eval()
    run = _Run(net, ema, torch.optim.AdamW(net.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay))
    if cfg.resume and last.exists():
        _resume(run, cfg, last, device)
        if rank == 0:
            _cut_log(out / "log.jsonl", run.step)
            print(f"resumed {last} at step {run.step}")
    return run


def _resume(run: _Run, cfg: TrainConfig, last: Path, device: torch.device) -> None:
    """Load the resume state into `run`; ValueError (one line) for a file of another run or a corrupt one."""
    # weights_only=True: the resume state is tensors and numbers only, loaded without unpickling code.
    try:
        state = torch.load(last, map_location=device, weights_only=True)
        _check_same_run(state, cfg, run.net)
        run.net.load_state_dict(state["net"])
        run.ema.load_state_dict(state["ema"])
        run.opt.load_state_dict(state["opt"])
        run.step, run.elapsed = int(state["step"]), float(state["elapsed"])
    except ForeignRunError as e:
        raise ValueError(f"{last}: can't resume from it: {e}") from None
    except (RuntimeError, KeyError, TypeError, ValueError, EOFError, OSError, pickle.UnpicklingError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{last}: can't resume from it (corrupt, or a run of another model: {first[:200]})") from None


def draw_weights(records, power: float) -> torch.Tensor | None:
    """Each shape's draw weight, (part count) ** power (`TrainConfig.part_count_power`), or None for
    every shape alike; computed once per run, not per step."""
    return torch.tensor([float(r.num_parts) for r in records]) ** power if power else None


def _draw_batch(records, weights: torch.Tensor | None, cfg: TrainConfig, gen: torch.Generator, rank: int,
                step: int, device: torch.device):
    """The batch of `step`: shapes drawn with replacement (by `weights`, `draw_weights`), parts
    shuffled, `encoder_points` points per part."""
    n_points = cfg.score_net.encoder_points if cfg.model == "score" else cfg.bglobal_net.encoder_points
    gen.manual_seed(hash((cfg.seed, rank, step)) % (2**63))
    if weights is not None:
        idx = torch.multinomial(weights, cfg.optim.batch_size, replacement=True, generator=gen).tolist()
    else:
        idx = torch.randint(len(records), (cfg.optim.batch_size,), generator=gen).tolist()
    batch = collate([records[i] for i in idx], shuffle=True, generator=gen)
    keep = torch.randperm(batch.part_pcs.shape[2], generator=gen)[:n_points]
    batch.part_pcs = batch.part_pcs[:, :, keep]
    return batch.to(device)


def _step(run: _Run, loss_module: nn.Module, batch, gen: torch.Generator, cfg: TrainConfig, lr: float,
          device: torch.device) -> tuple[float, float]:
    """One optimiser step at learning rate `lr`, then the EMA; returns (loss, gradient norm)."""
    for g in run.opt.param_groups:
        g["lr"] = lr
    amp = autocast_dtype(cfg, device)
    with torch.autocast(device.type, dtype=amp or torch.bfloat16, enabled=amp is not None):
        loss = loss_module(batch, gen)
    run.opt.zero_grad(set_to_none=True)
    loss.backward()
    gnorm = nn.utils.clip_grad_norm_(run.net.parameters(), cfg.optim.grad_clip)
    run.opt.step()
    with torch.no_grad():
        d = min(cfg.optim.ema_decay, (1 + run.step) / (10 + run.step))  # warm-up of the EMA
        for pe, p in zip(run.ema.parameters(), run.net.parameters()):
            pe.lerp_(p, 1 - d)
        for be, b in zip(run.ema.buffers(), run.net.buffers()):
            be.copy_(b)
    run.step += 1
    return loss.item(), float(gnorm)


def _log_validate_save(run: _Run, cfg: TrainConfig, out: Path, val_records, loss: float, gnorm: float, lr: float,
                       stop: bool, paused: bool) -> dict | None:
    """The log line of this step; validation and the resume state when they are due. Returns new val metrics."""
    step, val_metrics = run.step, None
    rec = {"step": step, "loss": round(loss, 5), "grad_norm": round(gnorm, 4), "lr": lr,
           "elapsed_s": round(run.elapsed, 1)}
    if (step % cfg.val_every == 0 or step == cfg.steps or stop) and not paused:
        val_metrics = validate(run.ema, val_records, cfg)
        rec["val"] = val_metrics
        tqdm.write(f"step {step}: val {val_metrics}")
    _append_log(out / "log.jsonl", rec)
    if step % cfg.save_every == 0 or step == cfg.steps or stop or paused:
        _save_state(out / "last.pt", {"net": run.net.state_dict(), "ema": run.ema.state_dict(),
                                      "opt": run.opt.state_dict(), "step": step, "elapsed": run.elapsed,
                                      "run": _run_identity(cfg)})
    return val_metrics


def _export_path(cfg: TrainConfig, out: Path) -> Path:
    suffix = "" if cfg.model == "score" else f"_{cfg.model}"
    return out / f"{cfg.category}{suffix}.safetensors"


def _data_card(paths: list[Path], n_shapes: int) -> dict:
    """The checkpoint JSON's "data": path and provenance of the file, or lists of them for several."""
    provenance = [_jsonable(ShapeFile(p).attrs) for p in paths]
    if len(paths) == 1:
        return {"path": str(paths[0]), "shapes": n_shapes, "provenance": provenance[0]}
    return {"path": ",".join(map(str, paths)), "shapes": n_shapes, "files": [str(p) for p in paths],
            "provenance": provenance}


def _export(run: _Run, cfg: TrainConfig, out: Path, n_shapes: int, world: int, device: torch.device,
            val_metrics: dict) -> Path:
    """The EMA weights as the run's checkpoint, with its data, training and validation in the JSON."""
    export = _export_path(cfg, out)
    save_checkpoint(export, run.ema.cpu(), {
        "category": cfg.category,
        "data": _data_card(cfg.data_paths(), n_shapes),
        "training": {"steps": run.step, "wall_time_s": round(run.elapsed, 1), "world_size": world,
                     "device": device.type, "config": _jsonable(asdict(cfg))},
        "validation": val_metrics,
    })
    print(f"saved {export}")
    return export


def _leave_group(world: int) -> None:
    if world > 1:
        torch.distributed.destroy_process_group()


def _set_aside(out: Path) -> Path | None:
    """Move the run in `out` (RUN_FILES) into out/.replaced/, replacing what was there; None when `out` holds none."""
    held = [name for name in RUN_FILES if (out / name).exists()]
    if not held:
        return None
    aside = out / REPLACED
    try:
        shutil.rmtree(aside, ignore_errors=True)
        aside.mkdir()
        for name in held:
            os.replace(out / name, aside / name)  # same folder tree: a rename, no copy
    except OSError as e:
        raise OutputError(f"{out}: can't set the earlier run aside in {aside} ({e.strerror or e})") from None
    return aside


def _give_back_aside(out: Path) -> bool:
    """Put back the run an --overwrite set aside when the run that was to replace it saved no state.

    True when it did. An aside beside a saved state is a leftover (the new run was stopped between
    its first save and the clean-up) and is deleted.
    """
    aside = out / REPLACED
    if not aside.is_dir():
        return False
    if (out / "last.pt").exists():
        shutil.rmtree(aside, ignore_errors=True)
        return False
    for name in RUN_FILES:
        if (aside / name).exists():
            os.replace(aside / name, out / name)
        else:
            (out / name).unlink(missing_ok=True)  # the failed run's, not the earlier one's
    shutil.rmtree(aside, ignore_errors=True)
    return True


def _cut_log(path: Path, step: int) -> None:
    """Drop the log lines of steps after `step` (a run killed after its last save logged them), and a
    last line cut short by the kill; rewritten atomically."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line half-written when the run was killed
        if isinstance(entry, dict) and entry.get("step", 0) <= step:
            keep.append(line)
    write_text(path, "".join(line + "\n" for line in keep))


def read_log(path: Path) -> list[dict]:
    """The records of a run's log.jsonl, one per logged step, oldest first."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def _append_log(path: Path, rec: dict) -> None:
    """One JSON line per step; a full disk is a one-line error, not a traceback."""
    try:
        with open(path, "a") as f:
            f.write(json.dumps(rec) + "\n")
    except OSError as e:
        raise OutputError(f"{path}: can't append to the training log ({e.strerror or e})") from None


def _run_identity(cfg: TrainConfig) -> dict:
    """What a resume state must match: the category, the model and its sizes."""
    net = cfg.score_net if cfg.model == "score" else cfg.bglobal_net
    return {"category": cfg.category, "model": cfg.model, "net": _jsonable(asdict(net))}


class ForeignRunError(ValueError):
    """A resume state that belongs to another run (another category, model or network size)."""


def _check_same_run(state, cfg: TrainConfig, net: nn.Module) -> None:
    """Refuse a resume state of another run: by its identity, then (older states carry none) by its weights."""
    if not isinstance(state, dict) or not isinstance(state.get("net"), dict):
        raise ValueError(f"it holds a {type(state).__name__}{' without network weights' if isinstance(state, dict) else ''}, "
                         "not a training state")
    run, want = state.get("run"), _run_identity(cfg)
    for key in ("category", "model", "net") if isinstance(run, dict) else ():
        got, need = run.get(key), want[key]
        if got != need:
            if key == "net":
                diff = sorted(k for k in set(got or {}) | set(need) if (got or {}).get(k) != need.get(k))
                got, need = {k: (got or {}).get(k) for k in diff}, {k: need.get(k) for k in diff}
            raise ForeignRunError(f"it is a run with {key} {got!r}, this run has {need!r}; pass --overwrite to start over")
    ours, theirs = net.state_dict(), state["net"]
    missing, extra = sorted(set(ours) - set(theirs)), sorted(set(theirs) - set(ours))
    wrong = [k for k in ours if k in theirs and getattr(theirs[k], "shape", None) != ours[k].shape]
    if missing or extra or wrong:
        what = (f"unexpected weight {extra[0]}" if extra else f"no weight {missing[0]}" if missing
                else f"weight {wrong[0]} of shape {list(theirs[wrong[0]].shape)}, not {list(ours[wrong[0]].shape)}")
        raise ForeignRunError(f"its network is not this run's {type(net).__name__} ({what}); pass --overwrite to start over")


def _save_state(path: Path, state: dict) -> None:
    """Write the resume state atomically; it is re-opened (memory-mapped) and its step checked before
    it replaces the previous one, so a failed or interrupted save keeps the last good state."""
    def verify(tmp: Path) -> None:
        back = torch.load(tmp, map_location="cpu", weights_only=True, mmap=True)
        if back.get("step") != state["step"]:
            raise OutputError(f"{path}: the saved state does not read back")

    with atomic_path(path, verify=verify) as tmp:
        torch.save(state, tmp)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x if isinstance(x, (int, float, str, bool, type(None))) else str(x)
