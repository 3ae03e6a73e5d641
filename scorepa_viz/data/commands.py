"""The `scorepa-viz data ...` commands: one config dataclass each, and the function that does its work.

    generate      synthetic PartNet-like shapes into an HDF5 file (GenerateConfig, generate_file)
    convert-dgl   the DGL prepared PartNet data into our HDF5 format (ConvertDglConfig, convert_dgl)
    preview       a PNG grid of a file's first shapes (PreviewConfig, preview_file)
    import-mesh   your own furniture, a mesh file a shape (ImportMeshConfig, import_meshes)

Bad settings raise ValueError with a one-line message, before any work; outputs are checked
writable before the work starts and written atomically.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import tyro
from tqdm import tqdm

from ..atomic import check_output_path
from ..constants import Category
from .dgl import iter_dgl_split, read_shape_ids
from .generate import DEFAULT_MERGE, Merge, generate_parallel, usable_workers
from .h5format import ShapeFile, write_shapes
from .mesh_import import import_mesh_files, unit_scale
from .preview import render_grid
from .synthetic import GRAMMARS, families


@dataclass(frozen=True)
class GenerateConfig:
    """Generate synthetic PartNet-like shapes into an HDF5 file, with a progress bar."""

    category: Category  # chair, table or lamp.
    out: Path  # the HDF5 file to write (written atomically).
    split: str = "train"  # split name stored in the file (train, val, test).
    num: int = 6000  # number of shapes.
    seed: int = 0  # split seed; shape i depends only on (seed, i).
    workers: int = 1  # processes generating in parallel (at most one per core and one per shape).
    generator: Literal["grammar", "families"] = "grammar"  # grammar: slots combined freely (split v4 on); families: the templates of splits v1-v3.
    hold_out: tuple[str, ...] = ()  # grammar options never drawn, e.g. support=pedestal back=ladder (a leave-one-out check's training set).
    require: tuple[str, ...] = ()  # grammar options every shape has (that check's test set).
    merge: Merge | None = None  # grammar (default two-way): two-way merges a shape down to its drawn part count (uniform on 2-20) and cuts one below it into pieces (boards, pole sections) up to it; to-count only merges (the training data of 2026-12-24); v4 overshoots, as test splits v4 were made.
    exclude_families: tuple[str, ...] = ()  # families generator: leave these families out (e.g. shell folding).
    only_families: tuple[str, ...] = ()  # families generator: only these families.


def generate_file(config: GenerateConfig) -> int:
    """Write `config.num` generated shapes to `config.out`; returns the count written."""
    category, num, workers = config.category, config.num, config.workers
    if num < 1:
        raise ValueError(f"--num must be >= 1, got {num}")
    if config.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {config.seed}")
    usable = usable_workers(workers, num)
    if usable < workers:
        print(f"scorepa-viz: using {usable} worker{'s' if usable > 1 else ''} "
              f"(--workers {workers}; this machine has {os.cpu_count()} cores, and {num} shapes were asked for)",
              file=sys.stderr, flush=True)
    grammar = config.generator == "grammar"
    if grammar and (config.exclude_families or config.only_families):
        raise ValueError("--exclude-families and --only-families are the families generator's: "
                         "pass --generator families, or --hold-out / --require grammar options")
    if not grammar and (config.hold_out or config.require or config.merge is not None):
        raise ValueError("--hold-out, --require and --merge are the grammar's options: leave --generator at grammar")
    merge = config.merge or DEFAULT_MERGE
    exclude = () if grammar else held_out(category, config.exclude_families, config.only_families)
    if grammar:  # the tags are checked, and a plan that satisfies them must exist, before the work
        GRAMMARS[category].draw(np.random.default_rng(0), config.hold_out, config.require)
    check_output_path(config.out)  # before the work: a full or read-only disk must not cost the whole run
    shapes = generate_parallel(category, num, config.seed, workers, exclude, generator=config.generator,
                               held_out=config.hold_out, required=config.require, merge=merge)
    bar = tqdm(shapes, total=num, desc=f"generate {category}/{config.split}")
    if grammar:
        attrs = {"generator": "scorepa_viz.data.synthetic.compose", "seed": config.seed, "num": num,
                 "held_out": " ".join(config.hold_out), "required": " ".join(config.require), "merge": merge}
    else:  # as splits v1-v3 were written
        attrs = {"generator": "scorepa_viz.data.synthetic", "seed": config.seed, "num": num,
                 "excluded_families": ",".join(exclude)}
    n = write_shapes(config.out, bar, category=category, split=config.split, attrs=attrs)
    print(f"wrote {n} {category} shapes to {config.out}")
    return n


def held_out(category: str, exclude_families: tuple[str, ...], only_families: tuple[str, ...]) -> tuple[str, ...]:
    """The families to leave out, from --exclude-families or --only-families (names checked)."""
    if exclude_families and only_families:
        raise ValueError("pass --exclude-families or --only-families, not both")
    exclude = tuple(exclude_families)
    if only_families:
        families(category, exclude=only_families)  # names checked
        exclude = tuple(f for f in families(category) if f not in only_families)
    if not families(category, exclude=exclude):
        raise ValueError(f"no {category} family is left to generate")
    return exclude


@dataclass(frozen=True)
class ConvertDglConfig:
    """Convert the DGL prepared PartNet data (<root>/<Cat>.<split>.npy, shape_data/, contact_points/) to HDF5."""

    root: Path  # the prepared-data directory.
    category: str  # Chair, Table or Lamp.
    split: str  # train, val or test.
    out: Path  # the HDF5 file to write.
    trust_pickle: bool = False  # the .npy files are pickles, and loading a pickle can run code; pass this only for files you trust.


def convert_dgl(config: ConvertDglConfig) -> int:
    """Write the split's shapes to `config.out`; returns the count written."""
    check_output_path(config.out)
    root, category, split = config.root, config.category, config.split
    n_ids = len(read_shape_ids(root, category, split, config.trust_pickle))
    bar = tqdm(iter_dgl_split(root, category, split, config.trust_pickle), total=n_ids,
               desc=f"convert {category}/{split}")
    n = write_shapes(config.out, bar, category=category.lower(), split=split, attrs={"source": "dgl", "root": str(root)})
    print(f"wrote {n} shapes to {config.out}")
    return n


