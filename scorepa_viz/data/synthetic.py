"""Procedural PartNet-like furniture: chairs, tables and lamps built from trimesh primitives.

A shape is a list of parts. Repeated parts (legs, slats, spokes, ...) share ONE template mesh and
are placed with rigid transforms, so downstream code can treat them as instances of one part.

Conventions: +y is up, the floor is y = 0, +z is the front, units are roughly metres.
Attached parts overlap by a few millimetres (``_EMBED``) so that contacts are never gaps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import trimesh

CATEGORIES = ("chair", "table", "lamp")

MIN_PARTS, MAX_PARTS = 2, 20
_EMBED = 0.003  # how far an attached part reaches into its support
_X, _Y, _Z = np.eye(3)
# Corner signs (x, z) in a fixed order: front-right, front-left, back-left, back-right.
_CORNERS = ((1, 1), (-1, 1), (-1, -1), (1, -1))


@dataclass(frozen=True)
class RawPart:
    template: trimesh.Trimesh  # geometry in the template's own frame; copies share the SAME object
    transform: np.ndarray  # (4, 4) rigid transform, template frame -> assembled shape frame
    label: str  # semantic label, e.g. "leg", "seat", "back_slat", "shade"
    template_key: int  # equal for copies of the same template within one shape


@dataclass(frozen=True)
class RawShape:
    category: str
    family: str
    parts: list[RawPart]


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


# --------------------------------------------------------------------------- assembly


class _Builder:
    """Collects parts; copies of one template object automatically share a template key.

    soft: edge rounding of box parts, as a fraction of each box's smallest half extent (0: sharp
    edges); every copy of a template gets the same rounded template, so copies stay equivalent.
    """

    def __init__(self, category: str, family: str, soft: float = 0.0):
        self.category, self.family = category, family
        self.soft = soft
        self._parts: list[tuple[trimesh.Trimesh, np.ndarray, str]] = []
        self._keys: dict[int, int] = {}
        self._rounded: dict[int, trimesh.Trimesh] = {}

    def add(self, template: trimesh.Trimesh, transform: np.ndarray, label: str) -> None:
        if self.soft > 0 and _is_box(template):
            if id(template) not in self._rounded:
                ext = np.ptp(template.vertices, axis=0)
                self._rounded[id(template)] = _rounded_box(ext, self.soft * ext.min() / 2)
            template = self._rounded[id(template)]
        self._keys.setdefault(id(template), len(self._keys))
        self._parts.append((template, np.asarray(transform, float), label))

    def add_copies(self, template, transforms, label: str) -> None:
        for t in transforms:
            self.add(template, t, label)

    @property
    def count(self) -> int:
        return len(self._parts)

    def finish(self) -> RawShape:
        n = len(self._parts)
        assert MIN_PARTS <= n <= MAX_PARTS, f"{self.family}: {n} parts"
        # Drop the shape onto the floor: splayed legs and caster wheels make the lowest point hard
        # to know in advance.
        min_y = min((tpl.vertices @ t[:3, :3].T + t[:3, 3])[:, 1].min() for tpl, t, _ in self._parts)
        lift = _translate(0, -min_y, 0)
        parts = [RawPart(tpl, lift @ t, label, self._keys[id(tpl)]) for tpl, t, label in self._parts]
        return RawShape(self.category, self.family, parts)


# --------------------------------------------------------------------------- shared furniture bits


def _turned(half: float, length: float, sections: int = 16) -> trimesh.Trimesh:
    """A lathe-turned leg along +y: a square-ish top block, beads and a taper to the foot."""
    s = np.linspace(0.0, 1.0, 25)  # 0 at the foot, 1 at the top
    radius = half * (0.62 + 0.3 * s + 0.16 * np.abs(np.sin(4.5 * np.pi * s)) * (s < 0.8))
    radius[s >= 0.8] = half
    ys = (s - 0.5) * length
    profile = [(0.0, ys[0])] + list(zip(radius, ys)) + [(0.0, ys[-1])]
    return _revolved(profile, sections)


def _leg_template(style: str, half: float, length: float) -> trimesh.Trimesh:
    if style == "box":
        return _box(2 * half, length, 2 * half)
    if style == "taper":
        return _frustum(half * 0.6, half, length)
    if style == "turned":
        return _turned(half, length)
    return _cylinder(half, length)


def _rounded_box(extents: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A box with rounded edges and corners: the hull of a small sphere in each inset corner."""
    ball = trimesh.creation.icosphere(subdivisions=1, radius=radius).vertices
    inner = np.maximum(np.asarray(extents, float) / 2 - radius, 1e-6)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * inner
    return trimesh.convex.convex_hull((corners[:, None, :] + ball[None]).reshape(-1, 3))


def _is_box(mesh: trimesh.Trimesh) -> bool:
    return len(mesh.vertices) == 8 and len(mesh.faces) == 12


def _corner_legs(b: _Builder, style, half, x0, z0, top_y, splay=0.0):
    """Four legs from the corners (+-x0, top_y, +-z0) to the floor, optionally splayed outwards.

    Returns the leg axes as (top, bottom) pairs in ``_CORNERS`` order.
    """
    out = top_y * np.tan(splay)
    top_y = top_y + half * np.sin(splay) * 1.5  # tilted tops must still reach into the support
    axes = [((sx * x0, top_y, sz * z0), (sx * (x0 + out), 0.0, sz * (z0 + out))) for sx, sz in _CORNERS]
    tpl = _leg_template(style, half, _dist(*axes[0]))
    b.add_copies(tpl, [_between(bot, top) for top, bot in axes], "leg")
    return axes


def _stretchers(b: _Builder, axes, y: float, radius: float, style: str, label="stretcher"):
    """Rods between four leg axes at height y: a full ring ("box") or an H."""
    p = [_axis_at(a, y) for a in axes]  # front-right, front-left, back-left, back-right
    sides = [(p[1], p[2]), (p[0], p[3])]
    side_tpl = _cylinder(radius, _dist(*sides[0]), 12)
    b.add_copies(side_tpl, [_between(*s) for s in sides], label)
    if style == "box":
        ends = [(p[0], p[1]), (p[3], p[2])]
        tpl = _cylinder(radius, _dist(*ends[0]), 12)
        b.add_copies(tpl, [_between(*e) for e in ends], label)
    else:
        left, right = _lerp(p[1], p[2], 0.5), _lerp(p[0], p[3], 0.5)
        b.add(_cylinder(radius * 0.9, _dist(left, right), 12), _between(left, right), label)


def _rails_between(b: _Builder, tpl, frame, ys, label: str):
    """Copies of a horizontal member centred on the frame's y axis at local heights ys."""
    b.add_copies(tpl, [frame @ _translate(0, y, 0) for y in ys], label)


# --------------------------------------------------------------------------- chairs


@dataclass
class _Seat:
    width: float
    depth: float
    thick: float
    top: float  # y of the seat's upper face

    @property
    def bottom(self) -> float:
        return self.top - self.thick


def _seat(b: _Builder, rng, height=(0.40, 0.50), thick=(0.025, 0.06)) -> _Seat:
    s = _Seat(rng.uniform(0.40, 0.54), rng.uniform(0.38, 0.50), rng.uniform(*thick), rng.uniform(*height))
    b.add(_box(s.width, s.thick, s.depth), _translate(0, s.top - s.thick / 2, 0), "seat")
    return s


