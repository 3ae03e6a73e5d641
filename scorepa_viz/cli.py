"""`scorepa-viz`: one tyro entry point; the viewer by default, and the `data`, `train`, `eval`, `record`,
`replay`, `import-official` and `export-official` subcommands.

    scorepa-viz --category chair                      launch the viewer (same as `scorepa-viz view ...`)
    scorepa-viz --category chair --sampler.steps 500  ... with other sampler knobs (any SamplerConfig field)
    scorepa-viz data generate|convert-dgl|preview     datasets
    scorepa-viz data import-mesh FILE... --out F      your own furniture (GLB/GLTF/OBJ/PLY, a file a shape)
    scorepa-viz train --category chair                train (or `--model bglobal`)
    scorepa-viz eval --category chair                 the paper's Table 1 / Table 2 forms
    scorepa-viz record ... / replay <file>            videos and standalone replays
    scorepa-viz still --sigmas 5,1,0.3 --out s.png    a coarse-to-fine filmstrip for slides
    scorepa-viz import-official|export-official       the paper's pretrained state dicts <-> our checkpoints

Every command is here; what they do lives in the library modules. Errors in what the user passed
(files, categories, values) print one line and exit with status 2; set SCOREPA_DEBUG=1 for the traceback.
"""

from __future__ import annotations

import atexit
import faulthandler
import os
import signal
import sys
import typing
from dataclasses import asdict, dataclass, field, fields, make_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

import tyro
from tqdm import tqdm

from .app.address import check_serve_address
from .app.capture.headless import CHROMIUM, record, write_filmstrip
from .app.links import LinkState
from .app.capture.stills import DEFAULT_SIGMAS
from .app.capture.replay import serve_replay
from .app.server import run_viewer, wait_for_interrupt
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .constants import CATEGORIES, MAX_SAMPLES, Category
from .data.dgl import DGLError, iter_dgl_split, read_shape_ids
from .data.generate import generate_parallel, usable_workers
from .data.synthetic import families
from .data.h5format import DatasetError, ShapeFile, write_shapes
from .data.mesh_import import import_mesh_files, unit_scale
from .data.preview import render_grid
from .evaluate import check_outputs, run_evaluation
from .metrics_official import BATCH_SIZE
from .official import export_official, import_official
from .app.capture.plan import RENDER_FPS, parse_size
from .atomic import check_output_path
from .paths import default_checkpoint
from .sampler_settings import SAMPLER_KNOBS, TUNED_SNR, SamplerConfig
from .signals import describe as describe_interrupt, exit_status, interruptible, run_own_exit_handlers
from .launch import leave_quietly_on_signals
from .train import TrainConfig, train


class UserError(Exception):
    """A problem with what the user asked for; printed as one line."""


# -- the sampler's flags -----------------------------------------------------------------------------
def _sampler_flags() -> type:
    """A dataclass of SamplerConfig's fields as `--sampler.<field>` flags (the sampler's name as `--sampler`).

    Generated from SamplerConfig, so a new field is a new flag. A field whose default differs by
    category (r) defaults to None here: the category's value (SamplerConfig.for_category).
    """
    hints = typing.get_type_hints(SamplerConfig)
    paper = SamplerConfig()
    by_category = {f.name for f in fields(SamplerConfig)
                   if any(getattr(SamplerConfig.for_category(c), f.name) != getattr(paper, f.name) for c in TUNED_SNR)}
    specs = []
    for f in fields(SamplerConfig):
        knob = SAMPLER_KNOBS[f.name]
        kind = Literal[knob.choices] if knob.choices else hints[f.name]
        if f.name in by_category:
            kind = Annotated[Optional[kind], tyro.conf.arg(help=f"{knob.label} (default: the category's, "
                                                                f"{', '.join(f'{c} {getattr(SamplerConfig.for_category(c), f.name):g}' for c in TUNED_SNR)})")]
            specs.append((f.name, kind, field(default=None)))
        elif f.name == "sampler":  # `--sampler fpc`, as `record` always spelled it
            specs.append((f.name, Annotated[kind, tyro.conf.arg(name="sampler", prefix_name=False,
                                                                help="fpc, pc, fpc-nodecay or ode")],
                          field(default=f.default)))
        else:
            specs.append((f.name, Annotated[kind, tyro.conf.arg(help=knob.label)], field(default=f.default)))
    return make_dataclass("SamplerFlags", specs, frozen=True)


