"""Turn raw parts into the DGL prepared-data conventions (Huang et al. 2020), which Score-PA follows.

- 1000 points sampled on each part's surface;
- each part in its own canonical frame: its oriented bounding box (trimesh.bounds.oriented_bounds),
  centred at the box centre; the pose (t, q wxyz) maps canonical points into the shape, det R = +1;
- the whole shape scaled so the largest box extent over its parts is 1, +y up, centred at the
  centre of its bounding box;
- geo_part_ids: same semantic label and box sizes within 10 % share an id;
- contact points [P, P, 4]: for each ordered pair, the closest point pair of the assembled clouds;
  in contact when its squared distance < 1e-3; [flag, point on part i in part i's frame];
- sym [P, 3]: sym[i, k] = 1 when part i's canonical cloud is mirror-symmetric about the plane
  x_k = 0 (DGL's criterion, `part_symmetry`), so that a part placed mirrored counts as placed; a
  plane that maps the part mesh's vertices onto themselves (`mesh_mirror_planes`) is flagged
  without the sampled test, which misses it on large thin parts such as lamp shades.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..constants import MAX_PARTS

NUM_POINTS = 1000
CONTACT_SQ_THRESHOLD = 1e-3
GEO_EXTENT_TOLERANCE = 0.10
SYM_THRESHOLD = 0.025  # DGL: mirror distance over the sum of the two clouds' maximum radii
# Points of a part mesh for its symmetry test: with 1000 random surface points the sampling noise
# alone puts a perfectly symmetric box at ~0.03, over the threshold; at 5000 it is ~0.014.
SYM_POINTS = 5000


@dataclass(frozen=True)
class ShapeRecord:
    """One shape in the dataset format. numpy arrays; P parts.

    part_pcs (P, 1000, 3) float32 canonical clouds; part_poses (P, 7) float32 (t, q wxyz);
    geo_part_ids (P,) int32; contact_points (P, P, 4) float32;
    meshes: canonical (vertices (V, 3) float32, faces (F, 3) int32) per part, or None;
    labels: semantic label per part, or None;
    sym: (P, 3) float32 mirror symmetry flags (`part_symmetry`); None: computed when needed
    (`symmetry_of`).
    """

    shape_id: str
    category: str
    part_pcs: np.ndarray
    part_poses: np.ndarray
    geo_part_ids: np.ndarray
    contact_points: np.ndarray
    meshes: list[tuple[np.ndarray, np.ndarray]] | None = None
    labels: list[str] | None = None
    sym: np.ndarray | None = None

    @property
    def num_parts(self) -> int:
        return int(self.part_pcs.shape[0])


def part_symmetry(part_pcs: np.ndarray, threshold: float = SYM_THRESHOLD,
                  known: np.ndarray | None = None) -> np.ndarray:
    """Mirror symmetry of canonical clouds (P, N, 3) -> (P, 3) float32 flags.

    sym[i, k] = 1 when cloud i and its mirror image about the plane x_k = 0 are close: the mean
    nearest-neighbour distance from the cloud to its mirror plus that from the mirror to the cloud,
    over the sum of the two clouds' maximum radii, is below `threshold` (DGL's criterion).
    Clouds of random surface points need a few thousand points for the criterion to hold on
    symmetric parts (`SYM_POINTS`); processing tests the part mesh, not the stored cloud.
    known: (P, 3) bool, planes already known to be mirror planes (`mesh_mirror_planes`): flagged
    without a test.
    """
    if part_pcs.ndim != 3 or part_pcs.shape[-1] != 3:
        raise ValueError(f"part_pcs must have shape (P, N, 3), got {part_pcs.shape}")
    known = np.zeros((part_pcs.shape[0], 3), bool) if known is None else np.asarray(known, bool)
    out = known.astype(np.float32)
    for i, pc in enumerate(part_pcs.astype(np.float64)):
        planes = np.flatnonzero(~known[i])
        if not planes.size:
            continue
        radius = float(np.linalg.norm(pc, axis=1).max())
        if radius == 0:
            out[i] = 1.0  # a point at the origin is its own mirror image
            continue
        # Unbalanced, uncompacted: a fifth faster to build and query here (11.2 against 14.0 ms for a
        # box's 5000 points and three mirrors), and the nearest distances are exact either way.
        tree = cKDTree(pc, balanced_tree=False, compact_nodes=False)
        # The mirror to the cloud and back are one term: a reflection M keeps distances, so the
        # nearest point of the mirror to p is as far as the nearest point of the cloud to M p.
        # One tree, and one query for the planes' mirrors, not two a plane.
        mirrors = np.repeat(pc[None], len(planes), axis=0)  # mirror m flips coordinate planes[m]
        mirrors[np.arange(len(planes)), :, planes] *= -1
        there = tree.query(mirrors.reshape(-1, 3))[0].reshape(len(planes), -1).mean(axis=1)
        out[i, planes] = (there / radius < threshold).astype(np.float32)  # (there + back) / (2 radius), back = there
    return out


MIRROR_TOLERANCE = 1e-7  # of a part's radius: how far a mirrored vertex may land from a vertex


def mesh_mirror_planes(vertices: np.ndarray, tolerance: float = MIRROR_TOLERANCE) -> np.ndarray:
    """(3,) bool: the planes x_k = 0 that map a canonical mesh's vertices (V, 3) onto themselves.

    Boxes, cylinders, turned and rounded parts in their box frame are mirror-symmetric by
    construction: their vertex set shows it exactly, in a search of a few hundred vertices instead
    of the sampled test's thousands of points. Only the planes this finds are skipped by that test.
    """
    v = np.asarray(vertices, np.float64)
    radius = float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0
    if radius == 0:
        return np.ones(3, bool)
    tree = cKDTree(v)
    out = np.zeros(3, bool)
    for k in range(3):
        mirror = v.copy()
        mirror[:, k] = -mirror[:, k]
        out[k] = tree.query(mirror)[0].max() <= tolerance * radius
    return out


def symmetry_of(rec: "ShapeRecord") -> np.ndarray:
    """rec.sym, or computed from its clouds when the record has none (P, 3) float32."""
    return rec.sym if rec.sym is not None else part_symmetry(rec.part_pcs)


def _matrix_to_quat_wxyz(r: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion wxyz, w >= 0."""
    import trimesh  # here, not at the top: it takes 0.7 s to import, and reading a file needs none of it
    q = trimesh.transformations.quaternion_from_matrix(r)  # trimesh returns wxyz
    return q if q[0] >= 0 else -q