def _chair_legs(b: _Builder, rng, seat: _Seat, styles=("box", "round", "taper", "turned"), splay_p=0.35):
    style = _pick(rng, styles)
    half = rng.uniform(0.012, 0.024)
    inset = rng.uniform(0.0, 0.035)
    splay = rng.uniform(0.03, 0.12) if _chance(rng, splay_p) else 0.0
    x0, z0 = seat.width / 2 - inset - half, seat.depth / 2 - inset - half
    axes = _corner_legs(b, style, half, x0, z0, seat.bottom + _EMBED, splay)
    return axes, x0, z0, half


def _maybe_chair_stretchers(b: _Builder, rng, axes, half, p=0.4):
    if _chance(rng, p):
        y = axes[0][0][1] * rng.uniform(0.15, 0.4)
        _stretchers(b, axes, y, half * rng.uniform(0.45, 0.7), _pick(rng, ("box", "H")))


def _chair_back(b: _Builder, rng, seat: _Seat, style: str, post_x: float, z_back: float,
                post_half: float, height: float, tilt: float, full_width=False, budget=MAX_PARTS):
    """Chair back in a frame pivoting at the seat's rear top edge and leaning back by ``tilt``.

    ``budget`` caps how many parts the back may add (slat and spindle counts shrink to fit).
    """
    frame = _translate(0, seat.top, z_back) @ _rotate(-tilt, _X)

    if style == "panel":
        width = seat.width if full_width else seat.width * rng.uniform(0.8, 1.0)
        th = rng.uniform(0.015, 0.045)
        bottom = -(_EMBED + th * np.sin(tilt))  # the front edge must still reach into the seat
        b.add(_box(width, height - bottom, th), frame @ _translate(0, (height + bottom) / 2, 0), "back")
        return

    # Every other style hangs between two posts buried in the seat.
    post_bottom = -seat.thick * 0.6
    post_top = height + (rng.uniform(0.0, 0.05) if _chance(rng, 0.4) else 0.0)
    depth = 2 * post_half * rng.uniform(1.0, 1.4)
    length = post_top - post_bottom
    post = _box(2 * post_half, length, depth) if _chance(rng, 0.6) else _cylinder(post_half, length)
    b.add_copies(post, [frame @ _translate(sx * post_x, post_bottom + length / 2, 0) for sx in (-1, 1)], "back_post")
    span = 2 * post_x  # rails end at the post axes, i.e. buried half a post deep

    if style == "posts_panel":
        low = height * rng.uniform(0.2, 0.5)
        top = height - rng.uniform(0.0, 0.04)
        panel = _box(span, top - low, depth * rng.uniform(0.4, 0.8))
        b.add(panel, frame @ _translate(0, (top + low) / 2, 0), "back")
        return

    rail_h = rng.uniform(0.04, 0.1)
    rail_t = depth * rng.uniform(0.5, 0.8)
    rail_top = height - rng.uniform(0.0, 0.02)
    _rails_between(b, _box(span, rail_h, rail_t), frame, [rail_top - rail_h / 2], "back_rail")

    if style == "slats_h":
        low, high = height * rng.uniform(0.1, 0.3), rail_top - rail_h
        n = min(int(rng.integers(2, 6)), budget - 3, max(1, int((high - low) / 0.04)))
        step = (high - low) / n
        slat_h = min(0.06, 0.6 * step) * rng.uniform(0.5, 1.0)
        ys = low + step * (np.arange(n) + 0.5)
        _rails_between(b, _box(span, slat_h, rail_t * 0.8), frame, ys, "back_slat")
        return

    # Vertical slats or spindles between a bottom rail (or the seat) and the top rail.
    bottom_rail = _chance(rng, 0.5)
    budget -= 3 + bottom_rail
    if bottom_rail:
        low_h = rail_h * rng.uniform(0.5, 1.0)
        low_y = height * rng.uniform(0.05, 0.25)
        _rails_between(b, _box(span, low_h, rail_t), frame, [low_y + low_h / 2], "back_rail")
        y0 = low_y + low_h - _EMBED
    else:
        y0 = -(_EMBED + rail_t * np.sin(tilt))
    y1 = rail_top - rail_h + _EMBED
    if style == "spindles":
        n = min(int(rng.integers(3, 8)), budget)
        tpl, label = _cylinder(rng.uniform(0.005, 0.01), y1 - y0, 12), "spindle"
    else:
        n = min(int(rng.integers(2, 6)), budget)
        slat_w = min(rng.uniform(0.03, 0.09), 1.4 * post_x / n)
        tpl, label = _box(slat_w, y1 - y0, rail_t * 0.6), "back_slat"
    xs = np.linspace(-post_x, post_x, n + 2)[1:-1]
    b.add_copies(tpl, [frame @ _translate(x, (y0 + y1) / 2, 0) for x in xs], label)


def _legged_chair(b: _Builder, rng, back_styles, stretcher_p=0.4):
    seat = _seat(b, rng)
    axes, x0, z0, half = _chair_legs(b, rng, seat)
    _maybe_chair_stretchers(b, rng, axes, half, stretcher_p)
    tilt = rng.uniform(0.0, 0.22)
    height, budget = rng.uniform(0.35, 0.55), MAX_PARTS - b.count
    _chair_back(b, rng, seat, _pick(rng, back_styles), x0, -z0, half, height, tilt, budget=budget)
    return b.finish()


def _chair_four_leg(b, rng):
    return _legged_chair(b, rng, ("panel", "posts_panel"))


def _chair_slatted_back(b, rng):
    return _legged_chair(b, rng, ("slats_h", "slats_v"), stretcher_p=0.5)


def _chair_spindle_back(b, rng):
    if _chance(rng, 0.4):
        return _legged_chair(b, rng, ("spindles",))
    # Windsor chair: splayed turned legs, spindles on an arc under a bent crest rail.
    seat = _seat(b, rng, thick=(0.035, 0.06))
    axes, _, _, half = _chair_legs(b, rng, seat, styles=("round", "taper", "turned"), splay_p=0.8)
    _maybe_chair_stretchers(b, rng, axes, half, 0.6)
    n = int(rng.integers(4, 10))
    height, tilt = rng.uniform(0.35, 0.55), rng.uniform(0.05, 0.25)
    radius = rng.uniform(0.25, 0.9)
    spread = np.arcsin(min(0.95, seat.width * rng.uniform(0.3, 0.42) / radius))
    z_center = -seat.depth / 2 + rng.uniform(0.02, 0.05) + radius
    lean = np.array([0.0, height, -height * np.tan(tilt)])

    def arc(phi, y):
        return np.array([radius * np.sin(phi), y, z_center - radius * np.cos(phi)])

    spindle_r = rng.uniform(0.005, 0.01)
    bottoms = [arc(phi, seat.top - 2 * _EMBED) for phi in np.linspace(-spread, spread, n)]
    tpl = _cylinder(spindle_r, _dist(bottoms[0], bottoms[0] + lean), 12)
    b.add_copies(tpl, [_between(p, p + lean) for p in bottoms], "spindle")
    rail_path = [arc(phi, seat.top) + lean for phi in np.linspace(-spread * 1.15, spread * 1.15, 9)]
    rail = _tube(rail_path, rng.uniform(0.01, 0.016), 10, up=_Y, aspect=rng.uniform(1.0, 3.0))
    b.add(rail, np.eye(4), "crest_rail")
    return b.finish()