SamplerFlags = _sampler_flags()


def sampler_config(flags: Any, category: str) -> SamplerConfig:
    """The SamplerConfig the flags ask for: the category's defaults, with what was given."""
    return SamplerConfig.for_category(category, **{k: v for k, v in asdict(flags).items() if v is not None})


# -- view (the default) ------------------------------------------------------------------------------
@dataclass(frozen=True)
class View:
    """Serve the interactive Score-PA viewer and print the URL to open."""

    category: Category = "chair"  # chair, table or lamp.
    checkpoint: Optional[Path] = None  # Score-PA checkpoint (default: the shipped one; without it, an UNTRAINED network, labelled so).
    data: Optional[Path] = None  # HDF5 dataset file (default: the fixed test split).
    host: str = "127.0.0.1"  # interface to serve on (keep 127.0.0.1 unless you mean to share it).
    port: int = 8080  # port to serve on; the next free one when taken.
    bglobal_checkpoint: Optional[Path] = None  # B-Global checkpoint shown beside the samples (default: the shipped one, if any).
    samples: int = 4  # initial number K of side-by-side samples (1-10).
    max_fps: float = 30.0  # most frames a second streamed to each browser tab.
    allow_remote: bool = False  # permit a --host other than loopback (the GUI has no access control).
    sampler: SamplerFlags = SamplerFlags()  # the knobs each tab starts with.
    shape: int = 0  # test shape each tab opens at.
    seed: int = 0  # seed of each tab's first run.
    compare: bool = False  # start in "Compare PC vs FPC" (two rows from the same noise).
    autostart: bool = False  # sample as soon as a tab opens (a link's ?autostart=1 does the same).
    precision: Literal["fp32", "bf16"] = "fp32"  # bf16: the network's edge matmuls in bfloat16, faster on CPUs with AMX (README, speed).

    def start_state(self) -> LinkState:
        """What each tab opens with (a link's query string goes on top of it)."""
        given = {k: v for k, v in asdict(self.sampler).items() if v is not None}
        return LinkState(shape=self.shape, seed=self.seed, samples=self.samples, compare=self.compare,
                         autostart=self.autostart, sampler=given)

    def run(self) -> None:
        if not 1 <= self.samples <= MAX_SAMPLES:
            raise UserError(f"--samples must be between 1 and {MAX_SAMPLES}, got {self.samples}")
        if self.shape < 0 or self.seed < 0:
            raise UserError(f"--shape and --seed must be >= 0, got {self.shape} and {self.seed}")
        run_viewer(category=self.category, checkpoint=self.checkpoint, data=self.data, host=self.host,
                   port=self.port, bglobal_checkpoint=self.bglobal_checkpoint, samples=self.samples,
                   max_fps=self.max_fps, allow_remote=self.allow_remote,
                   sampler=sampler_config(self.sampler, self.category), start=self.start_state(),
                   precision=self.precision)


# -- data ----------------------------------------------------------------------------------------
def data_generate(category: Category, out: Path, split: str = "train", num: int = 6000, seed: int = 0,
                  workers: int = 1, exclude_families: tuple[str, ...] = (), only_families: tuple[str, ...] = ()
                  ) -> None:
    """Generate synthetic PartNet-like shapes into an HDF5 file, with a progress bar.

    Args:
        category: chair, table or lamp.
        out: the HDF5 file to write (written atomically).
        split: split name stored in the file (train, val, test).
        num: number of shapes.
        seed: split seed; shape i depends only on (seed, i).
        workers: processes generating in parallel (at most one per core and one per shape).
        exclude_families: leave these families out (e.g. shell folding), for a held-out-family check.
        only_families: generate only these families (the held-out test set of such a check).
    """
    if num < 1:
        raise UserError(f"--num must be >= 1, got {num}")
    if seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    try:
        usable = usable_workers(workers, num)
    except ValueError as e:
        raise UserError(str(e)) from None
    if usable < workers:
        print(f"scorepa-viz: using {usable} worker{'s' if usable > 1 else ''} "
              f"(--workers {workers}; this machine has {os.cpu_count()} cores, and {num} shapes were asked for)",
              file=sys.stderr, flush=True)
    if exclude_families and only_families:
        raise UserError("pass --exclude-families or --only-families, not both")
    try:
        exclude = tuple(exclude_families)
        if only_families:
            families(category, exclude=only_families)  # names checked
            exclude = tuple(f for f in families(category) if f not in only_families)
        if not families(category, exclude=exclude):
            raise UserError(f"no {category} family is left to generate")
    except ValueError as e:
        raise UserError(str(e)) from None
    check_output_path(out)  # before the work: a full or read-only disk must not cost the whole run

    bar = tqdm(generate_parallel(category, num, seed, workers, exclude), total=num, desc=f"generate {category}/{split}")
    n = write_shapes(out, bar, category=category, split=split,
                     attrs={"generator": "scorepa_viz.data.synthetic", "seed": seed, "num": num,
                            "excluded_families": ",".join(exclude)})
    print(f"wrote {n} {category} shapes to {out}")


