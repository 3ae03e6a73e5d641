"""Lamps as a free combination of slots: use x base x stem x head, and extras (compose.Grammar).

Sizes are those lamp makers and lighting guides use (for example the American Lighting
Association's shade-sizing guidance and common retail ranges): table lamps 45-80 cm tall with
shades 25-45 cm across, floor lamps 140-180 cm with shades 35-55 cm, task lamps with two arm
segments of 22-45 cm, pendants hung 30-100 cm below a ceiling canopy, stems and poles 1-3.5 cm
across, weighted bases 12-40 cm across.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .common import _EMBED
from .compose import Grammar, Plan, budget
from .lamp import _canopy_layout, _hanging_kit, _shade_on_spider, _socket_and_bulb
from .primitives import (_align_y, _around, _between, _box, _chance, _cylinder, _dist, _revolved, _rotate,
                         _shell, _smooth_corners, _sphere, _translate, _tube, _unit, _Y)

USES = {"table": 2.0, "floor": 1.2, "desk": 1.0, "hanging": 0.8}
BASES = {"disc": 2.0, "stepped": 0.8, "vase": 1.0, "block": 0.8, "tripod": 0.6, "canopy": 0.8}
STEMS = {"straight": 2.0, "sectioned": 0.8, "jointed": 1.0, "gooseneck": 0.7, "arc": 0.5, "cord": 0.8}
HEADS = {"shade": 2.0, "cone": 1.2, "globe": 0.8, "bowl": 0.4, "bare": 0.3}
EXTRAS = {"heads": 0.25, "feet": 0.2, "switch": 0.2}
_UPRIGHT = ("straight", "sectioned")  # stems whose head stands on their top; the others hang it


@dataclass
class Mount:
    """Where a head goes: its point, and the unit axis from the head towards the stem (+y: it stands)."""

    point: np.ndarray
    axis: np.ndarray
    hanging: bool


def fits(plan: Plan) -> bool:
    use, base, stem, head = plan["use"], plan["base"], plan["stem"], plan["head"]
    hanging = use == "hanging"
    if hanging != (base == "canopy") or hanging != (stem == "cord"):
        return False  # a hanging lamp is a canopy and cords; nothing else hangs
    if stem == "arc" and (use != "floor" or base not in ("disc", "block", "stepped")):
        return False
    if stem in ("jointed", "gooseneck") and (use == "hanging" or head not in ("cone", "globe", "bare")):
        return False
    if stem in _UPRIGHT and head == "cone":
        return False
    if head == "bowl" and stem not in _UPRIGHT:
        return False
    if base == "vase" and use != "table" or base == "tripod" and stem not in _UPRIGHT:
        return False
    if use == "desk" and stem in ("arc",):
        return False
    if plan.has("heads") and stem not in ("straight", "cord", "arc"):
        return False
    return not (plan.has("feet") and base in ("tripod", "canopy", "vase"))


# -- bases ----------------------------------------------------------------------------------------
def build_base(b, rng, plan: Plan) -> float:
    """The base; returns the height its stem starts at."""
    kind, floor = plan["base"], plan["use"] == "floor"
    scale = 1.6 if floor else 1.0
    foot_h = rng.uniform(0.008, 0.02) if plan.has("feet") else 0.0
    if kind in ("disc", "stepped"):
        r, h = rng.uniform(0.07, 0.13) * scale, rng.uniform(0.015, 0.04) * (2 if kind == "stepped" else 1)
        mesh = (_cylinder(r, h, 24) if kind == "disc" else
                _revolved([(0, -h / 2), (r, -h / 2), (r, -h / 2 + h * 0.4), (r * 0.55, h * 0.0), (r * 0.45, h / 2),
                           (0, h / 2)], 24))
        b.add(mesh, _translate(0, foot_h + h / 2, 0), "base")
        footprint = r
    elif kind == "block":
        w, h = rng.uniform(0.08, 0.16) * scale, rng.uniform(0.03, 0.12)
        b.add(_box(w, h, w * rng.uniform(0.8, 1.2)), _translate(0, foot_h + h / 2, 0), "base")
        footprint = w / 2 * 0.8
    elif kind == "vase":
        r, h = rng.uniform(0.06, 0.12), rng.uniform(0.15, 0.3)
        neck, belly = r * rng.uniform(0.25, 0.45), rng.uniform(0.3, 0.6)
        b.add(_revolved([(0, 0), (r * 0.6, 0), (r, h * belly), (r * 0.8, h * 0.8), (neck, h), (0, h)], 20),
              np.eye(4), "base")
        return h - _EMBED
    else:  # tripod: three legs to a hub
        y0, spread = rng.uniform(0.08, 0.15) * scale * 1.5, rng.uniform(0.08, 0.14) * scale * 1.5
        hub_r = rng.uniform(0.012, 0.025)
        b.add(_cylinder(hub_r, rng.uniform(0.02, 0.05), 16), _translate(0, y0, 0), "hub")
        a, c = np.array([spread, 0, 0]), np.array([0, y0, 0])
        leg = _cylinder(hub_r * 0.5, _dist(a, c), 12)
        b.add_copies(leg, [s @ _between(a, c) for s in _around(3, rng.uniform(0, np.pi))], "leg")
        return y0
    if foot_h:
        foot = _sphere(foot_h * rng.uniform(0.8, 1.2)) if _chance(rng, 0.5) else _cylinder(foot_h, foot_h + _EMBED, 12)
        spins = _around(int(rng.integers(3, 5)), rng.uniform(0, np.pi))
        b.add_copies(foot, [s @ _translate(footprint * 0.75, foot_h * 0.6, 0) for s in spins], "foot")
    return foot_h + h - _EMBED


# -- stems ----------------------------------------------------------------------------------------
def _pole(b, rng, y0: float, y1: float, r: float, sectioned: bool, switch: bool) -> None:
    if sectioned:
        seg = (y1 - y0) / 2
        pole = _cylinder(r, seg + _EMBED, 12)
        b.add_copies(pole, [_translate(0, y0 + seg / 2, 0), _translate(0, y0 + 1.5 * seg, 0)], "pole")
        b.add(_cylinder(r * 1.5, rng.uniform(0.03, 0.06), 16), _translate(0, y0 + seg, 0), "collar")
    else:
        b.add(_cylinder(r, y1 - y0 + _EMBED, 12), _translate(0, (y0 + y1 + _EMBED) / 2, 0), "pole")
    if switch:
        y = y0 + (y1 - y0) * rng.uniform(0.3, 0.6)
        b.add(_box(r * 2.6, rng.uniform(0.025, 0.05), r * 2.6), _translate(0, y, 0), "switch")


def build_stem(b, rng, plan: Plan, y0: float) -> list[Mount]:
    kind, use = plan["stem"], plan["use"]
    if kind in _UPRIGHT:
        r = rng.uniform(0.006, 0.014) if use != "floor" else rng.uniform(0.01, 0.017)
        top = y0 + (rng.uniform(1.2, 1.6) if use == "floor" else rng.uniform(0.2, 0.45))
        _pole(b, rng, y0, top, r, kind == "sectioned", plan.has("switch"))
        if not plan.has("heads"):
            return [Mount(np.array([0.0, top, 0.0]), np.array([0.0, 1.0, 0.0]), False)]
        # Branches: a bar across the top with an upright head at each end.
        n, span = int(rng.integers(2, 4)), rng.uniform(0.3, 0.55) * (1.5 if use == "floor" else 1.0)
        xs = np.linspace(-span / 2, span / 2, n)
        b.add(_cylinder(r * 0.8, span + 2 * r, 12), _between((-span / 2 - r, top, 0), (span / 2 + r, top, 0)), "arm")
        up = rng.uniform(0.04, 0.12)
        riser = _cylinder(r * 0.7, up + _EMBED, 12)
        b.add_copies(riser, [_translate(x, top + up / 2, 0) for x in xs], "arm")
        return [Mount(np.array([x, top + up, 0.0]), np.array([0.0, 1.0, 0.0]), False) for x in xs]
    if kind == "jointed":
        return [_jointed(b, rng, plan, y0)]
    if kind == "gooseneck":
        return [_gooseneck(b, rng, y0)]
    if kind == "arc":
        return _arcs(b, rng, plan, y0)
    return _cords(b, rng, plan)


def _jointed(b, rng, plan: Plan, y0: float) -> Mount:
    """Joints at the foot, the elbow and the head; two straight arm segments (a task lamp's arm)."""
    floor = plan["use"] == "floor"
    joint_r, rod_r = rng.uniform(0.014, 0.022), rng.uniform(0.005, 0.01)
    start = y0 + (rng.uniform(0.9, 1.3) if floor else 0.0)
    if floor:
        b.add(_cylinder(rod_r * 1.6, start - y0 + _EMBED, 12), _translate(0, (start + y0) / 2, 0), "pole")
    j0 = np.array([0, start + joint_r - _EMBED, 0])
    l1, l2 = rng.uniform(0.22, 0.45), rng.uniform(0.22, 0.4)
    a1 = rng.uniform(-0.1, 0.45) if not floor else rng.uniform(-1.3, -0.4)  # lean of the lower arm
    j1 = j0 + l1 * np.array([0, np.cos(a1), -np.sin(a1)])
    a2 = rng.uniform(max(np.arcsin(np.clip((0.25 - j1[1]) / l2, -0.6, 0.3)), -0.6), 0.35)
    j2 = j1 + l2 * np.array([0, np.sin(a2), np.cos(a2)])
    joint = _sphere(joint_r) if _chance(rng, 0.5) else trimesh.creation.cylinder(
        joint_r, 4 * rod_r + 0.01, sections=16, transform=_rotate(np.pi / 2, _Y))
    b.add_copies(joint, [_translate(*p) for p in (j0, j1, j2)], "joint")
    for p, q in ((j0, j1), (j1, j2)):
        b.add(_cylinder(rod_r, _dist(p, q), 12), _between(p, q), "arm")
    tilt = rng.uniform(0.2, 1.0)
    return Mount(j2 - np.array([0, joint_r * 0.4, 0]), np.array([0, np.cos(tilt), -np.sin(tilt)]), True)


def _gooseneck(b, rng, y0: float) -> Mount:
    length, r = rng.uniform(0.3, 0.55), rng.uniform(0.005, 0.009)
    rise, bend = length * rng.uniform(0.35, 0.6), rng.uniform(1.2, 2.0)
    angles = np.linspace(0, bend, 4)
    steps = (length - rise) / 4 * np.stack([np.zeros(4), np.cos(angles), np.sin(angles)], 1)
    start = np.array([0, y0, 0.0])
    path = np.vstack([start, start + (0, rise, 0), start + (0, rise, 0) + np.cumsum(steps, 0)])
    b.add(_tube(_smooth_corners(path, 0.08, 3), r, 10), np.eye(4), "arm")
    return Mount(path[-1], -_unit(path[-1] - path[-2]), True)


def _arcs(b, rng, plan: Plan, y0: float) -> list[Mount]:
    r = rng.uniform(0.012, 0.02)
    rise, reach = rng.uniform(0.7, 1.2), rng.uniform(0.6, 1.0)
    s = np.linspace(0, rng.uniform(0.6, 0.8) * np.pi, 10)
    arc = np.stack([np.zeros_like(s), rise + reach * np.sin(s), reach * (1 - np.cos(s))], 1)
    path = np.vstack([[(0, y0, 0)], arc])
    pole = _tube(path, r, 10)
    n = int(rng.integers(2, 4)) if plan.has("heads") else 1
    fan = rng.uniform(0.6, 1.1)
    mounts = []
    for angle in (np.arange(n) - (n - 1) / 2) * fan:
        spin = _rotate(angle, _Y)
        b.add(pole, spin, "pole")
        mounts.append(Mount((spin @ np.append(path[-1], 1))[:3] - np.array([0, r * 0.5, 0]), np.array([0, 1.0, 0]), True))
    return mounts


def _cords(b, rng, plan: Plan) -> list[Mount]:
    """A ceiling canopy and one cord per head (several on a bar or a ring)."""
    ceiling = rng.uniform(1.4, 2.2)
    can_h = rng.uniform(0.02, 0.05)
    n = int(rng.integers(2, 5)) if plan.has("heads") else 1
    spacing = rng.uniform(0.3, 0.5)
    can, spots = _canopy_layout(rng, n, spacing, can_h)
    if can is None:
        can = _cylinder(rng.uniform(0.04, 0.09), can_h, 24)
    b.add(can, _translate(0, ceiling - can_h / 2, 0), "canopy")
    cord_r, length = rng.uniform(0.003, 0.005), rng.uniform(0.3, 1.0)
    cord = _cylinder(cord_r, length, 8)
    top = ceiling - can_h + _EMBED
    b.add_copies(cord, [_translate(x, top - length / 2, z) for x, z in spots], "cord")
    return [Mount(np.array([x, top - length + _EMBED, z]), np.array([0, 1.0, 0]), True) for x, z in spots]


# -- heads ----------------------------------------------------------------------------------------
def build_heads(b, rng, plan: Plan, mounts: list[Mount], floor_y: float) -> None:
    kind = plan["head"]
    if not mounts[0].hanging:
        if len(mounts) == 1 and kind == "shade":
            y = float(mounts[0].point[1])
            _socket_and_bulb(b, rng, y)
            _shade_on_spider(b, rng, y, floor_y, size=(0.16, 0.28) if plan["use"] == "floor" else (0.1, 0.18))
            return
        _upright_heads(b, rng, kind, mounts, plan["use"] == "floor")
        return
    _hanging_heads(b, rng, kind, mounts)


def _upright_heads(b, rng, kind: str, mounts: list[Mount], floor: bool) -> None:
    """Heads standing on upright mounts: a socket and bulb, with a globe, a bowl or a small shade round it."""
    sr, sh, br = rng.uniform(0.014, 0.022), rng.uniform(0.03, 0.05), rng.uniform(0.025, 0.04)
    socket, bulb = _cylinder(sr, sh, 16), _sphere(br)
    wall = rng.uniform(0.003, 0.005)
    size = rng.uniform(0.09, 0.16) * (1.4 if floor else 1.0)
    if len(mounts) > 1:  # neighbouring heads must not run into each other
        gap = min(np.linalg.norm(a.point - c.point) for i, a in enumerate(mounts) for c in mounts[i + 1:])
        size = min(size, 0.55 * gap)
    if kind == "globe":
        theta = np.linspace(np.arcsin(min(sr * 0.9 / size, 0.9)), np.pi - 0.06, 12)
        cover = _shell(np.stack([size * np.sin(theta), size * (1 - np.cos(theta))], 1), wall, 20)
        cover_y = -0.01 - size * (1 - np.cos(theta[0]))
    elif kind == "bowl":
        s = np.linspace(0, np.pi / 2, 6)
        hole = sr * 0.6
        cover = _shell(np.stack([hole + (size * 1.5 - hole) * np.sin(s), size * 0.8 * (1 - np.cos(s))], 1), wall)
        cover_y = sh * 0.5
    elif kind == "shade":  # a tulip: its foot grips the socket, it opens upwards round the bulb
        u = np.linspace(0, 1, 6)
        cover = _shell(np.stack([sr * 0.85 + (size * 0.8 - sr * 0.85) * u ** 0.7, size * 1.1 * u], 1), wall, 24)
        cover_y = sh * 0.3
    else:
        cover = None
    for m in mounts:
        x, y, z = m.point
        b.add(socket, _translate(x, y + sh / 2 - _EMBED, z), "socket")
        b.add(bulb, _translate(x, y + sh + br - 3 * _EMBED, z), "bulb")
        if cover is not None:
            b.add(cover, _translate(x, y + cover_y, z), "shade")


def _hanging_heads(b, rng, kind: str, mounts: list[Mount]) -> None:
    """Heads hanging from their mounts along the mount's axis: a socket, then a shade, a cone, a globe or a bare bulb."""
    kit = _hanging_kit(rng)
    if kind == "cone":
        hr, hh = rng.uniform(0.05, 0.09), rng.uniform(0.08, 0.14)
        top_r = rng.uniform(0.012, 0.02)
        s = np.linspace(0, 1, 5)
        curve = np.stack([top_r + (hr - top_r) * s ** rng.uniform(0.6, 1.5), hh * (1 - s)], 1)
        head, cap = _shell(curve[::-1], 0.004), _cylinder(top_r + 0.002, 0.012, 16)
    elif kind == "globe":
        radius = rng.uniform(0.07, 0.14)
        hole = kit.socket.extents[0] / 2 * 0.9
        theta = np.linspace(np.arcsin(min(hole / radius, 0.9)), np.pi - 0.06, 12)
        globe = _shell(np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], 1), 0.004, 20)
        rim = radius * (1 - np.cos(theta[0]))
    for m in mounts:
        frame = _translate(*m.point) @ _align_y(m.axis)  # +y of the frame points back up the stem
        if kind == "cone":
            b.add(head, frame @ _translate(0, -hh, 0), "head")
            b.add(cap, frame @ _translate(0, -0.006, 0), "head_cap")
            continue
        b.add(kit.socket, frame @ _translate(0, -kit.socket_h / 2, 0), "socket")
        b.add(kit.bulb, frame @ _translate(0, -kit.socket_h - kit.bulb_r + 2 * _EMBED, 0), "bulb")
        if kind == "shade":
            b.add(kit.shade, frame @ _translate(0, -kit.socket_h * 0.35 - kit.shade_h, 0), "shade")
        elif kind == "globe":  # upside down: its neck grips the socket, the bulb inside
            b.add(globe, frame @ _rotate(np.pi, (1, 0, 0)) @ _translate(0, kit.socket_h * 0.3 - rim, 0), "shade")


def build(b, rng, plan: Plan) -> None:
    y0 = build_base(b, rng, plan) if plan["base"] != "canopy" else 0.0
    mounts = build_stem(b, rng, plan, y0)
    per_head = {"shade": 3, "cone": 2, "globe": 3, "bowl": 3, "bare": 2}[plan["head"]]
    mounts = mounts[: max(1, budget(b) // per_head)]
    build_heads(b, rng, plan, mounts, y0 + 0.04)


GRAMMAR = Grammar("lamp", {"use": USES, "base": BASES, "stem": STEMS, "head": HEADS}, EXTRAS, fits, build)