def _chair_armchair(b, rng):
    if _chance(rng, 0.35):
        return _club_chair(b, rng)
    seat = _seat(b, rng)
    axes, x0, z0, half = _chair_legs(b, rng, seat, splay_p=0.0)
    _maybe_chair_stretchers(b, rng, axes, half, 0.3)
    style = _pick(rng, ("panel", "posts_panel", "slats_h", "slats_v"))
    height, tilt = rng.uniform(0.38, 0.55), rng.uniform(0.0, 0.2)
    budget = MAX_PARTS - b.count - 4  # leave room for two arms and two arm supports
    _chair_back(b, rng, seat, style, x0, -z0, half, height, tilt, full_width=True, budget=budget)

    arm_w, arm_t = rng.uniform(0.035, 0.07), rng.uniform(0.02, 0.04)
    arm_x = x0 if style != "panel" else seat.width / 2 - arm_w / 2
    arm_y = seat.top + rng.uniform(0.18, min(0.26, height - 0.06))
    z_rear = -z0 - (arm_y - seat.top) * np.tan(tilt)  # where the leaning back is at arm height
    z_front = seat.depth / 2 + rng.uniform(-0.04, 0.03)
    arm = _box(arm_w, arm_t, z_front - z_rear)
    b.add_copies(arm, [_translate(sx * arm_x, arm_y, (z_front + z_rear) / 2) for sx in (-1, 1)], "arm")

    sup_half = rng.uniform(0.01, 0.02)
    y0, y1 = seat.top - 2 * _EMBED, arm_y - arm_t / 2 + _EMBED
    sup = _box(2 * sup_half, y1 - y0, 2 * sup_half) if _chance(rng, 0.5) else _cylinder(sup_half, y1 - y0, 12)
    z_sup = z_front - rng.uniform(0.02, 0.07) - sup_half
    b.add_copies(sup, [_translate(sx * arm_x, (y0 + y1) / 2, z_sup) for sx in (-1, 1)], "arm_support")
    return b.finish()


def _club_chair(b, rng):
    """Upholstered armchair: cushion between block arms, thick back, short feet."""
    leg_h = rng.uniform(0.04, 0.14)
    inner_w, depth = rng.uniform(0.45, 0.6), rng.uniform(0.6, 0.8)
    arm_w, arm_h = rng.uniform(0.08, 0.18), rng.uniform(0.5, 0.65)
    back_t, back_h = rng.uniform(0.1, 0.2), rng.uniform(0.7, 0.95)
    seat_h = rng.uniform(0.38, 0.46)
    total_w = inner_w + 2 * arm_w

    back_z = -depth / 2 + back_t / 2
    b.add(_box(total_w, back_h - leg_h, back_t), _translate(0, (back_h + leg_h) / 2, back_z), "back")
    arm = _box(arm_w, arm_h - leg_h, depth - back_t + _EMBED)
    arm_z = (depth / 2 + (-depth / 2 + back_t - _EMBED)) / 2
    arm_x = (inner_w + arm_w) / 2
    b.add_copies(arm, [_translate(sx * arm_x, (arm_h + leg_h) / 2, arm_z) for sx in (-1, 1)], "arm")
    cushion_d = depth - back_t + _EMBED + rng.uniform(-0.03, 0.0)
    b.add(_box(inner_w + 2 * _EMBED, seat_h - leg_h, cushion_d),
          _translate(0, (seat_h + leg_h) / 2, -depth / 2 + back_t - _EMBED + cushion_d / 2), "seat")

    half = rng.uniform(0.015, 0.03)
    inset = rng.uniform(0.01, 0.05)
    _corner_legs(b, _pick(rng, ("box", "round", "taper")), half,
                 total_w / 2 - inset - half, depth / 2 - inset - half, leg_h + _EMBED)
    return b.finish()


def _chair_swivel(b, rng):
    seat = _seat(b, rng, height=(0.42, 0.52), thick=(0.04, 0.08))
    n = int(rng.integers(4, 7))
    casters, hub, bar = _chance(rng, 0.75), _chance(rng, 0.6), _chance(rng, 0.5)
    arms = b.count + 3 + bar + hub + n * (1 + casters) + 4 <= MAX_PARTS and _chance(rng, 0.5)

    mech_w, mech_h = rng.uniform(0.12, 0.24), rng.uniform(0.025, 0.05)
    mech_y = seat.bottom - mech_h / 2 + _EMBED
    b.add(_box(mech_w, mech_h, mech_w * rng.uniform(0.8, 1.2)), _translate(0, mech_y, 0), "mechanism")

    # Star base; spokes droop slightly towards their tips like real office chairs.
    reach, droop = rng.uniform(0.26, 0.34), rng.uniform(0.0, 0.12)
    spoke_h, spoke_w = rng.uniform(0.025, 0.045), rng.uniform(0.03, 0.05)
    caster_r = rng.uniform(0.022, 0.035)
    if casters:
        x_c = reach * np.cos(droop) - caster_r * 0.6
        root_y = 2 * caster_r - _EMBED + x_c * np.tan(droop) + spoke_h / (2 * np.cos(droop))
    else:
        root_y = reach * np.sin(droop) + spoke_h / 2 * np.cos(droop)
    spoke = _box(reach, spoke_h, spoke_w)
    spins = _around(n, rng.uniform(0, np.pi))
    local = _translate(0, root_y, 0) @ _rotate(-droop, _Z) @ _translate(reach / 2, 0, 0)
    b.add_copies(spoke, [r @ local for r in spins], "spoke")
    if casters:
        wheel = (trimesh.creation.cylinder(caster_r, rng.uniform(0.015, 0.025), sections=16)
                 if _chance(rng, 0.6) else _sphere(caster_r))
        b.add_copies(wheel, [r @ _translate(x_c, caster_r, 0) for r in spins], "caster")
    col_r = rng.uniform(0.015, 0.028)
    if hub:
        hub_h = spoke_h * rng.uniform(1.2, 1.8)
        b.add(_cylinder(col_r * rng.uniform(1.7, 2.5), hub_h), _translate(0, root_y, 0), "hub")
    col_top = mech_y - mech_h / 2 + _EMBED
    b.add(_cylinder(col_r, col_top - root_y), _translate(0, (col_top + root_y) / 2, 0), "column")

    height, tilt = rng.uniform(0.35, 0.6), rng.uniform(0.0, 0.25)
    back_t = rng.uniform(0.03, 0.07)
    if bar:
        # Bent support bar from under the seat up behind the backrest.
        r = rng.uniform(0.01, 0.018)
        z_rear = -seat.depth / 2 - r - rng.uniform(0.01, 0.04)
        knee = np.array([0, mech_y, z_rear])
        rise = rng.uniform(0.35, 0.6) * height + seat.top - mech_y
        top = knee + rise * np.array([0, np.cos(tilt), -np.sin(tilt)])
        path = _smooth_corners([(0, mech_y, -mech_w * 0.3), knee, top], 0.05)
        b.add(_tube(path, r, 10), np.eye(4), "back_support")
        frame = _translate(*knee) @ _rotate(-tilt, _X)
        low = (seat.top - mech_y) / np.cos(tilt) + rng.uniform(0.02, 0.08)
        width = seat.width * rng.uniform(0.8, 1.0)
        b.add(_box(width, height, back_t), frame @ _translate(0, low + height / 2, r + back_t / 2 - _EMBED), "back")
    else:
        _chair_back(b, rng, seat, "panel", 0, -seat.depth / 2 + back_t / 2, 0, height, tilt)

    if arms:
        post_w, post_d = rng.uniform(0.02, 0.035), rng.uniform(0.03, 0.05)
        arm_y = seat.top + rng.uniform(0.18, 0.26)
        y0 = seat.bottom + seat.thick * 0.2
        x = seat.width / 2 + post_w / 2 - _EMBED
        z = rng.uniform(-0.06, 0.04)
        post = _box(post_w, arm_y - y0, post_d)
        b.add_copies(post, [_translate(sx * x, (arm_y + y0) / 2, z) for sx in (-1, 1)], "arm_support")
        pad_t = rng.uniform(0.02, 0.035)
        pad = _box(rng.uniform(0.05, 0.08), pad_t, rng.uniform(0.2, 0.28))
        b.add_copies(pad, [_translate(sx * x, arm_y + pad_t / 2 - _EMBED, z) for sx in (-1, 1)], "arm")
    return b.finish()


