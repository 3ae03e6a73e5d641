"""Lamp families: table, floor, desk (jointed arm), pendant and arc lamps.

Each family builder takes a `_Builder` and a numpy Generator and returns `b.finish()`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .common import (Family, _Builder, _EMBED, MAX_PARTS)
from .primitives import (_align_y, _around, _between, _box, _chance, _cylinder, _dist, _frustum, _pick,
                         _revolved, _rotate, _shell, _smooth_corners, _sphere, _translate, _tube, _unit, _Y)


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


def _canopy_layout(rng, n: int, spacing: float, can_h: float):
    """(the ceiling canopy, the (x, z) of each light) for n lights `spacing` apart on a bar or a ring;
    (None, [(0, 0)]) for one light, whose canopy the caller makes."""
    if n > 1 and _chance(rng, 0.5):
        length = spacing * (n - 1)
        can = _box(length + 0.1, can_h, rng.uniform(0.06, 0.1))
        return can, [(x, 0.0) for x in np.linspace(-length / 2, length / 2, n)]
    if n > 1:
        ring = spacing / (2 * np.sin(np.pi / n))
        can = _cylinder(ring + 0.04, can_h, 24)
        return can, [(s @ np.array([ring, 0, 0, 1]))[[0, 2]] for s in _around(n, rng.uniform(0, np.pi))]
    return None, [(0.0, 0.0)]


def _lamp_pendant(b, rng):
    n = 1 if _chance(rng, 0.55) else int(rng.integers(2, 5))
    kit = _hanging_kit(rng)
    ceiling = rng.uniform(1.4, 2.2)
    can_h = rng.uniform(0.02, 0.05)
    spacing = 2 * kit.shade_r + rng.uniform(0.03, 0.2)  # neighbouring shades must not collide
    can, spots = _canopy_layout(rng, n, spacing, can_h)
    if can is None:
        can = _frustum(rng.uniform(0.04, 0.08), rng.uniform(0.05, 0.09), can_h, 24)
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


def _lamp_chandelier(b, rng):
    """Chandelier: canopy, rod, a turned central body and three to six curved arms, each holding a
    cup with a candle, a bulb or a small tulip shade."""
    ceiling = rng.uniform(1.6, 2.4)
    can_r, can_h = rng.uniform(0.04, 0.08), rng.uniform(0.02, 0.05)
    b.add(_frustum(can_r * rng.uniform(0.6, 1.0), can_r, can_h, 24), _translate(0, ceiling - can_h / 2, 0), "canopy")
    body_r, body_h = rng.uniform(0.03, 0.07), rng.uniform(0.08, 0.2)
    rod_top = ceiling - can_h + _EMBED
    body_top = rod_top - rng.uniform(0.2, 0.7)
    rod_r = rng.uniform(0.004, 0.01)
    rod = _cylinder(rod_r, rod_top - body_top + _EMBED, 12)
    b.add(rod, _translate(0, (rod_top + body_top - _EMBED) / 2, 0), "cord")
    neck = rod_r * 1.5
    prof = [(0, 0), (body_r * 0.3, 0), (body_r, body_h * rng.uniform(0.3, 0.5)), (body_r * 0.6, body_h * 0.8),
            (neck, body_h), (0, body_h)]
    body_bottom = body_top - body_h
    b.add(_revolved(prof, 20), _translate(0, body_bottom, 0), "body")
    finial = _chance(rng, 0.5)

    kind = _pick(rng, ("candle", "bulb", "shade"))
    per_arm = {"candle": 4, "bulb": 3, "shade": 4}[kind]
    n = min(int(rng.integers(3, 7)), (MAX_PARTS - b.count - finial) // per_arm)
    if finial:
        fr = body_r * rng.uniform(0.25, 0.5)
        tip = _frustum(0.001 + fr * 0.2, fr, fr * 2.5, 12)
        b.add(tip, _translate(0, body_bottom - fr * 1.25 + _EMBED, 0), "finial")

    y_arm = body_bottom + body_h * 0.4
    reach, dip, rise = rng.uniform(0.2, 0.4), rng.uniform(0.0, 0.12), rng.uniform(0.08, 0.25)
    corners = [(body_r * 0.4, y_arm, 0), (reach * 0.55, y_arm - dip, 0), (reach, y_arm, 0), (reach, y_arm + rise, 0)]
    arm = _tube(_smooth_corners(corners, 0.06, 3), rng.uniform(0.005, 0.01), 10)
    cup_r, cup_h = rng.uniform(0.015, 0.03), rng.uniform(0.015, 0.04)
    cup_y = y_arm + rise - _EMBED + cup_h / 2
    cup_top = cup_y + cup_h / 2
    pieces = [(arm, np.eye(4), "arm"), (_frustum(cup_r * 0.6, cup_r, cup_h, 16), _translate(reach, cup_y, 0), "socket")]
    if kind == "candle":
        ch, cr = rng.uniform(0.06, 0.12), cup_r * rng.uniform(0.4, 0.6)
        pieces.append((_cylinder(cr, ch, 12), _translate(reach, cup_top + ch / 2 - _EMBED, 0), "candle"))
        pieces.append((_sphere(cr * 1.3), _translate(reach, cup_top + ch + cr - 2 * _EMBED, 0), "bulb"))
    else:
        br = rng.uniform(0.02, 0.035)
        pieces.append((_sphere(br), _translate(reach, cup_top + br - 2 * _EMBED, 0), "bulb"))
        if kind == "shade":
            rs, hs = rng.uniform(0.05, 0.09), rng.uniform(0.06, 0.12)
            u = np.linspace(0, 1, 6)
            curve = np.stack([cup_r * 0.85 + (rs - cup_r * 0.85) * u ** 0.6, hs * u], 1)
            pieces.append((_shell(curve, 0.003, 20), _translate(reach, cup_top - 0.01, 0), "shade"))
    spins = _around(n, rng.uniform(0, np.pi))
    for tpl, place, label in pieces:
        b.add_copies(tpl, [s @ place for s in spins], label)
    return b.finish()


def _lamp_gooseneck(b, rng):
    """Desk lamp on a flexible gooseneck: a heavy base (sometimes on feet), one or two necks
    bending forward and a cone, dome or bullet head along each neck's end."""
    feet = _chance(rng, 0.5)
    foot_h = rng.uniform(0.006, 0.012) if feet else 0.0
    twin = _chance(rng, 0.35)
    if _chance(rng, 0.6) and not twin:
        br, bh = rng.uniform(0.06, 0.1), rng.uniform(0.015, 0.04)
        b.add(_cylinder(br, bh, 24), _translate(0, foot_h + bh / 2, 0), "base")
        bx, bz = br, br
    else:
        bx, bz, bh = rng.uniform(0.06, 0.1) * (1.6 if twin else 1.0), rng.uniform(0.05, 0.08), rng.uniform(0.02, 0.045)
        b.add(_box(2 * bx, bh, 2 * bz), _translate(0, foot_h + bh / 2, 0), "base")
    y_base = foot_h + bh
    if feet:
        fr = rng.uniform(0.008, 0.015)
        spots = [(sx * (bx * 0.7), sz * (bz * 0.7)) for sx, sz in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        foot = _cylinder(fr, foot_h + _EMBED, 12)
        b.add_copies(foot, [_translate(x, (foot_h + _EMBED) / 2, z) for x, z in spots], "foot")

    hr, hh = rng.uniform(0.035, 0.07), rng.uniform(0.06, 0.12)
    top_r, cap_h = rng.uniform(0.012, 0.02), rng.uniform(0.015, 0.03)
    kind = _pick(rng, ("cone", "dome", "bullet"))
    s = np.linspace(0, 1, 6)
    radius = {"cone": top_r + (hr - top_r) * s, "dome": top_r + (hr - top_r) * np.sin(s * np.pi / 2),
              "bullet": np.full_like(s, hr)}[kind]
    head = _shell(np.stack([radius, hh * (1 - s)], 1)[::-1], 0.003, 20)
    cap = _cylinder((top_r if kind != "bullet" else hr) + 0.002, cap_h, 16)

    length, neck_r = rng.uniform(0.3, 0.55), rng.uniform(0.005, 0.009)
    rise = length * rng.uniform(0.35, 0.6)
    bend = rng.uniform(1.5, 2.4)  # how far the neck turns from vertical, radians
    while True:  # turn less until the head clears the base (no random draws in here)
        angles = np.linspace(0, bend, 4)
        steps = (length - rise) / 4 * np.stack([np.zeros(4), np.cos(angles), np.sin(angles)], 1)
        start = np.array([0, y_base - _EMBED, -bz * 0.4])
        path = np.vstack([start, start + (0, rise, 0), start + (0, rise, 0) + np.cumsum(steps, 0)])
        end, tangent = path[-1], _unit(path[-1] - path[-2])
        if end[1] - (hh + cap_h + hr) > y_base + 0.03 or bend < 0.9:
            break
        bend -= 0.2
    neck = _tube(_smooth_corners(path, 0.08, 3), neck_r, 10)
    rot = _align_y(-tangent)  # the head's axis points from its opening back up the neck
    anchor = end - rot[:3, :3] @ np.array([0, hh + cap_h / 2, 0])
    # Real necks are rarely bent straight ahead: turn each one about its foot (twins alike).
    turn = _translate(*start) @ _rotate(rng.uniform(-0.5, 0.5), _Y) @ _translate(*-start)
    places = [_translate(x, 0, 0) @ turn for x in ((-bx * 0.5, bx * 0.5) if twin else (0.0,))]
    b.add_copies(neck, places, "arm")
    b.add_copies(head, [m @ _translate(*anchor) @ rot for m in places], "head")
    cap_place = _translate(*anchor) @ rot @ _translate(0, hh + cap_h / 2 - _EMBED, 0)
    b.add_copies(cap, [m @ cap_place for m in places], "head_cap")
    return b.finish()


def _lamp_globe(b, rng):
    """Table lamp with a glass globe round the bulb, a mushroom dome on the stem, or a square or
    hexagonal lantern shade; on a disc, a vase, a footed disc or a tripod."""
    base = _pick(rng, ("disc", "vase", "footed", "tripod"))
    stem_r = rng.uniform(0.006, 0.014)
    if base in ("disc", "footed"):
        r, h = rng.uniform(0.07, 0.13), rng.uniform(0.015, 0.04)
        foot_h = rng.uniform(0.008, 0.02) if base == "footed" else 0.0
        b.add(_cylinder(r, h, 24), _translate(0, foot_h + h / 2, 0), "base")
        if base == "footed":
            foot = _sphere(foot_h * rng.uniform(0.8, 1.2))
            spins = _around(int(rng.integers(3, 5)), rng.uniform(0, np.pi))
            b.add_copies(foot, [s @ _translate(r * 0.75, foot_h * 0.9, 0) for s in spins], "foot")
        y0 = foot_h + h - _EMBED
    elif base == "vase":
        r, h = rng.uniform(0.06, 0.11), rng.uniform(0.12, 0.25)
        prof = [(0, 0), (r * 0.6, 0), (r, h * rng.uniform(0.3, 0.6)), (r * 0.8, h * 0.8), (r * 0.35, h), (0, h)]
        b.add(_revolved(prof, 20), np.eye(4), "base")
        y0 = h - _EMBED
    else:
        y0, spread = rng.uniform(0.08, 0.15), rng.uniform(0.08, 0.14)
        b.add(_cylinder(stem_r * 1.8, rng.uniform(0.02, 0.04), 16), _translate(0, y0, 0), "hub")
        a, c = np.array([spread, 0, 0]), np.array([0, y0, 0])
        leg = _cylinder(stem_r * 0.8, _dist(a, c), 12)
        b.add_copies(leg, [s @ _between(a, c) for s in _around(3, rng.uniform(0, np.pi))], "leg")
    y1 = y0 + rng.uniform(0.12, 0.35)
    b.add(_cylinder(stem_r, y1 - y0 + _EMBED, 12), _translate(0, (y0 + y1 + _EMBED) / 2, 0), "stem")

    kind = _pick(rng, ("globe", "mushroom", "lantern"))
    wall = rng.uniform(0.003, 0.005)
    if kind == "mushroom":
        # The stem runs up into the dome's crown; the dome's rim hangs over it.
        rd, hd = rng.uniform(0.12, 0.22), rng.uniform(0.07, 0.14)
        phi = np.linspace(0, np.pi / 2, 8)
        hole = stem_r * 0.8
        curve = np.stack([hole + (rd - hole) * np.cos(phi), hd * np.sin(phi)], 1)
        b.add(_shell(curve, wall, 24), _translate(0, y1 - hd + wall, 0), "shade")
        return b.finish()

    _socket_and_bulb(b, rng, y1)
    if kind == "globe":
        radius = rng.uniform(0.09, 0.16)
        hole = stem_r * 0.9  # the globe's neck grips the stem
        theta = np.linspace(np.arcsin(hole / radius), np.pi - 0.06, 12)
        curve = np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], 1)
        rim_y = radius * (1 - np.cos(theta[0]))
        b.add(_shell(curve, wall, 20), _translate(0, y1 - 0.01 - rim_y, 0), "shade")
    else:
        sides = _pick(rng, (4, 6))
        rb, h = rng.uniform(0.08, 0.14), rng.uniform(0.14, 0.26)
        rt = rb * rng.uniform(0.6, 1.0)
        u = np.linspace(0, 1, 3)
        spin = _rotate(np.pi / sides, _Y)  # a flat side, not a corner, faces the front
        shade_y = y1 - rng.uniform(0.0, 0.03)
        b.add(_shell(np.stack([rb + (rt - rb) * u, h * u], 1), wall, sides), _translate(0, shade_y, 0) @ spin, "shade")
        plate_h = rng.uniform(0.006, 0.015)
        plate = _frustum(rb, rb, plate_h, sides)
        b.add(plate, _translate(0, shade_y + plate_h / 2 - _EMBED, 0) @ spin, "shade_support")
        cap_h = rng.uniform(0.01, 0.04)
        b.add(_frustum(rt, rt * rng.uniform(0.2, 0.9), cap_h, sides),
              _translate(0, shade_y + h + cap_h / 2 - _EMBED, 0) @ spin, "head_cap")
    return b.finish()


