"""`scorepa-viz`: one tyro entry point; the viewer by default, and the `data`, `train`, `eval`, `record`,
`replay`, `still`, `import-official` and `export-official` subcommands.

    scorepa-viz --category chair                      launch the viewer (same as `scorepa-viz view ...`)
    scorepa-viz --category chair --sampler.steps 500  ... with other sampler knobs (any SamplerConfig field)
    scorepa-viz data generate|convert-dgl|preview     datasets
    scorepa-viz data import-mesh FILE... --out F      your own furniture (GLB/GLTF/OBJ/PLY, a file a shape)
    scorepa-viz train --category chair                train (or `--model bglobal`)
    scorepa-viz eval --category chair                 the paper's Table 1 / Table 2 forms
    scorepa-viz record ... / replay <file>            videos and standalone replays
    scorepa-viz still --sigmas 5,1,0.3 --out s.png    a coarse-to-fine filmstrip for slides
    scorepa-viz import-official|export-official       the paper's pretrained state dicts <-> our checkpoints

This file only dispatches. Each command is one config dataclass, defined beside the library function
that does its work (`COMMANDS`); tyro parses the flags into it. Errors in what the user passed
(files, categories, values) print one line and exit with status 2; set SCOREPA_DEBUG=1 for the traceback.
"""

from __future__ import annotations

import atexit
import faulthandler
import os
import signal
import sys
from dataclasses import dataclass
from typing import Annotated, Callable, Union

import tyro

from .app.capture.headless import RecordConfig, StillConfig, record, write_filmstrip
from .app.server import ReplayConfig, ViewConfig, run_replay, run_viewer
from .checkpoint import CheckpointError
from .configs import sampler_config
from .constants import CATEGORIES
from .data.commands import (ConvertDglConfig, GenerateConfig, ImportMeshConfig, PreviewConfig, convert_dgl,
                            generate_file, import_meshes, preview_file)
from .data.dgl import DGLError
from .data.h5format import DatasetError
from .evaluate import EvalConfig, run_evaluation
from .official import ExportOfficialConfig, ImportOfficialConfig, export_official_file, import_official_file
from .signals import (describe as describe_interrupt, exit_status, flush_stdout_or_drop, interruptible,
                      leave_quietly_on_signals, run_own_exit_handlers)
from .train import TrainConfig, run_training


class UserError(Exception):
    """A problem with what the user asked for; printed as one line."""


@dataclass(frozen=True)
class Data:
    """Datasets: generate synthetic shapes, convert the DGL data, import meshes, preview a file."""

    command: tyro.conf.OmitArgPrefixes[Union[
        Annotated[GenerateConfig, tyro.conf.subcommand("generate")],
        Annotated[ConvertDglConfig, tyro.conf.subcommand("convert-dgl")],
        Annotated[PreviewConfig, tyro.conf.subcommand("preview")],
        Annotated[ImportMeshConfig, tyro.conf.subcommand("import-mesh")],
    ]]


# Each command's config type -> the library function that runs it.
COMMANDS: dict[type, Callable] = {
    ViewConfig: run_viewer,
    GenerateConfig: generate_file,
    ConvertDglConfig: convert_dgl,
    PreviewConfig: preview_file,
    ImportMeshConfig: import_meshes,
    TrainConfig: run_training,
    EvalConfig: run_evaluation,
    RecordConfig: record,
    ReplayConfig: run_replay,
    StillConfig: write_filmstrip,
    ImportOfficialConfig: import_official_file,
    ExportOfficialConfig: export_official_file,
}

# The viewer is the default subcommand (its flags select it).
Command = Union[
    Annotated[ViewConfig, tyro.conf.subcommand("view")],
    Annotated[Data, tyro.conf.subcommand("data")],
    Annotated[TrainConfig, tyro.conf.subcommand("train", description="Train Score-PA (or --model bglobal).")],
    Annotated[EvalConfig, tyro.conf.subcommand("eval")],
    Annotated[RecordConfig, tyro.conf.subcommand("record")],
    Annotated[ReplayConfig, tyro.conf.subcommand("replay")],
    Annotated[StillConfig, tyro.conf.subcommand("still")],
    Annotated[ImportOfficialConfig, tyro.conf.subcommand("import-official")],
    Annotated[ExportOfficialConfig, tyro.conf.subcommand("export-official")],
]


def parse(argv: list[str]):
    """The config `argv` asks for (a data command's own config, not its `Data` wrapper)."""
    _check_category(argv)
    chosen = tyro.cli(Command, args=argv, prog="scorepa-viz", default=ViewConfig(),
                      config=(tyro.conf.CascadeSubcommandArgs,))
    return chosen.command if isinstance(chosen, Data) else chosen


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
        config = parse(argv)
        if hasattr(config, "sampler") and hasattr(config, "source"):  # bad knobs: refused before any work
            sampler_config(config.sampler, config.source.category)
        COMMANDS[type(config)](config)
    except (UserError, DatasetError, CheckpointError, DGLError, ValueError, FileNotFoundError) as e:
        if os.environ.get("SCOREPA_DEBUG"):
            raise
        print(f"scorepa-viz: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left early (`scorepa-viz train --help | head`): no traceback
        flush_stdout_or_drop()
        return 1
    except SystemExit:  # tyro's --help exits from inside the parse: flushed here, not in the teardown,
        flush_stdout_or_drop()  # where a reader that left would print "Exception ignored ... BrokenPipeError"
        raise
    except KeyboardInterrupt as e:  # Ctrl-C, SIGINT or SIGTERM (signals.interruptible): 130 or 143
        # Its traceback holds the interrupted command's frames (the model, tensors, open files): kept
        # until os._exit, so that none is torn down half-way beside torch's or scipy's worker threads.
        # The clean-up (`finally`, context managers) has already run on the way here.
        _INTERRUPTED.append(e)
        print(f"scorepa-viz: {describe_interrupt(e)}", file=sys.stderr)
        return exit_status(e)
    return 0


_INTERRUPTED: list[BaseException] = []  # see main's KeyboardInterrupt branch


def entrypoint() -> None:
    faulthandler.enable()  # a crash says where, in one traceback on stderr, instead of a bare -11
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
        run_own_exit_handlers()
    else:
        atexit._run_exitfuncs()  # what a normal exit runs, then no teardown: nothing is left to tear down
    flush_stdout_or_drop()  # a reader that left early: what it did not take is dropped
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    entrypoint()