def _tube_back(b: _Builder, rng, post_foot, post_top, x: float):
    """Backrest spanning two tube posts at +-x; post_foot -> post_top gives their axis in the yz plane."""
    length = _dist(post_foot, post_top)
    frame = _translate(0, *post_foot[1:]) @ _align_y(np.subtract(post_top, post_foot))
    if _chance(rng, 0.6):
        h = length * rng.uniform(0.35, 0.6)
        y = length - h / 2 - rng.uniform(0.0, 0.03)
        b.add(_box(2 * x, h, rng.uniform(0.012, 0.03)), frame @ _translate(0, y, 0), "back")
    else:
        n = int(rng.integers(2, 4))
        h = rng.uniform(0.04, 0.08)
        ys = length - h / 2 - np.arange(n) * h * rng.uniform(1.4, 2.0) - rng.uniform(0.0, 0.03)
        b.add_copies(_box(2 * x, h, 0.015), [frame @ _translate(0, y, 0) for y in ys], "back_slat")


def _chair_sled(b, rng):
    """Two bent-tube side frames (runner, front leg, seat rail, back post) under a seat."""
    seat = _seat(b, rng, height=(0.42, 0.48), thick=(0.015, 0.05))
    r = rng.uniform(0.009, 0.014)
    x = seat.width / 2 - rng.uniform(0.0, 0.04) - r
    rail_y = seat.bottom - r + _EMBED
    z_post = -seat.depth / 2 + rng.uniform(0.01, 0.04)
    height, tilt = rng.uniform(0.35, 0.5), rng.uniform(0.05, 0.25)
    post_top = (0, seat.top + height, z_post - height * np.tan(tilt))
    post_foot = (0, rail_y, z_post)
    z_rear_floor = z_post - rng.uniform(0.0, 0.08)
    z_front_top = seat.depth / 2 - rng.uniform(0.02, 0.08)
    z_front_floor = z_front_top + rng.uniform(-0.02, 0.06)
    corners = [post_top, post_foot, (0, r, z_rear_floor), (0, r, z_front_floor),
               (0, rail_y, z_front_top), (0, rail_y, z_post)]
    frame = _tube(_smooth_corners(corners, rng.uniform(0.03, 0.07)), r, 10)
    b.add_copies(frame, [_translate(sx * x, 0, 0) for sx in (-1, 1)], "frame")
    _tube_back(b, rng, post_foot, post_top, x)
    if _chance(rng, 0.5):
        z = _pick(rng, (z_rear_floor + 0.02, z_front_floor - 0.02))  # along a floor runner
        b.add(_cylinder(r * 0.8, 2 * x, 12), _between((-x, r, z), (x, r, z)), "stretcher")
    return b.finish()


def _chair_cantilever(b, rng):
    """One bent tube: back posts, seat rails, front bend and a floor runner joined at the back."""
    seat = _seat(b, rng, height=(0.42, 0.48), thick=(0.015, 0.05))
    r = rng.uniform(0.009, 0.014)
    x = seat.width / 2 - rng.uniform(0.0, 0.03) - r
    rail_y = seat.bottom - r + _EMBED
    z_post = -seat.depth / 2 + rng.uniform(0.01, 0.04)
    height, tilt = rng.uniform(0.35, 0.5), rng.uniform(0.05, 0.25)
    z_top = z_post - height * np.tan(tilt)
    z_front = seat.depth / 2 - rng.uniform(0.0, 0.05)
    z_foot = z_front + rng.uniform(-0.03, 0.06)
    z_runner = -seat.depth / 2 + rng.uniform(-0.05, 0.08)
    half_path = [(seat.top + height, z_top), (rail_y, z_post), (rail_y, z_front), (r, z_foot), (r, z_runner)]
    left = [(-x, y, z) for y, z in half_path]
    right = [(x, y, z) for y, z in half_path[::-1]]
    tube = _tube(_smooth_corners(left + right, rng.uniform(0.04, 0.08), 2), r, 10)
    b.add(tube, np.eye(4), "frame")
    _tube_back(b, rng, (0, rail_y, z_post), (0, seat.top + height, z_top), x)
    return b.finish()


def _chair_stool(b, rng):
    height = rng.uniform(0.45, 0.8)
    thick = rng.uniform(0.03, 0.06)
    round_seat = _chance(rng, 0.65)
    if round_seat:
        size = rng.uniform(0.15, 0.21)
        seat = _cylinder(size, thick, 24) if _chance(rng, 0.6) else _frustum(size * 0.92, size, thick, 24)
        n = int(rng.integers(3, 5))
    else:
        size = rng.uniform(0.15, 0.2)  # half side
        seat, n = _box(2 * size, thick, 2 * size), 4
    b.add(seat, _translate(0, height - thick / 2, 0), "seat")

    style = _pick(rng, ("round", "taper", "box", "turned"))
    half = rng.uniform(0.012, 0.022)
    splay = rng.uniform(0.0, 0.18)
    top_y = height - thick + _EMBED + half * np.sin(splay) * 1.5
    r_top = size * (rng.uniform(0.55, 0.8) if round_seat else rng.uniform(0.7, 0.95) * np.sqrt(2))
    r_bot = r_top + top_y * np.tan(splay)
    phase = np.pi / 4 if not round_seat else rng.uniform(0, np.pi)
    spins = _around(n, phase)
    top, bottom = np.array([r_top, top_y, 0]), np.array([r_bot, 0, 0])
    # Build one leg on +x and spin copies about y, so box legs keep a face pointing outwards.
    leg = _between(bottom, top)
    b.add_copies(_leg_template(style, half, _dist(top, bottom)), [s @ leg for s in spins], "leg")

    foot = _pick(rng, ("none", "ring", "rungs"))
    if foot != "none":
        y = top_y * rng.uniform(0.2, 0.4)
        radial = _lerp(bottom, top, y / top_y)[0]
        rod_r = half * rng.uniform(0.5, 0.8)
        if foot == "ring":
            b.add(_torus(radial, rod_r), _translate(0, y, 0), "footrest")
        else:
            a = np.array([radial, y, 0])
            c = (_rotate(2 * np.pi / n, _Y) @ np.append(a, 1))[:3]  # next leg, before spinning
            tpl = _cylinder(rod_r, _dist(a, c), 12)
            b.add_copies(tpl, [s @ _between(a, c) for s in spins], "stretcher")
    return b.finish()


# --------------------------------------------------------------------------- tables


@dataclass
class _Top:
    width: float  # x extent (the long diameter of round and oval tops)
    depth: float
    thick: float
    height: float  # y of the upper face
    round: bool

    @property
    def bottom(self) -> float:
        return self.height - self.thick


def _table_top(b: _Builder, rng, round_p=0.3, height=(0.45, 0.78), width=(0.7, 1.6)) -> _Top:
    thick, h = rng.uniform(0.02, 0.06), rng.uniform(*height)
    if _chance(rng, round_p):
        d = rng.uniform(0.6, 1.2)
        stretch = rng.uniform(1.2, 1.6) if _chance(rng, 0.4) else 1.0  # oval tops
        top = _Top(d * stretch, d, thick, h, True)
        mesh = _cylinder(d / 2, thick, 32)
        mesh.apply_scale((stretch, 1.0, 1.0))
    else:
        w = rng.uniform(*width)
        top = _Top(w, w * rng.uniform(0.45, 0.85), thick, h, False)
        mesh = _box(top.width, thick, top.depth)
    b.add(mesh, _translate(0, h - thick / 2, 0), "top")
    return top


