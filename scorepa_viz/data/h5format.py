"""The dataset file: one HDF5 file per category and split, one group per shape (see README, "Dataset format").

Root attrs: format = "scorepa-viz-parts/1", category, split, and free-form provenance.
Group "<shape_id>": datasets part_pcs f32 [P, 1000, 3], part_poses f32 [P, 7] (tx ty tz qw qx qy qz),
geo_part_ids i32 [P], contact_points f32 [P, P, 4] (optional on read: computed from the ground truth
when absent), optional part meshes (mesh_vertices f32 [V, 3], mesh_faces i32 [F, 3],
mesh_vertex_counts i32 [P], mesh_face_counts i32 [P], faces indexed per part), part_labels (str [P])
and sym f32 [P, 3] (mirror symmetry flags; optional on read: computed from the clouds when absent);
attrs category, shape_id.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Iterable, Iterator

import h5py
import numpy as np

from ..atomic import OutputError, atomic_path, check_output_path
from .process import ShapeRecord, compute_contact_points, part_symmetry, symmetry_of, validate_record

FORMAT = "scorepa-viz-parts/1"


class DatasetError(ValueError):
    """A dataset file that can't be used; the message names the file and the problem."""


def write_shapes(path: str | os.PathLike, records: Iterable[ShapeRecord], category: str, split: str,
                 attrs: dict | None = None) -> int:
    """Write records to a new HDF5 file, atomically. Returns the count.

    The destination is checked before the first record is asked for (records may be a generator
    doing the real work); the file is written beside it under a hidden name and renamed at the end.
    An error, a signal, or a disk about to fill leaves no partial file and an existing file as it was.
    """
    path = check_output_path(path)
    n = 0
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"format": FORMAT, "category": category, "split": split, **(attrs or {})})
            for rec in records:
                if rec.category != category:
                    raise DatasetError(f"{path}: shape {rec.shape_id} is a {rec.category}, file is {category}")
                if rec.shape_id in f:
                    raise DatasetError(f"{path}: shape id {rec.shape_id!r} comes twice")
                validate_record(rec, str(path))
                _check_points(rec.part_pcs, rec.shape_id, path)
                _check_room(tmp, path, rec)
                _write_group(f.create_group(rec.shape_id), rec)
                n += 1
        if n == 0:
            raise DatasetError(f"{path}: no shapes to write")
    return n


def _check_room(tmp: Path, path: Path, rec: ShapeRecord) -> None:
    """Stop before a write would fill the disk: HDF5 can crash outright when a write fails (a
    segmentation fault on a full tmpfs), so this is checked here rather than caught after."""
    need = sum(a.nbytes for a in (rec.part_pcs, rec.part_poses, rec.contact_points, rec.geo_part_ids))
    if rec.meshes is not None:
        need += sum(v.nbytes + f.nbytes for v, f in rec.meshes)
    free = shutil.disk_usage(tmp.parent).free
    if free < 2 * need + (1 << 20):
        raise OutputError(f"{path}: the disk is full ({free} bytes left before shape {rec.shape_id}); nothing was written")


def _check_points(pcs: np.ndarray, shape_id: str, where) -> None:
    if pcs.ndim == 3 and pcs.shape[1] == 0:
        raise DatasetError(f"{where}: shape {shape_id}: its part clouds have 0 points")


def _write_group(g: h5py.Group, rec: ShapeRecord) -> None:
    g.attrs["category"] = rec.category
    g.attrs["shape_id"] = rec.shape_id
    g.create_dataset("part_pcs", data=rec.part_pcs.astype(np.float32))
    g.create_dataset("part_poses", data=rec.part_poses.astype(np.float32))
    g.create_dataset("geo_part_ids", data=rec.geo_part_ids.astype(np.int32))
    g.create_dataset("contact_points", data=rec.contact_points.astype(np.float32))
    g.create_dataset("sym", data=symmetry_of(rec).astype(np.float32))
    if rec.meshes is not None:
        g.create_dataset("mesh_vertices", data=np.concatenate([v for v, _ in rec.meshes]).astype(np.float32))
        g.create_dataset("mesh_faces", data=np.concatenate([f for _, f in rec.meshes]).astype(np.int32))
        g.create_dataset("mesh_vertex_counts", data=np.array([len(v) for v, _ in rec.meshes], dtype=np.int32))
        g.create_dataset("mesh_face_counts", data=np.array([len(f) for _, f in rec.meshes], dtype=np.int32))
    if rec.labels is not None:
        g.create_dataset("part_labels", data=np.array(rec.labels, dtype=h5py.string_dtype()))


