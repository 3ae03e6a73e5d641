"""`scorepa-viz`: the viewer by default, plus `data`, `train`, `eval`, `record`, `replay` and
`import-official` / `export-official` subcommands.

    scorepa-viz --category chair                      launch the viewer (same as `scorepa-viz view ...`)
    scorepa-viz data generate|convert-dgl|preview     datasets
    scorepa-viz data import-mesh FILE... --out F      your own furniture (GLB/GLTF/OBJ/PLY, a file a shape)
    scorepa-viz train --category chair                train (or `--model bglobal`)
    scorepa-viz eval --category chair                 the paper's Table 1 / Table 2 forms
    scorepa-viz record ... / replay <file>            videos and standalone replays
    scorepa-viz import-official|export-official       the paper's pretrained state dicts <-> our checkpoints

Errors in what the user passed (files, categories, values) print one line and exit with status 2;
set SCOREPA_DEBUG=1 for the traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Literal, Optional

import tyro

Category = Literal["chair", "table", "lamp"]


class UserError(Exception):
    """A problem with what the user asked for; printed as one line."""


# -- data ----------------------------------------------------------------------------------------
def data_generate(category: Category, out: Path, split: str = "train", num: int = 6000, seed: int = 0,
                  workers: int = 1) -> None:
    """Generate synthetic PartNet-like shapes into an HDF5 file, with a progress bar.

    Args:
        category: chair, table or lamp.
        out: the HDF5 file to write (written atomically).
        split: split name stored in the file (train, val, test).
        num: number of shapes.
        seed: split seed; shape i depends only on (seed, i).
        workers: processes generating in parallel.
    """
    from tqdm import tqdm

    from .data.generate import generate_record
    from .data.h5format import write_shapes

    if num < 1:
        raise UserError(f"--num must be >= 1, got {num}")

    def records():
        if workers <= 1:
            for i in range(num):
                yield generate_record(category, seed, i)
            return
        import multiprocessing as mp
        from functools import partial

        with mp.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(partial(_gen_one, category, seed), range(num), chunksize=8)

    bar = tqdm(records(), total=num, desc=f"generate {category}/{split}")
    n = write_shapes(out, bar, category=category, split=split,
                     attrs={"generator": "scorepa_viz.data.synthetic", "seed": seed, "num": num})
    print(f"wrote {n} {category} shapes to {out}")


def _gen_one(category, seed, i):
    from .data.generate import generate_record

    return generate_record(category, seed, i)


def data_convert_dgl(root: Path, category: str, split: str, out: Path, trust_pickle: bool = False) -> None:
    """Convert the DGL prepared PartNet data (<root>/<Cat>.<split>.npy, shape_data/, contact_points/) to HDF5.

    Args:
        root: the prepared-data directory.
        category: Chair, Table or Lamp.
        split: train, val or test.
        out: the HDF5 file to write.
        trust_pickle: the .npy files are pickles, and loading a pickle can run code; pass this only for files you trust.
    """
    from tqdm import tqdm

    from .data.dgl import iter_dgl_split, read_shape_ids
    from .data.h5format import write_shapes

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
    from .data.h5format import ShapeFile
    from .data.preview import render_grid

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
    from .data.h5format import write_shapes
    from .data.mesh_import import import_mesh_files, unit_scale

    if scale is not None and units != "m":
        raise UserError("pass --scale or --units, not both")
    recs = import_mesh_files(files, category, seed=seed, up=up, to_metres=unit_scale(units, scale),
                             split_connected=split_connected)
    n = write_shapes(out, recs, category=category, split="test",
                     attrs={"source": "mesh-import", "files": "\n".join(map(str, files)), "up": up})
    print(f"wrote {n} {category} shapes ({sum(r.num_parts for r in recs)} parts) to {out}")


# -- train / eval ---------------------------------------------------------------------------------
def train_cmd(cfg: "TrainConfig") -> None:  # noqa: F821 (resolved at call time)
    from .train import train

    cfg.validate()  # here, not in __post_init__: tyro would wrap the message in a box
    cfg.check_out_dir()  # before any work: a forgotten --resume must not replace hours of training
    if not cfg.data_path().exists():
        raise UserError(f"{cfg.data_path()}: no training data; make it with "
                        f"`scorepa-viz data generate --category {cfg.category} --out {cfg.data_path()}`")
    train(cfg)


def _run_data(argv: list[str]) -> None:
    tyro.extras.subcommand_cli_from_dict(
        {"generate": data_generate, "convert-dgl": data_convert_dgl, "preview": data_preview,
         "import-mesh": data_import_mesh},
        args=argv, prog="scorepa-viz data")


def _run_train(argv: list[str]) -> None:
    from .train import TrainConfig

    train_cmd(tyro.cli(TrainConfig, args=argv, prog="scorepa-viz train"))


def _run_eval(argv: list[str]) -> None:
    from .evaluate import eval_cmd

    # `--json FILE` is the short spelling of `--json-out FILE`.
    argv = ["--json-out" if a == "--json" else "--json-out=" + a[7:] if a.startswith("--json=") else a for a in argv]
    tyro.cli(eval_cmd, args=argv, prog="scorepa-viz eval")


def view_cmd(category: Category = "chair", checkpoint: Optional[Path] = None, data: Optional[Path] = None,
             host: str = "127.0.0.1", port: int = 8080, bglobal_checkpoint: Optional[Path] = None,
             samples: int = 4, max_fps: float = 30.0, allow_remote: bool = False) -> None:
    """Serve the interactive Score-PA viewer and print the URL to open.

    Args:
        category: chair, table or lamp.
        checkpoint: Score-PA checkpoint (default: the shipped one; without it, an UNTRAINED network, labelled so).
        data: HDF5 dataset file (default: the fixed test split).
        host: interface to serve on (keep 127.0.0.1 unless you mean to share it).
        port: port to serve on; the next free one when taken.
        bglobal_checkpoint: B-Global checkpoint shown beside the samples (default: the shipped one, if any).
        samples: initial number K of side-by-side samples (1-10).
        max_fps: most frames a second streamed to each browser tab.
        allow_remote: permit a --host other than loopback (the GUI has no access control).
    """
    from .app.server import run_viewer

    if not 1 <= samples <= 10:
        raise UserError(f"--samples must be between 1 and 10, got {samples}")
    run_viewer(category=category, checkpoint=checkpoint, data=data, host=host, port=port,
               bglobal_checkpoint=bglobal_checkpoint, samples=samples, max_fps=max_fps, allow_remote=allow_remote)


def _run_view(argv: list[str]) -> None:
    tyro.cli(view_cmd, args=argv, prog="scorepa-viz")


def _run_record(argv: list[str]) -> None:
    from .app.record import record_cmd

    tyro.cli(record_cmd, args=argv, prog="scorepa-viz record")


def _run_replay(argv: list[str]) -> None:
    from .app.replay import replay_cmd

    tyro.cli(replay_cmd, args=argv, prog="scorepa-viz replay")


# -- the official implementation's models ---------------------------------------------------------
def import_official_cmd(path: tyro.conf.Positional[Path], category: Category, out: Optional[Path] = None) -> None:
    """Convert a model of the official Score-PA code (pretrained_models/<category>.pth) to our checkpoint.

    Args:
        path: the official .pth, a plain state dict of its `Network` (loaded weights-only: no pickled code runs).
        category: chair, table or lamp: what the model was trained on.
        out: the checkpoint to write (default: checkpoints/<category>_official.safetensors).
    """
    from .checkpoint import save_checkpoint
    from .official import import_official
    from .paths import CHECKPOINT_DIR

    model, meta = import_official(path, category)
    out = out if out is not None else CHECKPOINT_DIR / f"{category}_official.safetensors"
    save_checkpoint(out, model, meta)
    print(f"wrote {out} (feat_len {model.config.feat_len}, sha256 {meta['provenance']['sha256'][:12]}...)")


def export_official_cmd(checkpoint: tyro.conf.Positional[Path], out: Path) -> None:
    """Write a Score-PA checkpoint as a state dict the official code's `Network` loads.

    Args:
        checkpoint: our .safetensors checkpoint (graph and instance label "official", the paper's encoder).
        out: the .pth to write.
    """
    from .checkpoint import load_checkpoint
    from .official import export_official

    flags = export_official(load_checkpoint(checkpoint, kind="score").model, out)
    print(f"wrote {out}; the official test.py loads it with --model_dir {out} "
          + " ".join(f"--{k} {v:g}" for k, v in flags.items()))


def _run_import_official(argv: list[str]) -> None:
    tyro.cli(import_official_cmd, args=argv, prog="scorepa-viz import-official")


def _run_export_official(argv: list[str]) -> None:
    tyro.cli(export_official_cmd, args=argv, prog="scorepa-viz export-official")


COMMANDS = {"data": _run_data, "train": _run_train, "eval": _run_eval, "view": _run_view,
            "record": _run_record, "replay": _run_replay,
            "import-official": _run_import_official, "export-official": _run_export_official}


def main(argv: list[str]) -> int:
    from .checkpoint import CheckpointError
    from .data.dgl import DGLError
    from .data.h5format import DatasetError

    if argv and argv[0] in COMMANDS:
        run, rest = COMMANDS[argv[0]], argv[1:]
    else:
        run, rest = _run_view, argv
    try:
        run(rest)
    except (UserError, DatasetError, CheckpointError, DGLError, ValueError, FileNotFoundError) as e:
        if os.environ.get("SCOREPA_DEBUG"):
            raise
        print(f"scorepa-viz: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


def entrypoint() -> None:
    sys.exit(main(sys.argv[1:]))


if __name__ == "__main__":
    entrypoint()