def _table_legs(b: _Builder, rng, top: _Top, inset=(0.02, 0.1), splay_p=0.0, styles=("box", "round", "taper", "turned")):
    style = _pick(rng, styles)
    half = rng.uniform(0.015, 0.035)
    splay = rng.uniform(0.03, 0.1) if _chance(rng, splay_p) else 0.0
    if top.round:  # round or oval: legs on a smaller ellipse under the top
        f = rng.uniform(0.5, 0.72) / np.sqrt(2)
        x0, z0 = top.width / 2 * f, top.depth / 2 * f
    else:
        x0 = top.width / 2 - rng.uniform(*inset) - half
        z0 = top.depth / 2 - rng.uniform(*inset) - half
    axes = _corner_legs(b, style, half, x0, z0, top.bottom + _EMBED, splay)
    return axes, x0, z0, half


def _aprons(b: _Builder, rng, top: _Top, x0, z0, half, label="apron"):
    h, t = rng.uniform(0.05, 0.12), rng.uniform(0.015, 0.025)
    y = top.bottom - h / 2 + _EMBED
    xa, za = x0 + half - t / 2, z0 + half - t / 2  # nearly flush with the legs' outer faces
    long_ = _box(2 * x0, h, t)
    b.add_copies(long_, [_translate(0, y, sz * za) for sz in (-1, 1)], label)
    short = _box(t, h, 2 * z0)
    b.add_copies(short, [_translate(sx * xa, y, 0) for sx in (-1, 1)], label)


def _table_four_leg(b, rng):
    top = _table_top(b, rng, round_p=0.35)
    _table_legs(b, rng, top, splay_p=0.3)
    return b.finish()


def _table_apron(b, rng):
    top = _table_top(b, rng, round_p=0.0)
    axes, x0, z0, half = _table_legs(b, rng, top, inset=(0.0, 0.05), styles=("box", "box", "round", "taper", "turned"))
    _aprons(b, rng, top, x0, z0, half)
    if _chance(rng, 0.5):
        y = top.bottom * rng.uniform(0.12, 0.3)
        _stretchers(b, axes, y, half * rng.uniform(0.45, 0.7), _pick(rng, ("box", "H")))
    return b.finish()


def _table_shelf(b, rng):
    top = _table_top(b, rng, round_p=0.0, height=(0.4, 0.78))
    _, x0, z0, half = _table_legs(b, rng, top, inset=(0.0, 0.06), styles=("box", "round"))
    # Shelf boards reach the leg axes so each corner is buried in a leg.
    board = _box(2 * x0, rng.uniform(0.015, 0.03), 2 * z0)
    ys = [top.bottom * rng.uniform(0.1, 0.3)]
    if _chance(rng, 0.25):
        ys.append(ys[0] + top.bottom * rng.uniform(0.3, 0.45))
    b.add_copies(board, [_translate(0, y, 0) for y in ys], "shelf")
    if _chance(rng, 0.4):
        _aprons(b, rng, top, x0, z0, half)
    return b.finish()


def _table_pedestal(b, rng):
    top = _table_top(b, rng, round_p=0.75, width=(0.6, 1.0))
    col_r = rng.uniform(0.03, 0.07)
    base = _pick(rng, ("disc", "dome", "feet"))

    if base == "feet":
        n = int(rng.integers(3, 5))
        reach, foot_h = rng.uniform(0.22, 0.38), rng.uniform(0.03, 0.07)
        pads = _chance(rng, 0.4)
        pad_h = rng.uniform(0.008, 0.02) if pads else 0.0
        foot = _box(reach, foot_h, rng.uniform(0.04, 0.08))
        spins = _around(n, rng.uniform(0, np.pi))
        b.add_copies(foot, [s @ _translate(reach / 2, pad_h + foot_h / 2, 0) for s in spins], "foot")
        if pads:
            pad = _cylinder(rng.uniform(0.015, 0.03), pad_h + _EMBED, 12)
            b.add_copies(pad, [s @ _translate(reach - 0.03, (pad_h + _EMBED) / 2, 0) for s in spins], "foot_pad")
        col_bottom = pad_h + foot_h / 2
    elif base == "disc":
        br, bh = rng.uniform(0.18, 0.32), rng.uniform(0.02, 0.05)
        b.add(_cylinder(br, bh, 24), _translate(0, bh / 2, 0), "base")
        col_bottom = bh - _EMBED
    else:
        br, bh = rng.uniform(0.18, 0.32), rng.uniform(0.04, 0.1)
        b.add(_revolved([(0, 0), (br, 0), (br, bh * 0.2), (col_r * 1.5, bh), (0, bh)], 24), np.eye(4), "base")
        col_bottom = bh - _EMBED

    col_top = top.bottom + _EMBED
    if _chance(rng, 0.5):
        plate_h = rng.uniform(0.015, 0.03)
        plate_r = min(top.width, top.depth) / 2 * rng.uniform(0.3, 0.6)
        b.add(_cylinder(plate_r, plate_h, 24), _translate(0, top.bottom - plate_h / 2 + _EMBED, 0), "support")
        col_top -= plate_h - _EMBED

    length = col_top - col_bottom
    if _chance(rng, 0.5):
        column = _cylinder(col_r, length, 20)
    else:
        # Turned baluster: a bulge and a neck along the column.
        s = rng.uniform(1.3, 1.9)
        prof = [(0, 0), (col_r * s, 0), (col_r * s, 0.08 * length), (col_r * 0.8, 0.2 * length),
                (col_r * rng.uniform(1.1, 1.6), rng.uniform(0.35, 0.6) * length), (col_r * 0.75, 0.85 * length),
                (col_r * 1.1, length), (0, length)]
        column = _revolved([(rr, y - length / 2) for rr, y in prof], 20)
    b.add(column, _translate(0, (col_top + col_bottom) / 2, 0), "column")
    return b.finish()


def _table_trestle(b, rng):
    top = _table_top(b, rng, round_p=0.0, width=(1.0, 2.0), height=(0.65, 0.78))
    end_x = top.width / 2 - rng.uniform(0.08, 0.25)
    cleat_h = rng.uniform(0.03, 0.05)
    cleat_d = top.depth * rng.uniform(0.6, 0.9)
    end_w = rng.uniform(0.04, 0.08)

    def pair(tpl, y, label):
        b.add_copies(tpl, [_translate(sx * end_x, y, 0) for sx in (-1, 1)], label)

    cleat_y = top.bottom - cleat_h / 2 + _EMBED
    stretch_h = rng.uniform(0.05, 0.1)
    if _chance(rng, 0.55):
        foot_h = rng.uniform(0.04, 0.07)
        pair(_box(end_w * 1.4, foot_h, top.depth * rng.uniform(0.6, 0.9)), foot_h / 2, "trestle_foot")
        pair(_box(end_w * 1.3, cleat_h, cleat_d), cleat_y, "cleat")
        y0, y1 = foot_h - _EMBED, top.bottom - cleat_h + _EMBED
        pair(_box(end_w, y1 - y0, top.depth * rng.uniform(0.12, 0.4)), (y0 + y1) / 2, "trestle_leg")
        stretch_y = _lerp(y0, y1, rng.uniform(0.3, 0.6))
    else:
        # Crossed X legs; the stretcher runs through the crossing.
        has_cleat = _chance(rng, 0.6)
        y_top = top.bottom + _EMBED - (cleat_h if has_cleat else 0.0)
        z_top, z_bot = cleat_d / 2 * rng.uniform(0.6, 0.9), top.depth / 2 * rng.uniform(0.6, 0.95)
        half = rng.uniform(0.02, 0.035)
        a, c = np.array([0, 0, -z_bot]), np.array([0, y_top + half, z_top])
        leg = _leg_template(_pick(rng, ("box", "round")), half, _dist(a, c))
        flip = _rotate(np.pi, _Y)
        b.add_copies(leg, [_translate(sx * end_x, 0, 0) @ f @ _between(a, c)
                           for sx in (-1, 1) for f in (np.eye(4), flip)], "trestle_leg")
        if has_cleat:
            pair(_box(end_w * 1.3, cleat_h, cleat_d), cleat_y, "cleat")
        stretch_y = (y_top + half) * z_bot / (z_bot + z_top)
    b.add(_box(2 * end_x, stretch_h, rng.uniform(0.025, 0.05)), _translate(0, stretch_y, 0), "stretcher")
    return b.finish()