class ShapeFile:
    """Lazy reader: the file stays closed until a shape is read, and each shape is read on demand.

    Safe to use from DataLoader workers: the handle is reopened in each process.
    """

    def __init__(self, path: str | os.PathLike, category: str | None = None, load_meshes: bool = True):
        self.path = Path(path)
        self.load_meshes = load_meshes
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such dataset file")
        if self.path.is_dir():
            raise DatasetError(f"{self.path}: is a folder; give an HDF5 dataset file (.h5)")
        if not h5py.is_hdf5(self.path):
            raise DatasetError(f"{self.path}: not an HDF5 file (a dataset file is HDF5, written by `scorepa-viz data ...`)")
        try:
            with h5py.File(self.path, "r") as f:
                self.attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
                self.keys = sorted(f.keys())
                not_groups = [k for k in self.keys if f.get(k, getclass=True) is not h5py.Group]
        except OSError as e:
            raise DatasetError(f"{self.path}: not a readable HDF5 file ({e.__class__.__name__}: truncated or corrupt?)") from None
        if self.attrs.get("format") != FORMAT:
            raise DatasetError(f"{self.path}: not a scorepa-viz dataset (format attr {self.attrs.get('format')!r}, expected {FORMAT!r})")
        if not self.keys:
            raise DatasetError(f"{self.path}: the file holds no shapes")
        if not_groups:
            raise DatasetError(f"{self.path}: {not_groups[0]!r} is not a shape group (every key at the root is one "
                               f"shape){f' (and {len(not_groups) - 1} more)' if len(not_groups) > 1 else ''}")
        self.category = str(self.attrs.get("category", ""))
        if category is not None and self.category.lower() != category.lower():
            raise DatasetError(f"{self.path}: holds {self.category!r} shapes, but {category!r} was asked for")
        self._h5: h5py.File | None = None
        self._pid = -1

    def __len__(self) -> int:
        return len(self.keys)

    def __iter__(self) -> Iterator[ShapeRecord]:
        for i in range(len(self)):
            yield self[i]

    def _file(self) -> h5py.File:
        if self._h5 is None or self._pid != os.getpid():
            self._h5 = h5py.File(self.path, "r")
            self._pid = os.getpid()
        return self._h5

    def part_counts(self) -> list[int]:
        """Parts of every shape, read from the dataset headers only (no points, no contacts)."""
        f = self._file()
        try:
            return [int(f[k]["part_pcs"].shape[0]) for k in self.keys]
        except (OSError, KeyError, TypeError, IndexError) as e:
            raise DatasetError(f"{self.path}: can't read the part counts ({e}; a key that is not a shape group?)") from None

    def __getitem__(self, i: int) -> ShapeRecord:
        key = self.keys[i]
        try:
            g = self._file()[key]
            if not isinstance(g, h5py.Group):
                raise KeyError(f"{key!r} is a {type(g).__name__.lower()}, not a shape group")
            rec = _read_group(g, key, self.category, self.load_meshes)
        except DatasetError:
            raise
        except (OSError, KeyError) as e:
            raise DatasetError(f"{self.path}: shape {key} can't be read ({str(e).strip(chr(34))})") from None
        except (TypeError, ValueError) as e:  # e.g. strings where numbers belong
            raise DatasetError(f"{self.path}: shape {key} holds data of the wrong type ({e})") from None
        try:
            validate_record(rec, str(self.path))
        except ValueError as e:
            raise DatasetError(str(e)) from None
        return rec

    def __getstate__(self):
        return {**self.__dict__, "_h5": None, "_pid": -1}


def _read_group(g: h5py.Group, key: str, category: str, load_meshes: bool = True) -> ShapeRecord:
    for name in ("part_pcs", "part_poses", "geo_part_ids"):
        if name not in g:
            raise KeyError(f"missing dataset {name!r}")
    for name in ("part_pcs", "part_poses", "geo_part_ids", "contact_points", "sym"):
        if name in g and (not isinstance(g[name], h5py.Dataset) or g[name].dtype.kind not in "fiu"):
            what = g[name].dtype if isinstance(g[name], h5py.Dataset) else "a group"
            raise TypeError(f"{name} is {what}, not numbers")
    pcs = np.asarray(g["part_pcs"], dtype=np.float32)
    _check_points(pcs, key, g.file.filename)
    poses = np.asarray(g["part_poses"], dtype=np.float32)
    if "contact_points" in g:
        contacts = np.asarray(g["contact_points"], dtype=np.float32)
    elif pcs.ndim == 3 and poses.shape == (pcs.shape[0], 7):
        contacts = compute_contact_points(pcs, poses)
    else:
        contacts = np.zeros((0, 0, 4), dtype=np.float32)  # validate_record reports the bad shapes
    meshes = None
    if load_meshes and "mesh_vertices" in g:
        v_all, f_all = np.asarray(g["mesh_vertices"]), np.asarray(g["mesh_faces"])
        v_off = np.concatenate([[0], np.cumsum(g["mesh_vertex_counts"])])
        f_off = np.concatenate([[0], np.cumsum(g["mesh_face_counts"])])
        meshes = [(v_all[v_off[i]:v_off[i + 1]], f_all[f_off[i]:f_off[i + 1]]) for i in range(len(v_off) - 1)]
    labels = None
    if "part_labels" in g:
        labels = [s.decode() if isinstance(s, bytes) else str(s) for s in g["part_labels"][()]]
    if "sym" in g:
        sym = np.asarray(g["sym"], dtype=np.float32)
    elif pcs.ndim == 3 and pcs.shape[-1] == 3:
        sym = part_symmetry(pcs)
    else:
        sym = None  # validate_record reports the bad clouds
    cat = g.attrs.get("category", category)
    return ShapeRecord(
        shape_id=str(g.attrs.get("shape_id", key)),
        category=cat.decode() if isinstance(cat, bytes) else str(cat),
        part_pcs=pcs, part_poses=poses,
        geo_part_ids=np.asarray(g["geo_part_ids"], dtype=np.int32),
        contact_points=contacts, meshes=meshes, labels=labels, sym=sym,
    )