@dataclass(frozen=True)
class PreviewConfig:
    """Render a grid of the first shapes of a file, assembled, parts coloured."""

    file: Path  # an HDF5 dataset file.
    out: Path  # the PNG to write.
    num: int = 16  # how many shapes.
    cols: int = 4  # grid columns.


def preview_file(config: PreviewConfig) -> Path:
    """Write the grid PNG; returns its path."""
    if config.num < 1 or config.cols < 1:
        raise ValueError(f"--num and --cols must be >= 1, got {config.num} and {config.cols}")
    check_output_path(config.out)
    f = ShapeFile(config.file)
    written = render_grid([f[i] for i in range(min(config.num, len(f)))], config.out, cols=config.cols)
    print(f"wrote {written}")
    return written


@dataclass(frozen=True)
class ImportMeshConfig:
    """Import your own furniture: each GLB/GLTF/OBJ/PLY file becomes one shape, one node/mesh per part."""

    files: tyro.conf.Positional[tuple[Path, ...]]  # the mesh files; OBJ parts are its groups or objects.
    category: Category  # chair, table or lamp.
    out: Path  # the HDF5 file to write.
    up: Literal["y", "z", "x"] = "y"  # the files' up axis, turned into our +y.
    units: Literal["m", "cm", "mm", "in"] = "m"  # the files' length unit.
    scale: Optional[float] = None  # factor to metres, instead of --units.
    split_connected: bool = False  # parts are the connected components of the meshes (one welded mesh, e.g. a PLY).
    seed: int = 0  # point-sampling seed; file i uses seed + i.


def import_meshes(config: ImportMeshConfig) -> int:
    """Write one shape per file to `config.out`; returns the count written."""
    if config.scale is not None and config.units != "m":
        raise ValueError("pass --scale or --units, not both")
    check_output_path(config.out)
    recs = import_mesh_files(list(config.files), config.category, seed=config.seed, up=config.up,
                             to_metres=unit_scale(config.units, config.scale), split_connected=config.split_connected)
    n = write_shapes(config.out, recs, category=config.category, split="test",
                     attrs={"source": "mesh-import", "files": "\n".join(map(str, config.files)), "up": config.up})
    print(f"wrote {n} {config.category} shapes ({sum(r.num_parts for r in recs)} parts) to {config.out}")
    return n