def _drawers(b: _Builder, rng, xs, y0: float, y1: float, z_face: float, width: float, n: int):
    """n stacked drawer fronts with handles on the face z = z_face of each drawer column at xs."""
    gap = 0.008
    fh = (y1 - y0) / n - gap
    ft = rng.uniform(0.012, 0.02)
    front = _box(width - 2 * gap, fh, ft)
    if _chance(rng, 0.5):
        handle, depth = trimesh.creation.cylinder(rng.uniform(0.008, 0.014), 0.025, sections=12), 0.025
    else:
        handle, depth = _box(width * rng.uniform(0.25, 0.45), 0.012, 0.02), 0.02
    lift = fh * rng.uniform(0.0, 0.25)  # handles sit at or a little above the drawer's middle
    ys = y0 + gap / 2 + fh / 2 + np.arange(n) * (fh + gap)
    for x in xs:
        b.add_copies(front, [_translate(x, y, z_face + ft / 2 - _EMBED) for y in ys], "drawer_front")
        hz = z_face + ft - 2 * _EMBED + depth / 2
        b.add_copies(handle, [_translate(x, y + lift, hz) for y in ys], "handle")


def _table_desk(b, rng):
    top = _table_top(b, rng, round_p=0.0, width=(1.0, 1.6), height=(0.7, 0.78))
    z_front = top.depth / 2 - rng.uniform(0.0, 0.04)
    z_back = -top.depth / 2 + rng.uniform(0.0, 0.04)
    depth = z_front - z_back
    z_mid = (z_front + z_back) / 2
    y_top = top.bottom + _EMBED  # supports reach just into the top
    side = _pick(rng, (-1, 1))
    style = _pick(rng, ("panels", "pedestal", "double"))
    cab_w = rng.uniform(0.32, 0.45)
    pt = rng.uniform(0.02, 0.04)
    x_panel = top.width / 2 - pt / 2 - rng.uniform(0.0, 0.03)
    x_cab = top.width / 2 - cab_w / 2 - rng.uniform(0.0, 0.03)

    if style == "double":
        cabinet = _box(cab_w, y_top, depth)
        b.add_copies(cabinet, [_translate(sx * x_cab, y_top / 2, z_mid) for sx in (-1, 1)], "cabinet")
        _drawers(b, rng, (-x_cab, x_cab), 0.02, y_top - 0.02, z_front, cab_w, int(rng.integers(2, 5)))
        knee_half = x_cab - cab_w / 2
    elif style == "pedestal":
        b.add(_box(cab_w, y_top, depth), _translate(side * x_cab, y_top / 2, z_mid), "cabinet")
        _drawers(b, rng, (side * x_cab,), 0.02, y_top - 0.02, z_front, cab_w, int(rng.integers(2, 5)))
        if _chance(rng, 0.5):
            b.add(_box(pt, y_top, depth), _translate(-side * x_panel, y_top / 2, z_mid), "side_panel")
        else:
            half = rng.uniform(0.015, 0.03)
            lx = -side * (top.width / 2 - 0.03 - half)
            leg = _box(2 * half, y_top, 2 * half)
            b.add_copies(leg, [_translate(lx, y_top / 2, z_mid + sz * (depth / 2 - half)) for sz in (-1, 1)], "leg")
        knee_half = x_cab - cab_w / 2
    else:
        panel = _box(pt, y_top, depth)
        b.add_copies(panel, [_translate(sx * x_panel, y_top / 2, z_mid) for sx in (-1, 1)], "side_panel")
        # Drawer box hung under the top against one side panel.
        box_h = rng.uniform(0.12, 0.2)
        x = side * (x_panel - pt / 2 - cab_w / 2 + _EMBED)
        b.add(_box(cab_w, box_h, depth * 0.95), _translate(x, y_top - box_h / 2, z_mid), "drawer_box")
        _drawers(b, rng, (x,), y_top - box_h, y_top, z_mid + depth * 0.475, cab_w, int(rng.integers(1, 3)))
        knee_half = x_panel - pt / 2

    if _chance(rng, 0.5) and b.count < MAX_PARTS:
        h = rng.uniform(0.2, 0.4)
        b.add(_box(2 * knee_half + 2 * _EMBED, h, 0.015), _translate(0, y_top - h / 2, z_back + 0.03), "modesty_panel")
    return b.finish()


# --------------------------------------------------------------------------- lamps


def _socket_and_bulb(b: _Builder, rng, y: float) -> None:
    """Upright socket standing at height y with a bulb on top."""
    sr, sh = rng.uniform(0.014, 0.022), rng.uniform(0.03, 0.05)
    br = rng.uniform(0.025, 0.04)
    b.add(_cylinder(sr, sh, 16), _translate(0, y + sh / 2, 0), "socket")
    b.add(_sphere(br), _translate(0, y + sh + br - 2 * _EMBED, 0), "bulb")


def _shade_on_spider(b: _Builder, rng, socket_y, floor_y, size=(0.1, 0.18)):
    """Open frustum shade held by thin spider arms reaching from the socket to its wall.

    The shade's lower rim stays above ``floor_y`` so it never swallows the lamp base.
    """
    rb = rng.uniform(*size)
    style = _pick(rng, ("empire", "empire", "drum", "bell", "coolie"))
    rt = rb * {"drum": rng.uniform(0.9, 1.0), "coolie": rng.uniform(0.15, 0.3)}.get(style, rng.uniform(0.5, 1.0))
    h = rb * (rng.uniform(0.45, 0.7) if style == "coolie" else rng.uniform(0.8, 1.3))
    wall = rng.uniform(0.003, 0.006)
    y0 = max(socket_y - h * rng.uniform(0.05, 0.3), floor_y)
    u = np.linspace(0.0, 1.0, 9)
    # A bell flares at its rim; the other styles are straight-walled frustums.
    radii = rt + (rb - rt) * (1 - u) ** 2 if style == "bell" else rb + (rt - rb) * u
    b.add(_shell(np.stack([radii, h * u], 1), wall, 24), _translate(0, y0, 0), "shade")
    n = int(rng.integers(3, 5))
    arm_y = socket_y + 0.01
    wall_y = min(arm_y + rng.uniform(0.02, 0.08), y0 + h - 0.01)
    reach = float(np.interp(wall_y - y0, h * u, radii)) - wall / 2
    a, c = np.array([0, arm_y, 0]), np.array([reach, wall_y, 0])
    arm = _cylinder(rng.uniform(0.002, 0.003), _dist(a, c), 8)
    b.add_copies(arm, [s @ _between(a, c) for s in _around(n, rng.uniform(0, np.pi))], "shade_support")


