"""Your own furniture: part meshes from GLB / GLTF / OBJ / PLY files, one file a shape, into our HDF5 format.

A file is read as a scene (trimesh.load(..., force="scene")) and each node that holds a mesh is one part,
placed by its scene-graph world transform. OBJ files: one part per `g` group or `o` object. With
split_connected, each mesh is cut into its edge-connected components instead (a single welded PLY, say).
The parts are rotated so the file's up axis becomes +y, scaled to metres, and handed to
process.process_raw_shape, which does the rest of the DGL conventions (canonical OBB frames, 1000 points
a part, unit scale, centring, contacts, geo ids).

Labels are the node / group names with a trailing copy number dropped ("leg.001", "leg_2" -> "leg"), so
that copies of one part share a geo id; nameless parts are "part".
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import trimesh

from .process import MAX_PARTS, ShapeRecord, process_raw_shape
from .synthetic import RawPart, RawShape

SUPPORTED_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
UNITS_TO_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
MIN_PARTS = 2  # one part has nothing to assemble
# A part whose area is below this fraction of the squared scene diagonal has no surface to sample.
DEGENERATE_AREA_FRACTION = 1e-12

# Proper rotations taking the file's up axis onto +y (the other two axes follow right-handedly).
UP_TO_Y = {
    "y": np.eye(4),
    "z": trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]),  # +z -> +y, +y -> -z
    "x": trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1]),  # +x -> +y, +y -> -x
}


class MeshImportError(ValueError):
    """A mesh file that can't become a shape; one line naming the file (and the part, when one is at fault)."""


def unit_scale(units: str = "m", scale: float | None = None) -> float:
    """Factor taking file coordinates to metres: `scale` when given, else the factor of `units`."""
    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise MeshImportError(f"--scale must be a positive number, got {scale}")
        return float(scale)
    if units not in UNITS_TO_METRES:
        raise MeshImportError(f"--units must be one of {', '.join(UNITS_TO_METRES)}, got {units!r}")
    return UNITS_TO_METRES[units]


def part_label(name: str | None, file: Path) -> str:
    """Semantic label of a node / group name: the name less a trailing copy number; "part" when nameless."""
    if not name:
        return "part"
    base = re.sub(r"[\s._-]*\(?\d+\)?$", "", str(name)).strip()
    # trimesh names nameless geometry "geometry_<i>", and a single-mesh file (PLY) after the file itself
    if not base or base == "geometry" or name in (file.name, file.stem):
        return "part"
    return base


def _one_line(e: BaseException) -> str:
    return " ".join(f"{e.__class__.__name__}: {e}".split())


def load_part_meshes(file: str | Path, split_connected: bool = False) -> list[tuple[str, trimesh.Trimesh]]:
    """The parts of one file as (name, mesh in the file's world frame), scene-graph transforms applied."""
    file = Path(file)
    if file.is_dir():
        raise MeshImportError(f"{file}: is a folder; give the mesh files themselves (for example {file}/*.glb)")
    if file.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshImportError(f"{file}: unsupported file type {file.suffix or '(none)'!r}; "
                              f"use one of {', '.join(SUPPORTED_SUFFIXES)}")
    if not file.is_file():
        raise MeshImportError(f"{file}: no such file")
    kwargs = {}
    if file.suffix.lower() == ".obj":
        # One geometry per `g` / `o`; group_material=False keeps a multi-material group whole.
        kwargs = dict(split_objects=True, split_groups=True, group_material=False)
    try:
        scene = trimesh.load(file, force="scene", **kwargs)
    except Exception as e:  # noqa: BLE001 -- the parsers raise anything on a corrupt file
        raise MeshImportError(f"{file}: can't read it as {file.suffix.lower()[1:].upper()} ({_one_line(e)})") from None

    parts: list[tuple[str, trimesh.Trimesh]] = []
    for node in scene.graph.nodes_geometry:
        world, geom_name = scene.graph[node]  # node -> world transform, and the geometry it instances
        geom = scene.geometry[geom_name]
        if not isinstance(geom, trimesh.Trimesh):
            raise MeshImportError(f"{file}: part {node!r} is empty: no faces (a {geom.__class__.__name__}); "
                                  f"each part must be a triangle mesh")
        mesh = geom.copy()
        mesh.apply_transform(world)
        if not split_connected:
            parts.append((node, mesh))
            continue
        # Weld seams that exporters duplicate for normals and UVs, so a part is one component.
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
        comps = mesh.split(only_watertight=False) if len(mesh.faces) else [mesh]
        parts.extend((node, c) for c in comps)
    return parts