def assembled_points(part_pcs: np.ndarray, part_poses: np.ndarray) -> np.ndarray:
    """Place canonical clouds (P, N, 3) by poses (P, 7) -> (P, N, 3); p' = R p + t."""
    import trimesh
    out = np.empty_like(part_pcs)
    for i, (pc, pose) in enumerate(zip(part_pcs, part_poses)):
        r = trimesh.transformations.quaternion_matrix(pose[3:])[:3, :3]
        out[i] = pc @ r.T + pose[:3]
    return out


def compute_contact_points(part_pcs: np.ndarray, part_poses: np.ndarray,
                           threshold: float = CONTACT_SQ_THRESHOLD) -> np.ndarray:
    """Contact points (P, P, 4) from the ground-truth assembly of clouds (P, N, 3) and poses (P, 7)."""
    P = part_pcs.shape[0]
    world = assembled_points(part_pcs.astype(np.float64), part_poses.astype(np.float64))
    trees: dict[int, cKDTree] = {}  # built for the parts some near pair queries
    # Two clouds are no nearer than the gap between their bounding boxes: pairs whose gap is clearly
    # past the threshold are skipped unqueried (the same contacts; most pairs of a many-part shape).
    lo, hi = world.min(axis=1), world.max(axis=1)
    gap = np.maximum(0.0, np.maximum(lo[:, None] - hi[None], lo[None] - hi[:, None]))
    near = (gap ** 2).sum(-1) < threshold * (1 + 1e-6)
    contacts = np.zeros((P, P, 4), dtype=np.float32)
    for i in range(P):
        for j in range(i + 1, P):
            if not near[i, j]:
                continue
            if j not in trees:
                trees[j] = cKDTree(world[j])
            # Bounded: a point with nothing of part j within reach gets inf, so only the near ones are searched.
            # The nearest pair is the same whenever it is a contact, and there is none when all are inf.
            dist, idx = trees[j].query(world[i], k=1, distance_upper_bound=float(np.sqrt(threshold)) * (1 + 1e-6))
            a = int(np.argmin(dist))
            if dist[a] ** 2 < threshold:
                contacts[i, j] = (1.0, *part_pcs[i, a])
                contacts[j, i] = (1.0, *part_pcs[j, idx[a]])
    return contacts


def compute_geo_part_ids(labels: list[str], extents: np.ndarray,
                         tolerance: float = GEO_EXTENT_TOLERANCE) -> np.ndarray:
    """Equivalence classes (P,) int32: same label and sorted box extents (P, 3) within a relative tolerance."""
    ids = np.full(len(labels), -1, dtype=np.int32)
    sizes = np.sort(extents, axis=1)
    next_id = 0
    for i in range(len(labels)):
        if ids[i] >= 0:
            continue
        ids[i] = next_id
        for j in range(i + 1, len(labels)):
            if ids[j] < 0 and labels[j] == labels[i]:
                rel = np.abs(sizes[j] - sizes[i]) / np.maximum(sizes[i], 1e-9)
                if np.all(rel <= tolerance):
                    ids[j] = next_id
        next_id += 1
    return ids