@dataclass
class _HangingKit:
    """Templates shared by every hanging light of one lamp (socket, shade, bulb)."""

    socket: trimesh.Trimesh
    socket_h: float
    shade: trimesh.Trimesh
    shade_h: float
    shade_r: float
    bulb: trimesh.Trimesh
    bulb_r: float
    cord_r: float


def _hanging_kit(rng) -> _HangingKit:
    sr, sh = rng.uniform(0.016, 0.024), rng.uniform(0.04, 0.07)
    br = rng.uniform(0.025, 0.045)
    kind = _pick(rng, ("dome", "cone", "bell"))
    rb = rng.uniform(0.1, 0.25)
    h = rb * rng.uniform(0.5, 1.2)
    hole = sr * 0.85  # the shade's top rim grips the socket
    s = np.linspace(0, np.pi / 2, 6)
    if kind == "dome":
        curve = np.stack([hole + (rb - hole) * np.cos(s), h * np.sin(s)], 1)
    elif kind == "cone":
        curve = np.array([(rb, 0.0), (hole, h), (hole * 0.999, h + 0.005)])
    else:
        t = s / s[-1]
        curve = np.stack([hole + (rb - hole) * (1 - t) ** 2.2, h * t], 1)
    shade = _shell(curve, rng.uniform(0.003, 0.006))
    return _HangingKit(_cylinder(sr, sh, 16), sh, shade, h, rb, _sphere(br), br, rng.uniform(0.003, 0.005))


def _hang(b: _Builder, kit: _HangingKit, cord: trimesh.Trimesh, cord_len: float, x, top_y, z) -> None:
    """Cord from (x, top_y, z) down to a socket, with the shade around it and a bulb below."""
    b.add(cord, _translate(x, top_y - cord_len / 2, z), "cord")
    sock_top = top_y - cord_len + 2 * _EMBED
    b.add(kit.socket, _translate(x, sock_top - kit.socket_h / 2, z), "socket")
    b.add(kit.shade, _translate(x, sock_top - kit.socket_h * 0.35 - kit.shade_h, z), "shade")
    b.add(kit.bulb, _translate(x, sock_top - kit.socket_h - kit.bulb_r + 2 * _EMBED, z), "bulb")


def _lamp_table(b, rng):
    kind = _pick(rng, ("disc", "vase", "block"))
    if kind == "disc":
        r, h = rng.uniform(0.07, 0.13), rng.uniform(0.015, 0.04)
        b.add(_cylinder(r, h, 24), _translate(0, h / 2, 0), "base")
        stem_len = rng.uniform(0.25, 0.45)
    elif kind == "vase":
        r, h = rng.uniform(0.06, 0.12), rng.uniform(0.15, 0.3)
        neck, belly = r * rng.uniform(0.25, 0.45), rng.uniform(0.3, 0.6)
        prof = [(0, 0), (r * 0.6, 0), (r, h * belly), (r * 0.8, h * 0.8), (neck, h), (0, h)]
        b.add(_revolved(prof, 20), np.eye(4), "base")
        stem_len = rng.uniform(0.08, 0.18)
    else:
        w, h = rng.uniform(0.08, 0.16), rng.uniform(0.03, 0.2)
        b.add(_box(w, h, w), _translate(0, h / 2, 0), "base")
        stem_len = rng.uniform(0.2, 0.4)
    stem_r = rng.uniform(0.006, 0.014)
    y0, y1 = h - _EMBED, h + stem_len
    b.add(_cylinder(stem_r, y1 - y0 + _EMBED, 12), _translate(0, (y0 + y1 + _EMBED) / 2, 0), "stem")
    _socket_and_bulb(b, rng, y1)
    _shade_on_spider(b, rng, y1, h + 0.04)
    return b.finish()


def _lamp_floor(b, rng):
    pole_r = rng.uniform(0.01, 0.017)
    base = _pick(rng, ("disc", "stepped", "tripod"))
    if base == "disc":
        r, h = rng.uniform(0.13, 0.2), rng.uniform(0.02, 0.05)
        b.add(_cylinder(r, h, 24), _translate(0, h / 2, 0), "base")
        y0 = h - _EMBED
    elif base == "stepped":
        r, h = rng.uniform(0.13, 0.2), rng.uniform(0.04, 0.08)
        prof = [(0, 0), (r, 0), (r, h * 0.4), (r * 0.55, h * 0.5), (r * 0.45, h), (0, h)]
        b.add(_revolved(prof, 24), np.eye(4), "base")
        y0 = h - _EMBED
    else:
        y0, spread = rng.uniform(0.2, 0.4), rng.uniform(0.2, 0.32)
        hub_h = rng.uniform(0.04, 0.07)
        b.add(_cylinder(pole_r * 1.8, hub_h, 16), _translate(0, y0, 0), "hub")
        a, c = np.array([spread, 0, 0]), np.array([0, y0, 0])
        leg = _cylinder(pole_r * 0.8, _dist(a, c), 12)
        b.add_copies(leg, [s @ _between(a, c) for s in _around(3, rng.uniform(0, np.pi))], "leg")
    height = rng.uniform(1.2, 1.6)

    if _chance(rng, 0.4):
        # Two equal pole sections joined by a collar.
        seg = (height - y0) / 2
        pole = _cylinder(pole_r, seg + _EMBED, 12)
        b.add_copies(pole, [_translate(0, y0 + seg / 2, 0), _translate(0, y0 + 1.5 * seg, 0)], "pole")
        b.add(_cylinder(pole_r * 1.5, rng.uniform(0.03, 0.06), 16), _translate(0, y0 + seg, 0), "collar")
    else:
        b.add(_cylinder(pole_r, height - y0, 12), _translate(0, (height + y0) / 2, 0), "pole")

    if _chance(rng, 0.3):
        # Torchiere: an upturned bowl on the pole top.
        rr, hh = rng.uniform(0.15, 0.25), rng.uniform(0.08, 0.16)
        s = np.linspace(0, np.pi / 2, 6)
        hole = pole_r * 0.6
        bowl = _shell(np.stack([hole + (rr - hole) * np.sin(s), hh * (1 - np.cos(s))], 1), 0.004)
        b.add(bowl, _translate(0, height - 0.01, 0), "shade")
    else:
        _socket_and_bulb(b, rng, height - _EMBED)
        _shade_on_spider(b, rng, height - _EMBED, 0.0, size=(0.16, 0.28))
    return b.finish()


