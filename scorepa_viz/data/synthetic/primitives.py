"""Geometry for the furniture generator: rigid transforms and template meshes (trimesh primitives,
solids and shells of revolution, swept tubes), plus two random helpers.

Conventions: +y is up, +z is the front, units are roughly metres; round primitives are built along +y.
Names keep their leading underscore: they are internal to the generator package.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import trimesh

_X, _Y, _Z = np.eye(3)


# --------------------------------------------------------------------------- transforms


def _translate(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def _rotate(angle: float, axis: Sequence[float]) -> np.ndarray:
    return trimesh.transformations.rotation_matrix(float(angle), np.asarray(axis, float))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _align_y(direction) -> np.ndarray:
    """Minimal rotation taking +y onto ``direction``."""
    d = _unit(direction)
    c = d[1]
    if c < -1 + 1e-9:
        return _rotate(np.pi, _X)
    v = np.cross(_Y, d)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + k + k @ k / (1 + c)
    return m


def _between(p0, p1) -> np.ndarray:
    """Place a y-axis template (centred, length |p1 - p0|) on the segment p0 -> p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return _translate(*(p0 + p1) / 2) @ _align_y(p1 - p0)


def _dist(p0, p1) -> float:
    return float(np.linalg.norm(np.asarray(p1, float) - np.asarray(p0, float)))


def _around(n: int, phase: float = 0.0) -> list[np.ndarray]:
    """Rotations about +y for n copies spread evenly around a circle."""
    return [_rotate(phase + 2 * np.pi * k / n, _Y) for k in range(n)]


def _lerp(a, b, s):
    return np.asarray(a, float) + (np.asarray(b, float) - np.asarray(a, float)) * s


def _axis_at(axis, y: float) -> np.ndarray:
    """Point on a (top, bottom) leg axis at height y."""
    top, bottom = (np.asarray(p, float) for p in axis)
    return _lerp(bottom, top, (y - bottom[1]) / (top[1] - bottom[1]))


# --------------------------------------------------------------------------- templates

_Z_TO_Y = _rotate(-np.pi / 2, _X)  # trimesh builds round primitives along +z; we want +y


def _box(w: float, h: float, d: float) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(w, h, d))