def _lamp_swing_arm(b, rng):
    """Task floor lamp: a pole with a two-segment swing arm, joints at the pole top, the elbow and
    the head, and a cone head hanging from the last joint."""
    if _chance(rng, 0.6):
        br, bh = rng.uniform(0.13, 0.2), rng.uniform(0.02, 0.05)
        b.add(_cylinder(br, bh, 24), _translate(0, bh / 2, 0), "base")
    else:
        br, bh = rng.uniform(0.12, 0.18), rng.uniform(0.03, 0.06)
        b.add(_box(2 * br, bh, 2 * br), _translate(0, bh / 2, 0), "base")
    pole_r, top = rng.uniform(0.01, 0.016), rng.uniform(0.9, 1.3)
    b.add(_cylinder(pole_r, top - bh + _EMBED, 12), _translate(0, (top + bh - _EMBED) / 2, 0), "pole")

    joint_r = pole_r * rng.uniform(1.4, 2.0)
    j0 = np.array([0, top + joint_r * 0.5, 0])
    l1 = rng.uniform(0.3, 0.55)
    l2 = l1 if _chance(rng, 0.4) else rng.uniform(0.25, 0.45)  # equal segments reuse one rod template
    a1, a2 = rng.uniform(0.2, 1.2), rng.uniform(-0.9, 0.1)  # lift of each segment above horizontal
    j1 = j0 + l1 * np.array([0, np.sin(a1), np.cos(a1)])
    j2 = j1 + l2 * np.array([0, np.sin(a2), np.cos(a2)])
    b.add_copies(_sphere(joint_r), [_translate(*p) for p in (j0, j1, j2)], "joint")
    rod_r = pole_r * rng.uniform(0.5, 0.8)
    rods = {}
    for p, q in ((j0, j1), (j1, j2)):
        length = round(_dist(p, q), 9)
        b.add(rods.setdefault(length, _cylinder(rod_r, length, 12)), _between(p, q), "arm")

    hr, hh = rng.uniform(0.06, 0.11), rng.uniform(0.1, 0.18)
    top_r = rng.uniform(0.012, 0.02)
    s = np.linspace(0, 1, 5)
    curve = np.stack([top_r + (hr - top_r) * s ** rng.uniform(0.6, 1.5), hh * (1 - s)], 1)
    tilt = rng.uniform(0.2, 1.0)
    rot = _align_y((0, np.cos(tilt), -np.sin(tilt)))  # head axis points from its opening to the joint
    anchor = j2 - rot[:3, :3] @ np.array([0, hh + joint_r * 0.4, 0])
    b.add(_shell(curve[::-1], 0.004), _translate(*anchor) @ rot, "head")
    b.add(_cylinder(top_r + 0.002, 0.012, 16), _translate(*anchor) @ rot @ _translate(0, hh, 0), "head_cap")
    return b.finish()


FAMILIES = (
    Family("table_lamp", _lamp_table),
    Family("floor_lamp", _lamp_floor),
    Family("desk_lamp", _lamp_desk),
    Family("pendant", _lamp_pendant),
    Family("arc_lamp", _lamp_arc),
    Family("chandelier", _lamp_chandelier, 0.6),
    Family("gooseneck", _lamp_gooseneck, 0.8),
    Family("globe_lamp", _lamp_globe, 0.8),
    Family("swing_arm", _lamp_swing_arm, 0.6),
)