def data_convert_dgl(root: Path, category: str, split: str, out: Path, trust_pickle: bool = False) -> None:
    """Convert the DGL prepared PartNet data (<root>/<Cat>.<split>.npy, shape_data/, contact_points/) to HDF5.

    Args:
        root: the prepared-data directory.
        category: Chair, Table or Lamp.
        split: train, val or test.
        out: the HDF5 file to write.
        trust_pickle: the .npy files are pickles, and loading a pickle can run code; pass this only for files you trust.
    """
    check_output_path(out)
    n_ids = len(read_shape_ids(root, category, split, trust_pickle))
    bar = tqdm(iter_dgl_split(root, category, split, trust_pickle), total=n_ids, desc=f"convert {category}/{split}")
    n = write_shapes(out, bar, category=category.lower(), split=split, attrs={"source": "dgl", "root": str(root)})
    print(f"wrote {n} shapes to {out}")


def data_preview(file: Path, out: Path, num: int = 16, cols: int = 4) -> None:
    """Render a grid of the first shapes of a file, assembled, parts coloured.

    Args:
        file: an HDF5 dataset file.
        out: the PNG to write.
        num: how many shapes.
        cols: grid columns.
    """
    if num < 1 or cols < 1:
        raise UserError(f"--num and --cols must be >= 1, got {num} and {cols}")
    check_output_path(out)
    f = ShapeFile(file)
    print(f"wrote {render_grid([f[i] for i in range(min(num, len(f)))], out, cols=cols)}")


def data_import_mesh(files: tyro.conf.Positional[list[Path]], category: Category, out: Path,
                     up: Literal["y", "z", "x"] = "y", units: Literal["m", "cm", "mm", "in"] = "m",
                     scale: Optional[float] = None, split_connected: bool = False, seed: int = 0) -> None:
    """Import your own furniture: each GLB/GLTF/OBJ/PLY file becomes one shape, one node/mesh per part.

    Args:
        files: the mesh files; OBJ parts are its groups or objects.
        category: chair, table or lamp.
        out: the HDF5 file to write.
        up: the files' up axis, turned into our +y.
        units: the files' length unit.
        scale: factor to metres, instead of --units.
        split_connected: parts are the connected components of the meshes (one welded mesh, e.g. a PLY).
        seed: point-sampling seed; file i uses seed + i.
    """
    if scale is not None and units != "m":
        raise UserError("pass --scale or --units, not both")
    check_output_path(out)
    recs = import_mesh_files(files, category, seed=seed, up=up, to_metres=unit_scale(units, scale),
                             split_connected=split_connected)
    n = write_shapes(out, recs, category=category, split="test",
                     attrs={"source": "mesh-import", "files": "\n".join(map(str, files)), "up": up})
    print(f"wrote {n} {category} shapes ({sum(r.num_parts for r in recs)} parts) to {out}")


DataCommand = Union[
    Annotated[Any, tyro.conf.subcommand("generate", constructor=data_generate)],
    Annotated[Any, tyro.conf.subcommand("convert-dgl", constructor=data_convert_dgl)],
    Annotated[Any, tyro.conf.subcommand("preview", constructor=data_preview)],
    Annotated[Any, tyro.conf.subcommand("import-mesh", constructor=data_import_mesh)],
]


