"""What every family builder shares: the shape records, the part collector, shared furniture bits.

A shape is a list of parts. Repeated parts (legs, slats, spokes, ...) share ONE template mesh and
are placed with rigid transforms, so downstream code can treat them as instances of one part.
Attached parts overlap by a few millimetres (``_EMBED``) so that contacts are never gaps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from .primitives import (_axis_at, _between, _box, _cylinder, _dist, _frustum, _lerp, _revolved, _translate)

CATEGORIES = ("chair", "table", "lamp")

MIN_PARTS, MAX_PARTS = 2, 20
_EMBED = 0.003  # how far an attached part reaches into its support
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


# --------------------------------------------------------------------------- assembly


class _Builder:
    """Collects parts; copies of one template object automatically share a template key.

    soft: edge rounding of box parts, as a fraction of each box's smallest half extent (0: sharp
    edges); every copy of a template gets the same rounded template, so copies stay equivalent.
    The rounding waits for `finish`: a builder whose part count is all that is wanted (the drafts
    of `generate.even_part_counts`) never pays for it.
    """

    def __init__(self, category: str, family: str, soft: float = 0.0):
        self.category, self.family = category, family
        self.soft = soft
        # Each template is held here until finish, so no id in _keys can be reused by a later template.
        self._parts: list[tuple[trimesh.Trimesh, np.ndarray, str]] = []
        self._keys: dict[int, int] = {}

    def add(self, template: trimesh.Trimesh, transform: np.ndarray, label: str) -> None:
        self._keys.setdefault(id(template), len(self._keys))
        self._parts.append((template, np.asarray(transform, float), label))

    def add_copies(self, template, transforms, label: str) -> None:
        for t in transforms:
            self.add(template, t, label)

    @property
    def count(self) -> int:
        return len(self._parts)

    def _softened(self) -> dict[int, trimesh.Trimesh]:
        """id of each template -> the mesh the shape gets: its box rounded when `soft`, else itself."""
        out = {}
        for tpl, _, _ in self._parts:
            if id(tpl) not in out:
                rounded = self.soft > 0 and _is_box(tpl)
                ext = np.ptp(tpl.vertices, axis=0) if rounded else None
                out[id(tpl)] = _rounded_box(ext, self.soft * ext.min() / 2) if rounded else tpl
        return out

    def finish(self) -> RawShape:
        n = len(self._parts)
        assert MIN_PARTS <= n <= MAX_PARTS, f"{self.family}: {n} parts"
        mesh = self._softened()
        # Drop the shape onto the floor: splayed legs and caster wheels make the lowest point hard
        # to know in advance.
        min_y = min((mesh[id(tpl)].vertices @ t[:3, :3].T + t[:3, 3])[:, 1].min() for tpl, t, _ in self._parts)
        lift = _translate(0, -min_y, 0)
        parts = [RawPart(mesh[id(tpl)], lift @ t, label, self._keys[id(tpl)]) for tpl, t, label in self._parts]
        return RawShape(self.category, self.family, parts)


@dataclass(frozen=True)
class Family:
    """A family of one category: its name, its builder, and its weight when a family is drawn at random."""

    name: str
    build: Callable[[_Builder, np.random.Generator], RawShape]
    weight: float = 1.0

    def __post_init__(self):
        if not self.weight > 0:
            raise ValueError(f"family {self.name!r}: weight must be > 0, got {self.weight}")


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