def _check_parts(file: Path, parts: Sequence[tuple[str, trimesh.Trimesh]], split_connected: bool) -> None:
    n = len(parts)
    what = "connected components" if split_connected else "parts"
    if n == 0:
        raise MeshImportError(f"{file}: no part meshes in the file")
    if n < MIN_PARTS:
        hint = "" if split_connected else ", or pass --split-connected to cut one mesh into its connected components"
        raise MeshImportError(f"{file}: 1 part ({parts[0][0]!r}); a shape needs {MIN_PARTS}..{MAX_PARTS}: "
                              f"export one node / mesh (OBJ: one group or object) per part{hint}")
    if n > MAX_PARTS:
        raise MeshImportError(f"{file}: {n} {what}; at most {MAX_PARTS} are supported (merge small pieces into their parts)")
    for name, mesh in parts:
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise MeshImportError(f"{file}: part {name!r} is empty (no faces)")
        if not np.all(np.isfinite(mesh.vertices)):
            raise MeshImportError(f"{file}: part {name!r} has NaN or infinite vertex coordinates")
    allv = np.concatenate([m.vertices for _, m in parts])
    diag2 = float(np.sum((allv.max(0) - allv.min(0)) ** 2))
    for name, mesh in parts:
        if diag2 == 0 or not mesh.area > DEGENERATE_AREA_FRACTION * diag2:
            raise MeshImportError(f"{file}: part {name!r} is degenerate (zero surface area)")


def raw_shape_from_file(file: str | Path, category: str, up: str = "y", to_metres: float = 1.0,
                        split_connected: bool = False) -> RawShape:
    """One file -> RawShape: parts in the shape frame (+y up, metres), identity transforms, one template each."""
    file = Path(file)
    if up not in UP_TO_Y:
        raise MeshImportError(f"--up must be one of {', '.join(UP_TO_Y)}, got {up!r}")
    named = load_part_meshes(file, split_connected)
    _check_parts(file, named, split_connected)
    frame = np.diag([to_metres] * 3 + [1.0]) @ UP_TO_Y[up]
    parts = []
    for i, (name, mesh) in enumerate(named):
        mesh.apply_transform(frame)
        parts.append(RawPart(template=mesh, transform=np.eye(4), label=part_label(name, file), template_key=i))
    return RawShape(category, "imported", parts)


def import_mesh_file(file: str | Path, category: str, shape_id: str, seed: int = 0, up: str = "y",
                     to_metres: float = 1.0, split_connected: bool = False) -> ShapeRecord:
    """One file -> ShapeRecord in the DGL conventions (see process). Deterministic given seed."""
    file = Path(file)
    raw = raw_shape_from_file(file, category, up, to_metres, split_connected)
    try:
        return process_raw_shape(raw, shape_id, seed)
    except Exception as e:  # noqa: BLE001 -- qhull and friends; name the part that breaks, if one does
        for part in raw.parts:
            try:
                trimesh.bounds.oriented_bounds(part.template)
            except Exception as pe:  # noqa: BLE001
                raise MeshImportError(f"{file}: part {part.label!r} has no usable bounding box ({_one_line(pe)})") from None
        raise MeshImportError(f"{file}: can't process the shape ({_one_line(e)})") from None


def shape_ids(files: Iterable[str | Path]) -> list[str]:
    """One id per file: its stem, with _2, _3, ... added where stems repeat."""
    seen: dict[str, int] = {}
    out = []
    for f in files:
        stem = Path(f).stem or "shape"
        seen[stem] = seen.get(stem, 0) + 1
        out.append(stem if seen[stem] == 1 else f"{stem}_{seen[stem]}")
    return out


def import_mesh_files(files: Sequence[str | Path], category: str, seed: int = 0, up: str = "y",
                      to_metres: float = 1.0, split_connected: bool = False,
                      progress: bool = True) -> list[ShapeRecord]:
    """Every file -> one ShapeRecord; all are processed before anything is written, so a bad file writes nothing."""
    from tqdm import tqdm

    if not files:
        raise MeshImportError("no mesh files given")
    # disable=None: no bar when stderr is not a terminal, so errors stay one line in logs and tests
    bar = tqdm(list(zip(files, shape_ids(files))), desc=f"import {category}", unit="file",
               disable=None if progress else True)
    return [import_mesh_file(f, category, sid, seed + i, up, to_metres, split_connected)
            for i, (f, sid) in enumerate(bar)]