def _lamp_desk(b, rng):
    """Base, three joints, two arm segments (single or twin rods) and a cone head."""
    if _chance(rng, 0.6):
        br, bh = rng.uniform(0.07, 0.11), rng.uniform(0.015, 0.04)
        b.add(_cylinder(br, bh, 24), _translate(0, bh / 2, 0), "base")
    else:
        br, bh = rng.uniform(0.06, 0.1), rng.uniform(0.02, 0.05)
        b.add(_box(2 * br, bh, 2 * br * rng.uniform(0.8, 1.2)), _translate(0, bh / 2, 0), "base")
    twin = _chance(rng, 0.45)
    rod_r = rng.uniform(0.005, 0.01)
    gap = rng.uniform(0.012, 0.02)
    joint_r = rng.uniform(0.014, 0.022)
    if twin or _chance(rng, 0.5):
        joint = trimesh.creation.cylinder(joint_r, 2 * (gap + rod_r) + 0.01, sections=16,
                                          transform=_rotate(np.pi / 2, _Y))  # hinge pin along x
    else:
        joint = _sphere(joint_r)

    hr, hh = rng.uniform(0.05, 0.09), rng.uniform(0.08, 0.14)
    j0 = np.array([0, bh + joint_r - _EMBED, rng.uniform(-0.4, 0.0) * br])
    l1, l2 = rng.uniform(0.22, 0.38), rng.uniform(0.22, 0.38)
    if _chance(rng, 0.4):
        l2 = l1  # equal segments reuse one rod template
    a1 = rng.uniform(-0.1, 0.45)  # lean of the lower arm (back is positive)
    j1 = j0 + l1 * np.array([0, np.cos(a1), -np.sin(a1)])
    # Keep the elbow-to-head arm high enough that the hanging head clears the base.
    lowest = bh + hh + hr + 0.03
    a2_min = np.arcsin(np.clip((lowest - j1[1]) / l2, -0.6, 0.3))
    a2 = rng.uniform(a2_min, max(a2_min, 0.35))
    j2 = j1 + l2 * np.array([0, np.sin(a2), np.cos(a2)])
    b.add_copies(joint, [_translate(*p) for p in (j0, j1, j2)], "joint")

    rods = {}
    for p, q in ((j0, j1), (j1, j2)):
        length = round(_dist(p, q), 9)
        tpl = rods.setdefault(length, _cylinder(rod_r, length, 12))
        offsets = (-gap, gap) if twin else (0.0,)
        b.add_copies(tpl, [_translate(dx, 0, 0) @ _between(p, q) for dx in offsets], "arm")

    # Cone head hangs from the last joint, opening down and forward.
    top_r = rng.uniform(0.012, 0.02)
    s = np.linspace(0, 1, 5)
    curve = np.stack([top_r + (hr - top_r) * s ** rng.uniform(0.6, 1.5), hh * (1 - s)], 1)
    head = _shell(curve[::-1], 0.004)
    cap = _cylinder(top_r + 0.002, 0.012, 16)
    tilt = rng.uniform(0.3, 1.1)
    rot = _align_y((0, np.cos(tilt), -np.sin(tilt)))  # head axis points from its opening to the joint
    anchor = j2 - rot[:3, :3] @ np.array([0, hh + joint_r * 0.4, 0])
    b.add(head, _translate(*anchor) @ rot, "head")
    b.add(cap, _translate(*anchor) @ rot @ _translate(0, hh, 0), "head_cap")
    return b.finish()


def _lamp_pendant(b, rng):
    n = 1 if _chance(rng, 0.55) else int(rng.integers(2, 5))
    kit = _hanging_kit(rng)
    ceiling = rng.uniform(1.4, 2.2)
    can_h = rng.uniform(0.02, 0.05)
    spacing = 2 * kit.shade_r + rng.uniform(0.03, 0.2)  # neighbouring shades must not collide
    if n > 1 and _chance(rng, 0.5):
        length = spacing * (n - 1)
        can = _box(length + 0.1, can_h, rng.uniform(0.06, 0.1))
        spots = [(x, 0.0) for x in np.linspace(-length / 2, length / 2, n)]
    elif n > 1:
        ring = spacing / (2 * np.sin(np.pi / n))
        can = _cylinder(ring + 0.04, can_h, 24)
        spots = [(s @ np.array([ring, 0, 0, 1]))[[0, 2]] for s in _around(n, rng.uniform(0, np.pi))]
    else:
        can = _frustum(rng.uniform(0.04, 0.08), rng.uniform(0.05, 0.09), can_h, 24)
        spots = [(0.0, 0.0)]
    b.add(can, _translate(0, ceiling - can_h / 2, 0), "canopy")

    same_length = _chance(rng, 0.5)
    base_len = rng.uniform(0.3, 1.0)
    cords = {}
    for x, z in spots:
        length = base_len if same_length else base_len * rng.uniform(0.6, 1.4)
        cord = cords.setdefault(round(length, 9), _cylinder(kit.cord_r, length, 8))
        _hang(b, kit, cord, length, x, ceiling - can_h + _EMBED, z)
    return b.finish()


def _lamp_arc(b, rng):
    """Heavy base and one to three arching tubes, each with a shade hung from its tip."""
    r = rng.uniform(0.012, 0.02)
    if _chance(rng, 0.5):
        w, h = rng.uniform(0.22, 0.32), rng.uniform(0.04, 0.09)
        b.add(_box(w, h, w), _translate(0, h / 2, 0), "base")
    else:
        w, h = rng.uniform(0.14, 0.2), rng.uniform(0.04, 0.08)
        b.add(_cylinder(w, h, 24), _translate(0, h / 2, 0), "base")
    rise, reach = rng.uniform(0.7, 1.2), rng.uniform(0.6, 1.0)
    end = rng.uniform(0.6, 0.8) * np.pi
    s = np.linspace(0, end, 10)
    arc = np.stack([np.zeros_like(s), rise + reach * np.sin(s), reach * (1 - np.cos(s))], 1)
    path = np.vstack([[(0, h - _EMBED, 0)], arc])
    pole = _tube(path, r, 10)
    kit = _hanging_kit(rng)
    cord_len = rng.uniform(0.03, 0.15) + r
    cord = _cylinder(kit.cord_r, cord_len, 8)

    n = 1 if _chance(rng, 0.6) else int(rng.integers(2, 4))
    fan = rng.uniform(0.6, 1.1)  # angle between neighbouring arcs, seen from above
    for angle in (np.arange(n) - (n - 1) / 2) * fan:
        spin = _rotate(angle, _Y)
        b.add(pole, spin, "pole")
        x, y, z = (spin @ np.append(path[-1], 1))[:3]
        _hang(b, kit, cord, cord_len, x, y + r, z)
    return b.finish()


# --------------------------------------------------------------------------- public API

_FAMILIES: dict[str, dict[str, Callable[[_Builder, np.random.Generator], RawShape]]] = {
    "chair": {
        "four_leg": _chair_four_leg,
        "slatted_back": _chair_slatted_back,
        "spindle_back": _chair_spindle_back,
        "armchair": _chair_armchair,
        "swivel": _chair_swivel,
        "sled": _chair_sled,
        "cantilever": _chair_cantilever,
        "stool": _chair_stool,
    },
    "table": {
        "four_leg": _table_four_leg,
        "apron": _table_apron,
        "shelf": _table_shelf,
        "pedestal": _table_pedestal,
        "trestle": _table_trestle,
        "desk": _table_desk,
    },
    "lamp": {
        "table_lamp": _lamp_table,
        "floor_lamp": _lamp_floor,
        "desk_lamp": _lamp_desk,
        "pendant": _lamp_pendant,
        "arc_lamp": _lamp_arc,
    },
}


def families(category: str) -> tuple[str, ...]:
    """Family names of a category."""
    if category not in _FAMILIES:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    return tuple(_FAMILIES[category])


def generate_raw_shape(category: str, rng: np.random.Generator, family: str | None = None) -> RawShape:
    """Random family (uniform over families(category)) unless given. Raise ValueError for an unknown category or family."""
    names = families(category)
    if family is None:
        family = names[int(rng.integers(len(names)))]
    elif family not in names:
        raise ValueError(f"unknown {category} family {family!r}; expected one of {names}")
    # Half the shapes have softened edges (real parts are rarely sharp boxes).
    soft = rng.uniform(0.2, 0.7) if _chance(rng, 0.5) else 0.0
    return _FAMILIES[category][family](_Builder(category, family, soft), rng)
