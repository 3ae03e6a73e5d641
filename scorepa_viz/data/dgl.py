"""Reader for the real PartNet data as prepared by Huang et al. 2020 (DGL), which Score-PA trains on.

Layout under <root>:
  <Cat>.<split>.npy                                   shape ids
  shape_data/<id>_level3.npy                          pickled dict: part_pcs [P, 1000, 3],
                                                      part_poses [P, 7] (t, q wxyz), geo_part_ids [P], sym, ...
  contact_points/pairs_with_contact_points_<id>_level3.npy   [P, P, 4]

The .npy files hold pickles, and unpickling runs arbitrary code: reading needs an explicit trust flag.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from .process import ShapeRecord, compute_contact_points, part_symmetry, validate_record

UNTRUSTED_MESSAGE = (
    "the DGL prepared-data .npy files are Python pickles, and loading a pickle runs arbitrary code; "
    "only read files from a source you trust, and confirm it with --trust-pickle"
)


class DGLError(ValueError):
    """A problem with a DGL prepared-data directory; the message names the file."""


def dgl_category_name(category: str) -> str:
    """chair -> Chair (the file names capitalise the category)."""
    return category[:1].upper() + category[1:].lower()


def _load_npy(path: Path, what: str):
    """np.load with pickles allowed (the caller has --trust-pickle); any failure is one DGLError line.

    A damaged or foreign pickle can fail with almost any exception from inside the unpickler, so
    every Exception is caught here, named, and reported with the file.
    """
    try:
        return np.load(path, allow_pickle=True)
    except Exception as e:  # noqa: BLE001 (see the docstring)
        first = str(e).strip().splitlines()[0][:160] if str(e).strip() else ""
        raise DGLError(f"{path}: can't read it as {what} ({type(e).__name__}{': ' + first if first else ''})") from None


def read_shape_ids(root: str | Path, category: str, split: str, trust_pickle: bool) -> list[str]:
    """Shape ids of <root>/<Cat>.<split>.npy."""
    if not trust_pickle:
        raise DGLError(f"refusing to read {root}: {UNTRUSTED_MESSAGE}")
    path = Path(root) / f"{dgl_category_name(category)}.{split}.npy"
    if not path.exists():
        raise DGLError(f"{path}: no such shape-id list")
    ids = _load_npy(path, "a shape-id list")
    if not isinstance(ids, np.ndarray) or ids.dtype.kind not in "iuUSO":
        raise DGLError(f"{path}: not a shape-id list (holds {type(ids).__name__} {getattr(ids, 'dtype', '')})")
    return [str(int(i)) if np.issubdtype(np.asarray(i).dtype, np.integer) else str(i) for i in np.ravel(ids)]


def read_dgl_shape(root: str | Path, shape_id: str, category: str, trust_pickle: bool, level: int = 3) -> ShapeRecord:
    """One DGL shape as a ShapeRecord (no meshes; contacts computed when the contact file is missing)."""
    if not trust_pickle:
        raise DGLError(f"refusing to read {root}: {UNTRUSTED_MESSAGE}")
    root = Path(root)
    data_path = root / "shape_data" / f"{shape_id}_level{level}.npy"
    if not data_path.exists():
        raise DGLError(f"{data_path}: missing shape file")
    loaded = _load_npy(data_path, "a DGL shape file")
    try:
        data = loaded.item()
        pcs = np.asarray(data["part_pcs"], dtype=np.float32)
        if pcs.ndim != 3 or pcs.shape[1] == 0:
            raise ValueError(f"part_pcs must be [P, N, 3] with N > 0 points, got {list(pcs.shape)}")
        poses = np.asarray(data["part_poses"], dtype=np.float32)
        if poses.shape != (pcs.shape[0], 7):
            raise ValueError(f"part_poses must be [{pcs.shape[0]}, 7], got {list(poses.shape)}")
        geo = np.asarray(data["geo_part_ids"], dtype=np.int32)
        # DGL's files carry the symmetry record; computed with the same criterion where one lacks it.
        sym = np.asarray(data["sym"], dtype=np.float32) if "sym" in data else part_symmetry(pcs)
    except (KeyError, ValueError, OSError, AttributeError, TypeError, IndexError) as e:
        raise DGLError(f"{data_path}: not a DGL shape file ({e.__class__.__name__}: {e})") from None
    contact_path = root / "contact_points" / f"pairs_with_contact_points_{shape_id}_level{level}.npy"
    if contact_path.exists():
        try:
            contacts = np.asarray(_load_npy(contact_path, "a contact-point array"), dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise DGLError(f"{contact_path}: not a contact-point array ({e})") from None
    else:
        contacts = compute_contact_points(pcs, poses)
    rec = ShapeRecord(shape_id=str(shape_id), category=category.lower(), part_pcs=pcs, part_poses=poses,
                      geo_part_ids=geo, contact_points=contacts, sym=sym)
    try:
        validate_record(rec, str(data_path))
    except ValueError as e:
        raise DGLError(str(e)) from None
    return rec


def iter_dgl_split(root: str | Path, category: str, split: str, trust_pickle: bool) -> Iterator[ShapeRecord]:
    """Every shape of a split, in the order of its id list."""
    for sid in read_shape_ids(root, category, split, trust_pickle):
        yield read_dgl_shape(root, sid, category, trust_pickle)