def process_raw_shape(raw, shape_id: str, seed: int) -> ShapeRecord:
    """RawShape (data.synthetic) -> ShapeRecord in the DGL conventions. Deterministic given seed."""
    import trimesh
    parts = raw.parts
    if not 1 <= len(parts) <= MAX_PARTS:
        raise ValueError(f"shape {shape_id}: {len(parts)} parts, need 1..{MAX_PARTS}")
    rng = np.random.default_rng(seed)
    # One canonical frame and one point sample per template, so that copies are exactly equivalent.
    templates: dict[int, tuple[np.ndarray, np.ndarray, trimesh.Trimesh, np.ndarray]] = {}
    for part in parts:
        if part.template_key in templates:
            continue
        to_box, extents = trimesh.bounds.oriented_bounds(part.template)
        if np.linalg.det(to_box[:3, :3]) < 0:  # keep det R = +1: flip one box axis
            to_box = np.diag([1.0, 1.0, -1.0, 1.0]) @ to_box
        canon = part.template.copy()
        canon.apply_transform(to_box)
        pts, _ = trimesh.sample.sample_surface(canon, NUM_POINTS, seed=rng)
        dense, _ = trimesh.sample.sample_surface(canon, SYM_POINTS, seed=rng)
        templates[part.template_key] = (to_box, np.asarray(extents, dtype=np.float64), canon, pts,
                                        part_symmetry(dense[None], known=mesh_mirror_planes(canon.vertices)[None])[0])

    poses_m = [part.transform @ np.linalg.inv(templates[part.template_key][0]) for part in parts]
    extents = np.stack([templates[p.template_key][1] for p in parts])
    scale = 1.0 / float(extents.max())
    # Centre the shape at the centre of its axis-aligned bounds.
    world = [trimesh.transform_points(templates[p.template_key][2].vertices, m) for p, m in zip(parts, poses_m)]
    allv = np.concatenate(world)
    centre = (allv.min(0) + allv.max(0)) / 2

    part_pcs = np.stack([templates[p.template_key][3] * scale for p in parts]).astype(np.float32)
    part_poses = np.zeros((len(parts), 7), dtype=np.float32)
    for i, m in enumerate(poses_m):
        part_poses[i, :3] = (m[:3, 3] - centre) * scale
        part_poses[i, 3:] = _matrix_to_quat_wxyz(m[:3, :3])
    meshes = []
    for p in parts:
        canon = templates[p.template_key][2]
        meshes.append((np.asarray(canon.vertices * scale, dtype=np.float32), np.asarray(canon.faces, dtype=np.int32)))
    labels = [p.label for p in parts]
    return ShapeRecord(
        shape_id=shape_id,
        category=raw.category,
        part_pcs=part_pcs,
        part_poses=part_poses,
        geo_part_ids=compute_geo_part_ids(labels, extents * scale),
        contact_points=compute_contact_points(part_pcs, part_poses),
        meshes=meshes,
        labels=labels,
        sym=np.stack([templates[p.template_key][4] for p in parts]),
    )


def validate_record(rec: ShapeRecord, where: str) -> None:
    """Raise ValueError with a one-line reason when a record breaks the format."""
    P = rec.part_pcs.shape[0] if rec.part_pcs.ndim == 3 else -1
    if P < 1 or P > MAX_PARTS:
        raise ValueError(f"{where}: shape {rec.shape_id} has {max(P, 0)} parts; supported is 1..{MAX_PARTS}")
    checks = [
        (rec.part_pcs.shape[1:] == (rec.part_pcs.shape[1], 3), "part_pcs must be [P, N, 3]"),
        (rec.part_poses.shape == (P, 7), f"part_poses must be [{P}, 7], got {list(rec.part_poses.shape)}"),
        (rec.geo_part_ids.shape == (P,), f"geo_part_ids must be [{P}], got {list(rec.geo_part_ids.shape)}"),
        (rec.contact_points.shape == (P, P, 4), f"contact_points must be [{P}, {P}, 4], got {list(rec.contact_points.shape)}"),
        (rec.sym is None or rec.sym.shape == (P, 3), f"sym must be [{P}, 3], got {None if rec.sym is None else list(rec.sym.shape)}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ValueError(f"{where}: shape {rec.shape_id}: {msg}")
    for name in ("part_pcs", "part_poses", "contact_points"):
        if not np.all(np.isfinite(getattr(rec, name))):
            raise ValueError(f"{where}: shape {rec.shape_id}: {name} contains NaN or Inf")
    qn = np.linalg.norm(rec.part_poses[:, 3:], axis=1)
    if np.any(np.abs(qn - 1) > 1e-3):
        raise ValueError(f"{where}: shape {rec.shape_id}: part_poses quaternions are not unit length")
    if rec.meshes is not None:
        _validate_meshes(rec.meshes, P, f"{where}: shape {rec.shape_id}")


def _validate_meshes(meshes, P: int, where: str) -> None:
    """Each part's mesh: vertices (V, 3) finite, faces (F, 3) whole numbers indexing them (one per part)."""
    if len(meshes) != P:
        raise ValueError(f"{where}: {len(meshes)} part meshes for {P} parts")
    for i, (v, f) in enumerate(meshes):
        v, f = np.asarray(v), np.asarray(f)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"{where}: mesh of part {i}: vertices must be [V, 3], got {list(v.shape)}")
        if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
            raise ValueError(f"{where}: mesh of part {i}: faces must be [F, 3] whole numbers, got {list(f.shape)} {f.dtype}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{where}: mesh of part {i}: vertices contain NaN or Inf")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"{where}: mesh of part {i}: a face names vertex {int(f.max())}, but there are {len(v)}")
