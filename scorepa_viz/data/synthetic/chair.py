"""Chair families: legged chairs with panel, slat and spindle backs, armchairs, swivel chairs,
bent-tube sled and cantilever chairs, stools.

Each family builder takes a `_Builder` and a numpy Generator and returns `b.finish()`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .common import (Family, _Builder, _corner_legs, _EMBED, _leg_template, MAX_PARTS, _rails_between, _stretchers)
from .primitives import (_align_y, _around, _between, _box, _chance, _cylinder, _dist, _frustum, _lerp,
                         _pick, _revolved, _rotate, _slab, _smooth_corners, _sphere, _torus, _translate,
                         _tube, _X, _Y, _Z)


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


def _moulded_shell(rng, seat_top: float, thick: float, width: float):
    """A moulded seat-and-back shell, and the half length of its flat pan (centred on z = 0).

    The side profile rolls down at the front (waterfall), runs flat, bends up into a leaning back;
    the side edges curl up (a bucket) more towards the outside, symmetric in x.
    """
    back_w = width * rng.uniform(0.85, 1.15)
    flat = rng.uniform(0.22, 0.32)
    bend = rng.uniform(0.05, 0.12)
    drop = rng.uniform(0.02, 0.05)
    height, tilt = rng.uniform(0.30, 0.45), rng.uniform(0.1, 0.3)
    curl = rng.uniform(0.0, 0.05)
    z_front, z_rear = flat / 2 + drop, -flat / 2 - bend
    corners = [(0, seat_top - drop, z_front + 0.2 * drop), (0, seat_top, z_front), (0, seat_top, z_rear),
               (0, seat_top + height * np.cos(tilt), z_rear - height * np.sin(tilt))]
    path = _smooth_corners(corners, bend, 4)
    on_pan = np.abs(path[:, 1] - seat_top) < 1e-12
    shift = (path[on_pan, 2].max() + path[on_pan, 2].min()) / 2
    path[:, 2] -= shift
    half_flat = (path[on_pan, 2].max() - path[on_pan, 2].min()) / 2

    tangent = np.gradient(path, axis=0)
    normal = np.stack([np.zeros(len(path)), -tangent[:, 2], tangent[:, 1]], 1)  # up on the pan, forward on the back
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    rise = np.clip((path[:, 1] - seat_top) / (corners[-1][1] - seat_top), 0.0, 1.0)
    half_w = (width + (back_w - width) * rise) / 2
    s = np.linspace(-1.0, 1.0, 9)
    grid = path[:, None, :] + curl * (s**4)[None, :, None] * normal[:, None, :]
    grid[:, :, 0] = half_w[:, None] * s[None, :]
    shell = _slab(grid, np.broadcast_to(-thick * normal[:, None, :], grid.shape))
    return shell, half_flat, lambda x: curl * (2 * abs(x) / width) ** 4  # lift of the pan at x


def _disc_or_tulip(b: _Builder, rng, base: str, col_r: float, r_max: float, sections: int) -> float:
    """A pedestal's foot, a flat disc or a flared tulip, for a column of radius col_r; returns the
    height the column starts at."""
    r, h = rng.uniform(0.18, r_max), rng.uniform(0.012, 0.03)
    if base == "disc":
        b.add(_cylinder(r, h, sections), _translate(0, h / 2, 0), "base")
    else:
        h *= 3
        b.add(_revolved([(0, 0), (r, 0), (r * 0.9, h * 0.25), (col_r * 1.6, h), (0, h)], 24), np.eye(4), "base")
    return h - _EMBED


def _chair_shell(b, rng):
    """Moulded plastic or plywood shell (seat and back in one part) on four splayed legs or a pedestal."""
    seat_top, thick, width = rng.uniform(0.40, 0.48), rng.uniform(0.01, 0.018), rng.uniform(0.40, 0.52)
    shell, half_flat, lift = _moulded_shell(rng, seat_top, thick, width)
    b.add(shell, np.eye(4), "shell")
    under = seat_top - thick  # underside of the flat pan at x = 0
    if _chance(rng, 0.65):
        style, half = _pick(rng, ("round", "taper", "box")), rng.uniform(0.01, 0.02)
        x0 = width / 2 * rng.uniform(0.3, 0.55)
        z0 = max(half_flat * rng.uniform(0.5, 0.85) - half, 0.02)
        axes = _corner_legs(b, style, half, x0, z0, under + lift(x0) + _EMBED, rng.uniform(0.05, 0.15))
        if _chance(rng, 0.45):
            y = axes[0][0][1] * rng.uniform(0.2, 0.45)
            _stretchers(b, axes, y, half * rng.uniform(0.45, 0.7), _pick(rng, ("box", "H")))
        return b.finish()

    # Pedestal: a column on a disc, a flared tulip foot or a star of feet.
    col_r = rng.uniform(0.02, 0.035)
    base = _pick(rng, ("disc", "tulip", "star"))
    if base == "star":
        n, reach = int(rng.integers(4, 6)), rng.uniform(0.2, 0.3)
        fh, fw = rng.uniform(0.02, 0.04), rng.uniform(0.03, 0.05)
        foot = _box(reach, fh, fw)
        b.add_copies(foot, [s @ _translate(reach / 2, fh / 2, 0) for s in _around(n, rng.uniform(0, np.pi))], "foot")
        y0 = fh - _EMBED
    else:
        y0 = _disc_or_tulip(b, rng, base, col_r, 0.26, 24)
    y1 = under + _EMBED
    if _chance(rng, 0.5):
        plate_h = rng.uniform(0.01, 0.02)
        plate = _cylinder(rng.uniform(0.06, 0.1), plate_h, 24)
        b.add(plate, _translate(0, under - plate_h / 2 + _EMBED, 0), "mechanism")
        y1 = under - plate_h + 2 * _EMBED
    b.add(_cylinder(col_r, y1 - y0, 20), _translate(0, (y0 + y1) / 2, 0), "column")
    return b.finish()


def _chair_folding(b, rng):
    """Folding chair: each side a bent tube that is front leg and back post, straight rear legs
    crossing it, a panel or slatted seat, a back between the posts, rods between the feet."""
    width, depth = rng.uniform(0.38, 0.48), rng.uniform(0.36, 0.44)
    seat_top, r = rng.uniform(0.42, 0.48), rng.uniform(0.009, 0.014)
    x_side = width / 2 + r - _EMBED  # the tubes run just outside the seat, which reaches into them
    if _chance(rng, 0.4):
        rail_h, rail_w, slat_t = rng.uniform(0.02, 0.035), rng.uniform(0.02, 0.035), rng.uniform(0.012, 0.02)
        rail_top = seat_top - slat_t + _EMBED
        under, mid_y = rail_top - rail_h, rail_top - rail_h / 2
        rail = _box(rail_w, rail_h, depth)
        b.add_copies(rail, [_translate(sx * (width / 2 - rail_w / 2), mid_y, 0) for sx in (-1, 1)], "seat_rail")
        n, gap = int(rng.integers(3, 7)), rng.uniform(0.005, 0.02)
        slat_d = (depth - (n - 1) * gap) / n
        zs = -depth / 2 + slat_d / 2 + np.arange(n) * (slat_d + gap)
        b.add_copies(_box(width, slat_t, slat_d), [_translate(0, seat_top - slat_t / 2, z) for z in zs], "seat_slat")
    else:
        t = rng.uniform(0.012, 0.03)
        b.add(_box(width, t, depth), _translate(0, seat_top - t / 2, 0), "seat")
        under, mid_y = seat_top - t, seat_top - t / 2

    height, tilt = rng.uniform(0.35, 0.5), rng.uniform(0.12, 0.3)
    knee = np.array([0, mid_y, depth * rng.uniform(-0.15, 0.2)])  # where the tube passes the seat
    foot = np.array([0, r, depth / 2 + rng.uniform(0.0, 0.1)])
    top = knee + np.array([0, seat_top + height - mid_y, -(seat_top + height - mid_y) * np.tan(tilt)])
    frame = _tube(_smooth_corners([foot, knee, top], rng.uniform(0.03, 0.1)), r, 10)
    b.add_copies(frame, [_translate(sx * x_side, 0, 0) for sx in (-1, 1)], "frame")

    x_rear = x_side - 2 * r + _EMBED  # just inside the frame tubes, touching them where they cross
    rear_top = np.array([0, under - r + _EMBED, depth * rng.uniform(0.05, 0.35)])
    rear_foot = np.array([0, r, -depth / 2 - rng.uniform(0.02, 0.12)])
    leg = _cylinder(r, _dist(rear_foot, rear_top), 10)
    b.add_copies(leg, [_translate(sx * x_rear, 0, 0) @ _between(rear_foot, rear_top) for sx in (-1, 1)], "leg")
    _tube_back(b, rng, knee, top, x_side)

    for x, (p, q), p_rod in ((x_side, (foot, knee), 0.7), (x_rear, (rear_foot, rear_top), 0.8)):
        if _chance(rng, p_rod):
            y = rng.uniform(0.06, 0.18)
            z = _lerp(p, q, (y - p[1]) / (q[1] - p[1]))[2]
            b.add(_cylinder(r * 0.8, 2 * x, 10), _between((-x, y, z), (x, y, z)), "stretcher")
    return b.finish()


def _chair_ladder_back(b, rng):
    """Ladder-back chair: rear legs run on as tall back posts with three to five horizontal slats,
    front legs set a little wider than the posts, rungs between the legs, sometimes finials."""
    seat = _seat(b, rng, height=(0.40, 0.48), thick=(0.02, 0.06))
    style, half = _pick(rng, ("round", "turned", "taper", "box")), rng.uniform(0.014, 0.022)
    post_r = rng.uniform(0.012, 0.02)
    x_front = seat.width / 2 - rng.uniform(0.0, 0.03) - half
    z_front = seat.depth / 2 - rng.uniform(0.0, 0.03) - half
    x_post = x_front - rng.uniform(0.0, 0.04)  # seats are often a little wider at the front
    z_post = -seat.depth / 2 + post_r + rng.uniform(0.0, 0.02)
    front = _leg_template(style, half, seat.bottom + _EMBED)
    b.add_copies(front, [_translate(sx * x_front, (seat.bottom + _EMBED) / 2, z_front) for sx in (-1, 1)], "leg")

    height, tilt = rng.uniform(0.5, 0.75), rng.uniform(0.05, 0.2)
    z_foot = z_post - rng.uniform(0.0, 0.04)
    z_top = z_post - height * np.tan(tilt)
    corners = [(0, 0, z_foot), (0, seat.top, z_post), (0, seat.top + height, z_top)]
    post = _tube(_smooth_corners(corners, 0.04, 3), post_r, 12)
    b.add_copies(post, [_translate(sx * x_post, 0, 0) for sx in (-1, 1)], "back_post")

    def post_z(y: float) -> float:  # z of the post axis at height y (away from the bend)
        (_, y0, z0), (_, y1, z1) = (corners[0], corners[1]) if y < seat.top else (corners[1], corners[2])
        return z0 + (y - y0) / (y1 - y0) * (z1 - z0)

    n = int(rng.integers(3, 6))
    y_lo, y_hi = seat.top + height * rng.uniform(0.3, 0.45), seat.top + height - rng.uniform(0.03, 0.06)
    slat_h, slat_t, bow = rng.uniform(0.04, 0.07), rng.uniform(0.01, 0.018), rng.uniform(0.0, 0.04)
    xs = np.linspace(-x_post, x_post, 9)
    path = np.stack([xs, np.zeros_like(xs), -bow * (1 - (xs / x_post) ** 2)], 1)
    graded = _chance(rng, 0.5)  # slats growing towards the top, as on many country chairs
    same = _tube(path, slat_t / 2, 8, up=_Y, aspect=slat_h / slat_t)
    for k, y in enumerate(np.linspace(y_lo, y_hi, n)):
        h = slat_h * (0.7 + 0.3 * k / (n - 1)) if graded else slat_h
        tpl = _tube(path, slat_t / 2, 8, up=_Y, aspect=h / slat_t) if graded else same
        b.add(tpl, _translate(0, y, post_z(y)), "back_slat")
    if _chance(rng, 0.6):
        knob_r = post_r * rng.uniform(1.1, 1.5)
        axis = np.subtract(corners[2], corners[1]) / np.linalg.norm(np.subtract(corners[2], corners[1]))
        tip = np.array(corners[2]) + axis * knob_r * 0.6
        b.add_copies(_sphere(knob_r), [_translate(sx * x_post + tip[0], tip[1], tip[2]) for sx in (-1, 1)], "finial")

    rung_r = half * rng.uniform(0.5, 0.7)
    for y in np.sort(rng.uniform(0.1, 0.3, int(rng.integers(1, 3)))):  # side rungs, front leg to post
        p, q = np.array([x_front, y, z_front]), np.array([x_post, y, post_z(y)])
        tpl = _cylinder(rung_r, _dist(p, q), 10)
        b.add_copies(tpl, [_between(p * (sx, 1, 1), q * (sx, 1, 1)) for sx in (-1, 1)], "stretcher")
    front_rung = _cylinder(rung_r, 2 * x_front, 10)
    for y in rng.uniform(0.12, 0.32, int(rng.integers(1, 3))):
        b.add(front_rung, _between((-x_front, y, z_front), (x_front, y, z_front)), "stretcher")
    if _chance(rng, 0.5):
        y = rng.uniform(0.1, 0.3)
        b.add(_cylinder(rung_r, 2 * x_post, 10), _between((-x_post, y, post_z(y)), (x_post, y, post_z(y))), "stretcher")
    return b.finish()


def _chair_bar_stool(b, rng):
    """Bar stool: a tall seat with a ring footrest, on splayed legs or on a column and a disc;
    sometimes a low curved back on two posts."""
    height, thick = rng.uniform(0.62, 0.82), rng.uniform(0.03, 0.07)
    size, square = rng.uniform(0.16, 0.22), _chance(rng, 0.3)
    if square:
        seat = _box(2 * size, thick, 2 * size)
    else:
        seat = _cylinder(size, thick, 24) if _chance(rng, 0.6) else _frustum(size * 0.9, size, thick, 24)
    b.add(seat, _translate(0, height - thick / 2, 0), "seat")

    if _chance(rng, 0.6):
        n = 4 if square else int(rng.integers(3, 5))
        style = _pick(rng, ("round", "taper", "box", "turned"))
        half, splay = rng.uniform(0.012, 0.02), rng.uniform(0.04, 0.16)
        top_y = height - thick + _EMBED + half * np.sin(splay) * 1.5
        r_top = size * (rng.uniform(0.65, 0.85) * np.sqrt(2) if square else rng.uniform(0.55, 0.8))
        top, bottom = np.array([r_top, top_y, 0]), np.array([r_top + top_y * np.tan(splay), 0, 0])
        spins = _around(n, np.pi / 4 if square else rng.uniform(0, np.pi))
        b.add_copies(_leg_template(style, half, _dist(top, bottom)), [s @ _between(bottom, top) for s in spins], "leg")
        rod_r = half * rng.uniform(0.5, 0.8)
        for y in (top_y * rng.uniform(0.25, 0.4), top_y * rng.uniform(0.08, 0.15))[: 1 + _chance(rng, 0.3)]:
            b.add(_torus(_lerp(bottom, top, y / top_y)[0], rod_r), _translate(0, y, 0), "footrest")
    else:
        col_r, base_r, base_h = rng.uniform(0.02, 0.035), rng.uniform(0.18, 0.25), rng.uniform(0.012, 0.03)
        b.add(_cylinder(base_r, base_h, 24), _translate(0, base_h / 2, 0), "base")
        y1 = height - thick + _EMBED
        if _chance(rng, 0.5):
            mech_h = rng.uniform(0.02, 0.04)
            b.add(_cylinder(size * rng.uniform(0.35, 0.6), mech_h, 20), _translate(0, y1 - mech_h / 2, 0), "mechanism")
            y1 -= mech_h - _EMBED
        y0 = base_h - _EMBED
        b.add(_cylinder(col_r, y1 - y0, 20), _translate(0, (y0 + y1) / 2, 0), "column")
        ring_r, rod_r, y = rng.uniform(0.15, 0.21), rng.uniform(0.006, 0.011), rng.uniform(0.22, 0.35)
        b.add(_torus(ring_r, rod_r), _translate(0, y, 0), "footrest")
        a, c = np.array([col_r * 0.5, y, 0]), np.array([ring_r, y, 0])
        bracket = _cylinder(rod_r * 0.9, _dist(a, c), 10)
        n = int(rng.integers(2, 5))
        b.add_copies(bracket, [s @ _between(a, c) for s in _around(n, rng.uniform(0, np.pi))], "footrest_support")

    if _chance(rng, 0.35):
        post_x, band_x = size * rng.uniform(0.35, 0.55), size * rng.uniform(0.6, 0.9)
        z_band, bow = -size * 0.7, size * rng.uniform(0.0, 0.15)
        band_h, band_t, rise = rng.uniform(0.05, 0.1), rng.uniform(0.012, 0.02), rng.uniform(0.15, 0.28)
        xs = np.linspace(-band_x, band_x, 9)
        path = np.stack([xs, np.zeros_like(xs), z_band - bow * (1 - (xs / band_x) ** 2)], 1)
        b.add(_tube(path, band_t / 2, 8, up=_Y, aspect=band_h / band_t), _translate(0, height + rise, 0), "back")
        z_post = z_band - bow * (1 - (post_x / band_x) ** 2)
        y0, y1 = height - thick * 0.5, height + rise
        post = _cylinder(rng.uniform(0.008, 0.013), y1 - y0, 12)
        b.add_copies(post, [_translate(sx * post_x, (y0 + y1) / 2, z_post) for sx in (-1, 1)], "back_post")
    return b.finish()


FAMILIES = (
    Family("four_leg", _chair_four_leg),
    Family("slatted_back", _chair_slatted_back),
    Family("spindle_back", _chair_spindle_back),
    Family("armchair", _chair_armchair),
    Family("swivel", _chair_swivel),
    Family("sled", _chair_sled),
    Family("cantilever", _chair_cantilever),
    Family("stool", _chair_stool),
    Family("club", _club_chair, 0.5),
    Family("shell", _chair_shell),
    Family("folding", _chair_folding, 0.6),
    Family("ladder_back", _chair_ladder_back, 0.8),
    Family("bar_stool", _chair_bar_stool, 0.7),
)