def _cylinder(radius: float, height: float, sections: int = 16) -> trimesh.Trimesh:
    """Cylinder along +y, centred at the origin."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=sections, transform=_Z_TO_Y)


def _sphere(radius: float) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=1, radius=radius)


def _torus(major: float, minor: float) -> trimesh.Trimesh:
    """Ring lying in the xz plane."""
    return trimesh.creation.torus(major, minor, major_sections=24, minor_sections=8, transform=_Z_TO_Y)


def _oriented(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _revolved(profile, sections: int = 20) -> trimesh.Trimesh:
    """Solid of revolution about +y from a (radius, y) profile that is closed or ends on the axis."""
    return _oriented(trimesh.creation.revolve(np.asarray(profile, float), sections=sections, transform=_Z_TO_Y))


def _shell(curve, wall: float, sections: int = 16) -> trimesh.Trimesh:
    """Thin surface of revolution (lamp shade, bowl): ``curve`` is the outer (radius, y) polyline."""
    curve = np.asarray(curve, float)
    tangent = np.gradient(curve, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # The outward side depends on the curve direction; pick the normal pointing away from the axis.
    if normal[:, 0].mean() < 0:
        normal = -normal
    inner = curve - wall * normal
    inner[:, 0] = np.maximum(inner[:, 0], 1e-3)
    profile = np.vstack([curve, inner[::-1], curve[:1]])
    return _revolved(profile, sections)


def _frustum(r_bottom: float, r_top: float, height: float, sections: int = 16) -> trimesh.Trimesh:
    """Solid truncated cone along +y, centred at the origin."""
    h = height / 2
    return _revolved([(0, -h), (r_bottom, -h), (r_top, h), (0, h)], sections)


def _smooth_corners(corners, radius: float, steps: int = 4) -> np.ndarray:
    """Round each interior corner of a polyline with a quadratic Bezier (bent-tube look)."""
    pts = [np.asarray(c, float) for c in corners]
    out = [pts[0]]
    for prev, cur, nxt in zip(pts[:-2], pts[1:-1], pts[2:]):
        d = min(radius, 0.45 * _dist(prev, cur), 0.45 * _dist(cur, nxt))
        a = cur + _unit(prev - cur) * d
        c = cur + _unit(nxt - cur) * d
        for s in np.linspace(0, 1, steps + 1):
            out.append((1 - s) ** 2 * a + 2 * (1 - s) * s * cur + s**2 * c)
    out.append(pts[-1])
    return np.array(out)


def _tube(path, radius: float, sections: int = 10, up=None, aspect: float = 1.0) -> trimesh.Trimesh:
    """Capped tube swept along a polyline.

    Without ``up`` the cross-section frame is parallel-transported; with ``up`` it is kept facing
    ``up`` (used for flat rails), and ``aspect`` stretches the section along ``up``.
    """
    path = np.asarray(path, float)
    seg = np.diff(path, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    tangents = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)

    # Parallel transport: each ring's normal is the previous one projected onto the new ring plane.
    n = _X if abs(tangents[0][0]) < 0.9 else _Y
    normals = []
    for t in tangents:
        ref = n if up is None else np.asarray(up, float)
        n = _unit(ref - t * (ref @ t))
        normals.append(n)
    normals = np.array(normals)
    binormals = np.cross(tangents, normals)

    theta = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = (
        path[:, None, :]
        + radius * aspect * np.cos(theta)[None, :, None] * normals[:, None, :]
        + radius * np.sin(theta)[None, :, None] * binormals[:, None, :]
    )
    m, s = len(path), sections
    verts = np.vstack([rings.reshape(-1, 3), path[0], path[-1]])
    faces = []
    for i in range(m - 1):
        for j in range(s):
            a, b = i * s + j, i * s + (j + 1) % s
            faces += [(a, b + s, a + s), (a, b, b + s)]
    start, end = m * s, m * s + 1
    for j in range(s):
        faces.append((start, (j + 1) % s, j))
        faces.append((end, (m - 1) * s + j, (m - 1) * s + (j + 1) % s))
    return _oriented(trimesh.Trimesh(verts, np.array(faces)))


def _pick(rng: np.random.Generator, options: Sequence):
    return options[int(rng.integers(len(options)))]


def _chance(rng: np.random.Generator, p: float) -> bool:
    return bool(rng.random() < p)


def _slab(surface, offset) -> trimesh.Trimesh:
    """Closed solid between a grid surface (N, M, 3) and the same grid moved by ``offset`` (N, M, 3).

    Used for moulded parts (a chair shell): the grid is the visible face, the offset its thickness.
    """
    top = np.asarray(surface, float)
    N, M, _ = top.shape
    verts = np.vstack([top.reshape(-1, 3), (top + offset).reshape(-1, 3)])
    low = N * M  # index of a vertex's twin on the moved side

    def v(i, j):
        return i * M + j

    faces = []
    for i in range(N - 1):
        for j in range(M - 1):
            a, b, c, d = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
            faces += [(a, b, c), (a, c, d), (a + low, c + low, b + low), (a + low, d + low, c + low)]
    # The rim, as directed edges of the visible side; each gets a wall quad wound the other way.
    rim = ([(v(i, 0), v(i + 1, 0)) for i in range(N - 1)] + [(v(N - 1, j), v(N - 1, j + 1)) for j in range(M - 1)]
           + [(v(i + 1, M - 1), v(i, M - 1)) for i in range(N - 1)] + [(v(0, j + 1), v(0, j)) for j in range(M - 1)])
    for p, q in rim:
        faces += [(q, p, p + low), (q, p + low, q + low)]
    return _oriented(trimesh.Trimesh(verts, np.array(faces), process=False))