def data_cmd(command: tyro.conf.OmitArgPrefixes[DataCommand]) -> None:
    """Datasets: generate synthetic shapes, convert the DGL data, import meshes, preview a file."""
    # tyro has already run the chosen data subcommand (its constructor) to build `command`.


# -- train / eval ---------------------------------------------------------------------------------
def train_cmd(cfg: TrainConfig) -> None:
    """Train Score-PA (or B-Global) after checking the settings, the run directory and the data."""
    cfg.validate()  # here, not in __post_init__: tyro would wrap the message in a box
    cfg.check_out_dir()  # before any work: a forgotten --resume must not replace hours of training
    if not cfg.data_path().exists():
        raise UserError(f"{cfg.data_path()}: no training data; make it with "
                        f"`scorepa-viz data generate --category {cfg.category} --out {cfg.data_path()}`")
    train(cfg)


def eval_cmd(category: Category = "chair", checkpoint: Optional[Path] = None,
             bglobal_checkpoint: Optional[Path] = None, data: Optional[Path] = None, samples: int = 10,
             sampler_sweep: bool = False, shapes: Optional[int] = None, seed: int = 0,
             json_out: Annotated[Optional[Path], tyro.conf.arg(aliases=("--json",))] = None,
             threads: Optional[int] = None, methods: Optional[tuple[str, ...]] = None,
             protocol: Literal["ours", "official", "both"] = "ours", official_batch_size: int = BATCH_SIZE,
             predictions_out: Optional[Path] = None, precision: Literal["fp32", "bf16"] = "fp32",
             sampler: SamplerFlags = SamplerFlags()) -> None:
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
        json_out: write every number and the exact settings here (paths relative to the project root).
        threads: torch CPU threads.
        methods: run only these rows (e.g. fpc-300 b-global pc-300); default: all rows of the form.
        protocol: ours (scorepa_viz.metrics), official (the authors' test code, quirks included) or both.
        official_batch_size: shapes per batch of the official protocol, whose CA takes the best of K per batch.
        predictions_out: write every sample's predicted poses to this HDF5 file (written atomically).
        precision: fp32 (exact) or bf16: the network's edge matmuls in bfloat16, faster on CPUs with AMX (README, speed).
        sampler: the Score-PA rows' knobs (Table 2 varies the sampler and N around them).
    """
    check_outputs(json_out, predictions_out)
    run_evaluation(category, checkpoint, bglobal_checkpoint, data, samples, sampler_sweep, shapes, seed, json_out,
                   threads, methods, protocol, official_batch_size, predictions_out,
                   sampler=sampler_config(sampler, category), precision=precision)


# -- record / replay --------------------------------------------------------------------------------
def record_cmd(out: Optional[Path] = None, category: Category = "chair", shape: int = 0, samples: int = 4,
               seed: int = 0, duration: Optional[float] = None, frames: Optional[int] = None,
               every: Optional[int] = None, fps: Optional[float] = None, render_fps: float = RENDER_FPS,
               size: str = "1280x720", gif: bool = False, checkpoint: Optional[Path] = None,
               data: Optional[Path] = None, compare: bool = False, replay_out: Optional[Path] = None,
               chromium: str = CHROMIUM, sampler: SamplerFlags = SamplerFlags()) -> None:
    """Record a coarse-to-fine sampling video (mp4 or GIF) of one test shape, headless; and/or export a replay.

    The video opens on a title card (1 s), plays the run evenly in log σ(t) as the viewer does,
    and holds the final assembly with its metrics (1.5 s). Written atomically: an existing file at
    --out is replaced only by a finished video that reads back whole.

    Args:
        out: the video to write; .mp4 (H.264) or .gif (also --gif).
        category: chair, table or lamp.
        shape: index into the test split.
        samples: K samples side by side (1-10).
        seed: seed of the initial noise.
        duration: seconds of video at --fps, title and hold included (default 10 when neither --frames nor --every).
        frames: video frames in all, instead of --duration.
        every: instead, one frame for every n-th update of the reverse SDE (and the last), any number.
        fps: frames per second of the video (default 30; 10 for a GIF) and of the replay.
        render_fps: distinct renders per second of video, the frames between repeat (a render takes ~0.5-1 s here).
        size: video size WIDTHxHEIGHT (rounded down to even); chromium's page is this size, and so is the video.
        gif: force a GIF; without it, the extension of --out decides (.gif or .mp4).
        checkpoint: the score network (default: the shipped one, or an UNTRAINED network).
        data: an HDF5 dataset file (default: the fixed test split).
        compare: two rows, PC and FPC from the same initial noise.
        replay_out: also write a standalone replay folder here; without --out, only that (no browser needed).
        chromium: the chromium executable (Debian's; never downloaded).
        sampler: the sampler (--sampler fpc|pc|fpc-nodecay|ode) and its knobs (--sampler.steps N, ...).
    """
    written = record(out, category=category, shape=shape, config=sampler_config(sampler, category), samples=samples,
                     seed=seed, compare=compare, every=every, frames=frames, duration=duration, fps=fps,
                     render_fps=render_fps, size=parse_size(size), gif=True if gif else None, checkpoint=checkpoint,
                     data=data, replay_out=replay_out, chromium=chromium)
    if "video" in written:
        print(f"wrote {written['video']}")
    if "replay" in written:
        print(f"wrote {written['replay']}/ (serve it: scorepa-viz replay {written['replay']})")


def replay_cmd(path: tyro.conf.Positional[Path], port: int = 0, host: str = "127.0.0.1",
               allow_remote: bool = False) -> None:
    """Serve an exported replay folder (or a .viser file) locally and print the URL that plays it.

    Args:
        path: a folder written by `scorepa-viz record --replay-out` or the viewer's Export replay, or a .viser file.
        port: the port to serve on (0: a free one).
        host: the address to serve on (127.0.0.1: this machine only).
        allow_remote: permit a host other than loopback (anyone who can reach it can watch).
    """
    warning = check_serve_address(host, port, allow_remote)
    if warning:
        print(warning, flush=True)
    try:
        httpd, url = serve_replay(path, host, port)
    except FileNotFoundError:  # no recording there: say so, not "can't serve"
        raise
    except OSError as e:  # the port is taken, say
        raise ValueError(f"can't serve on {host}:{port} ({e.strerror or e})") from None
    try:
        print(f"serving {path} — open {url}  (Ctrl-C to stop)", flush=True)
        wait_for_interrupt()
    finally:
        httpd.shutdown()


# -- still ---------------------------------------------------------------------------------------
def still_cmd(out: Path, category: Category = "chair", shape: int = 0,
              sigmas: str = ",".join(f"{s:g}" for s in DEFAULT_SIGMAS), seed: int = 0, panel: str = "360x360",
              checkpoint: Optional[Path] = None, data: Optional[Path] = None, chromium: str = CHROMIUM,
              sampler: SamplerFlags = SamplerFlags()) -> None:
    """Write a coarse-to-fine filmstrip PNG: one sample of a test shape at the updates nearest each σ level, labelled.

    Args:
        out: the PNG to write.
        category: chair, table or lamp.
        shape: index into the test split.
        sigmas: the σ levels, comma-separated, coarse to fine (one panel each).
        seed: seed of the initial noise.
        panel: size of one panel, WIDTHxHEIGHT.
        checkpoint: the score network (default: the shipped one, or an UNTRAINED network).
        data: an HDF5 dataset file (default: the fixed test split).
        chromium: the chromium executable that renders (Debian's; never downloaded).
        sampler: the sampler and its knobs (--sampler.steps N, ...).
    """
    written = write_filmstrip(out, category=category, shape=shape, levels=sigmas, seed=seed,
                              config=sampler_config(sampler, category), panel=parse_size(panel),
                              checkpoint=checkpoint, data=data, chromium=chromium)
    print(f"wrote {written}")


# -- the official implementation's models ---------------------------------------------------------
def import_official_cmd(path: tyro.conf.Positional[Path], category: Category, out: Optional[Path] = None) -> None:
    """Convert a model of the official Score-PA code (pretrained_models/<category>.pth) to our checkpoint.

    Args:
        path: the official .pth, a plain state dict of its `Network` (loaded weights-only: no pickled code runs).
        category: chair, table or lamp: what the model was trained on.
        out: the checkpoint to write (default: checkpoints/<category>_official.safetensors).
    """
    out = out if out is not None else default_checkpoint(category, "official")
    check_output_path(out)
    model, meta = import_official(path, category)
    save_checkpoint(out, model, meta)
    print(f"wrote {out} (feat_len {model.config.feat_len}, sha256 {meta['provenance']['sha256'][:12]}...)")


def export_official_cmd(checkpoint: tyro.conf.Positional[Path], out: Path) -> None:
    """Write a Score-PA checkpoint as a state dict the official code's `Network` loads.

    Args:
        checkpoint: our .safetensors checkpoint (graph and instance label "official", the paper's encoder).
        out: the .pth to write.
    """
    check_output_path(out)
    flags = export_official(load_checkpoint(checkpoint, kind="score").model, out)
    print(f"wrote {out}; the official test.py loads it with --model_dir {out} "
          + " ".join(f"--{k} {v:g}" for k, v in flags.items()))


# -- the entry point --------------------------------------------------------------------------------
# The viewer is a dataclass so that it can be the default subcommand (its flags select it); the other
# commands are functions that tyro calls with the parsed flags (a subcommand's constructor).
Command = Union[
    Annotated[View, tyro.conf.subcommand("view")],
    Annotated[Any, tyro.conf.subcommand("data", constructor=data_cmd)],
    Annotated[TrainConfig, tyro.conf.subcommand("train", description="Train Score-PA (or --model bglobal).")],
    Annotated[Any, tyro.conf.subcommand("eval", constructor=eval_cmd)],
    Annotated[Any, tyro.conf.subcommand("record", constructor=record_cmd)],
    Annotated[Any, tyro.conf.subcommand("replay", constructor=replay_cmd)],
    Annotated[Any, tyro.conf.subcommand("still", constructor=still_cmd)],
    Annotated[Any, tyro.conf.subcommand("import-official", constructor=import_official_cmd)],
    Annotated[Any, tyro.conf.subcommand("export-official", constructor=export_official_cmd)],
]


def _check_category(argv: list[str]) -> None:
    """A --category outside chair, table, lamp as one line (tyro's own refusal is a six-line box).

    `data convert-dgl` takes the DGL spelling (Chair, Table, Lamp) and checks it itself.
    """
    if "convert-dgl" in argv:
        return
    for i, arg in enumerate(argv):
        value = argv[i + 1] if arg == "--category" and i + 1 < len(argv) else (
            arg.split("=", 1)[1] if arg.startswith("--category=") else None)
        if value is not None and value not in CATEGORIES:
            raise UserError(f"--category must be one of {', '.join(CATEGORIES)}, got {value!r}")


def main(argv: list[str]) -> int:
    try:
        _check_category(argv)
        chosen = tyro.cli(Command, args=argv, prog="scorepa-viz", default=View(),
                          config=(tyro.conf.CascadeSubcommandArgs,))
        if isinstance(chosen, View):
            chosen.run()
        elif isinstance(chosen, TrainConfig):
            train_cmd(chosen)
    except (UserError, DatasetError, CheckpointError, DGLError, ValueError, FileNotFoundError) as e:
        if os.environ.get("SCOREPA_DEBUG"):
            raise
        print(f"scorepa-viz: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, SIGINT or SIGTERM (signals.interruptible): 130 or 143
        print(f"scorepa-viz: {describe_interrupt(e)}", file=sys.stderr)
        return exit_status(e)
    return 0


def entrypoint() -> None:
    with interruptible():  # SIGTERM cleans up like Ctrl-C: temporary files go, outputs stay whole
        status = main(sys.argv[1:])
    # From here on a signal leaves at once with one line (the work is done or cleaned up). Without
    # this, a signal that landed in the interpreter's teardown, after Python had put back the default
    # handlers, killed the process silently, in the last second of 6 of 36 eval, train and still runs
    # (benchmarks/interrupts.py; teardown takes about a second once torch is loaded).
    leave_quietly_on_signals()
    if status in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        # Interrupted mid-work: run only our own exit handlers. The libraries' (h5py's converter
        # unregistration, torch's, logging's) and the interpreter's teardown would run beside worker
        # threads that may still be inside a task (torch's pool, a KD-tree query), and that crashed
        # once (SIGSEGV after the message, in a full test run).
        faulthandler.enable()
        run_own_exit_handlers()
    else:
        atexit._run_exitfuncs()  # what a normal exit runs, then no teardown: nothing is left to tear down
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    entrypoint()
