"""Chairs as a free combination of slots: support x seat x back x arms, and extras (compose.Grammar).

Proportions follow real seating. Seat height, depth and width, back height and rake, and arm height
are the ranges of Panero and Zelnik, "Human Dimension and Interior Space" (Whitney, 1979), ch. 4
and 6 (dining and side chairs: seat 40-48 cm high, 38-46 cm deep, 40-56 cm wide, back rake 95-105
degrees, armrests 18-25 cm above the seat; lounge seating lower, deeper and more reclined), which
ANSI/BIFMA X5.1 (office chairs) brackets with a 40-51 cm seat height. Counter and bar stools sit at
61-69 and 74-84 cm, under 90 and 105 cm counters. Wooden leg sections of 2.5-5 cm and steel tubes
of 18-28 mm are those of common dining and cantilever chairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from .chair import _chair_back, _disc_or_tulip, _moulded_shell, _Seat
from .common import _EMBED, MAX_PARTS, _corner_legs, _leg_template, _rounded_box, _stretchers
from .compose import Grammar, Plan, budget
from .primitives import (_around, _between, _box, _chance, _cylinder, _dist, _frustum, _pick, _rotate,
                         _smooth_corners, _sphere, _torus, _translate, _tube, _X, _Y)

SUPPORTS = {"legs": 3.0, "pedestal": 1.2, "sled": 0.8, "cantilever": 0.7, "trestle": 0.6, "x_sides": 0.6, "block": 0.6}
SEATS = {"slab": 2.0, "rounded": 1.0, "round": 0.8, "shell": 0.7, "upholstered": 0.8, "frame_cushion": 0.8}
BACKS = {"none": 0.8, "slab": 1.5, "slats_v": 1.0, "slats_h": 1.0, "spindles": 0.8, "frame_panel": 1.0,
         "curved": 0.8, "ladder": 0.7}
ARMS = {"none": 3.0, "posts": 1.0, "sides": 0.6, "blocks": 0.5}
EXTRAS = {"stretchers": 0.35, "apron": 0.3, "headrest": 0.12, "cushion": 0.2}
_POSTED_BACKS = ("slats_v", "slats_h", "spindles", "frame_panel", "ladder")  # backs hung between two posts
_ARM_PARTS = {"none": 0, "posts": 4, "sides": 2, "blocks": 2}


@dataclass
class ChairSeat(_Seat):
    """The seat as the other slots see it: its size, its top, its underside, its outline."""

    round: bool = False
    shell: bool = False  # a moulded seat-and-back shell: supports go under its flat pan
    under: float = 0.0  # y of the underside where supports attach (the frame's, under a cushion)
    centre: float = 0.0  # y of the underside at the seat's centre (a column's top; the cushion's, in a frame)
    rim: float = 0.0  # a frame seat: the width of its rails, under which legs and side frames must stand
    corner: float = 0.0  # a rounded seat: the radius of its corners in plan (legs stand inside them)
    lift: Callable[[float], float] = lambda x: 0.0  # a shell's pan rises towards its sides

    def half_depth(self, x: float) -> float:
        """Half the seat's depth at lateral offset x (a round seat narrows towards its sides)."""
        if not self.round:
            return self.depth / 2
        r = self.width / 2
        return float(np.sqrt(max(r * r - x * x, 0.0)))


def fits(plan: Plan) -> bool:
    """Whether a plan can be built: the combinations no real chair has are redrawn."""
    support, seat, back, arms = plan["support"], plan["seat"], plan["back"], plan["arms"]
    if seat == "shell" and (back != "none" or support not in ("legs", "pedestal", "sled", "cantilever")
                            or arms in ("sides", "blocks")):
        return False  # a moulded shell is its own back, on a light frame
    if seat == "round" and (support not in ("legs", "pedestal", "block") or arms in ("sides", "blocks")):
        return False
    if arms == "blocks" and support not in ("legs", "block", "trestle"):
        return False
    if plan.has("stretchers") and support != "legs":
        return False
    if plan.has("apron") and (support != "legs" or seat in ("round", "shell")):
        return False
    if plan.has("headrest") and back not in ("slab", "frame_panel", "curved", "slats_v"):
        return False
    if plan.has("cushion") and seat not in ("slab", "rounded", "round"):
        return False
    return least_parts(plan) <= MAX_PARTS


_SEAT_PARTS = {"frame_cushion": 5}
_SUPPORT_MIN = {"legs": 4, "pedestal": 2, "sled": 2, "cantilever": 1, "trestle": 2, "x_sides": 4, "block": 1}
_EXTRA_PARTS = {"stretchers": 4, "apron": 4, "headrest": 1, "cushion": 1}
_BACK_MIN = {"none": 0, "slab": 1, "frame_panel": 3, "slats_v": 5, "slats_h": 5, "spindles": 6, "curved": 3,
             "ladder": 5}


def arm_parts(plan: Plan) -> int:
    return _ARM_PARTS[plan["arms"]] + (2 if plan["arms"] == "posts" and plan["back"] == "none" else 0)


def least_parts(plan: Plan) -> int:
    """The fewest parts a plan can be built with (each slot at its smallest)."""
    return (_SEAT_PARTS.get(plan["seat"], 1) + _SUPPORT_MIN[plan["support"]] + _BACK_MIN[plan["back"]]
            + arm_parts(plan) + sum(_EXTRA_PARTS[e] for e in plan.extras))


# -- seats --------------------------------------------------------------------------------------
def _rounded_slab(w: float, t: float, d: float, corner: float):
    """A slab with rounded corners in plan: the hull of four upright cylinders."""
    corner = min(corner, 0.45 * min(w, d))
    post = _cylinder(corner, t, 16).vertices
    inner = [(sx * (w / 2 - corner), 0.0, sz * (d / 2 - corner)) for sx in (-1, 1) for sz in (-1, 1)]
    return trimesh.convex.convex_hull(np.vstack([post + c for c in inner]))


def build_seat(b, rng, plan: Plan) -> ChairSeat:
    kind = plan["seat"]
    stool = plan["back"] == "none" and plan["arms"] == "none"
    lounge = kind in ("upholstered",) or plan["support"] == "block"
    if stool and _chance(rng, 0.5):
        top = rng.uniform(0.61, 0.84)  # counter and bar stools
    else:
        top = rng.uniform(0.36, 0.45) if lounge else rng.uniform(0.40, 0.48)
    width, depth = rng.uniform(0.40, 0.56), rng.uniform(0.38, 0.50)
    if kind == "round":
        r = rng.uniform(0.15, 0.22) if stool else rng.uniform(0.19, 0.25)
        t = rng.uniform(0.025, 0.06)
        tpl = _cylinder(r, t, 28) if _chance(rng, 0.6) else _frustum(r * 0.92, r, t, 28)
        b.add(tpl, _translate(0, top - t / 2, 0), "seat")
        return ChairSeat(2 * r, 2 * r, t, top, round=True, under=top - t, centre=top - t)
    if kind == "shell":
        t = rng.uniform(0.01, 0.018)
        shell, half_flat, lift = _moulded_shell(rng, top, t, width)
        b.add(shell, np.eye(4), "shell")
        return ChairSeat(width, 2 * half_flat, t, top, shell=True, under=top - t, centre=top - t, lift=lift)
    if kind == "frame_cushion":
        rail_h, rail_w = rng.uniform(0.035, 0.07), rng.uniform(0.02, 0.04)
        cush = rng.uniform(0.04, 0.1)
        frame_top = top - cush + _EMBED
        y = frame_top - rail_h / 2
        side = _box(rail_w, rail_h, depth)
        b.add_copies(side, [_translate(sx * (width / 2 - rail_w / 2), y, 0) for sx in (-1, 1)], "seat_rail")
        end = _box(width - 2 * rail_w + 2 * _EMBED, rail_h, rail_w)
        b.add_copies(end, [_translate(0, y, sz * (depth / 2 - rail_w / 2)) for sz in (-1, 1)], "seat_rail")
        # It rests on the rails: at most most of a rail's width short of the frame's outside on each side.
        pad = _rounded_box(np.array([width - rng.uniform(0.0, 1.4) * rail_w, cush, depth - rng.uniform(0.0, 1.4) * rail_w]),
                           min(cush * 0.4, 0.02))
        b.add(pad, _translate(0, top - cush / 2, 0), "cushion")
        return ChairSeat(width, depth, cush + rail_h - _EMBED, top, under=frame_top - rail_h, centre=top - cush,
                         rim=rail_w)
    if kind == "upholstered":
        t = rng.uniform(0.08, 0.16)
        tpl = _rounded_box(np.array([width, t, depth]), rng.uniform(0.01, 0.03))
    elif kind == "rounded":
        t = rng.uniform(0.025, 0.06)
        corner = min(rng.uniform(0.03, 0.12), 0.45 * min(width, depth))
        b.add(_rounded_slab(width, t, depth, corner), _translate(0, top - t / 2, 0), "seat")
        return ChairSeat(width, depth, t, top, under=top - t, centre=top - t, corner=corner)
    else:
        t = rng.uniform(0.02, 0.06)
        tpl = _box(width, t, depth)
    b.add(tpl, _translate(0, top - t / 2, 0), "seat")
    return ChairSeat(width, depth, t, top, under=top - t, centre=top - t)


# -- supports -----------------------------------------------------------------------------------
@dataclass
class Legs:
    axes: list  # (top, bottom) of each corner leg, in _CORNERS order (rectangular seats)
    x0: float
    z0: float
    half: float


def _legs(b, rng, seat: ChairSeat, room: int):
    style = _pick(rng, ("box", "round", "taper", "turned"))
    half = rng.uniform(0.012, 0.025)
    splay = rng.uniform(0.03, 0.12) if _chance(rng, 0.35) else 0.0
    if seat.round:
        n = 3 if _chance(rng, 0.35) else 4
        r_top = seat.width / 2 * rng.uniform(0.55, 0.8)
        top_y = seat.under + _EMBED + half * np.sin(splay) * 1.5
        top, bottom = np.array([r_top, top_y, 0]), np.array([r_top + top_y * np.tan(splay), 0, 0])
        spins = _around(n, rng.uniform(0, np.pi))
        b.add_copies(_leg_template(style, half, _dist(top, bottom)), [s @ _between(bottom, top) for s in spins], "leg")
        return Legs([], r_top, r_top, half)
    if seat.shell:  # legs under its flat pan
        x0 = seat.width / 2 * rng.uniform(0.3, 0.55)
        z0 = max(seat.depth / 2 * rng.uniform(0.5, 0.85) - half, 0.02)
        axes = _corner_legs(b, style, half, x0, z0, seat.under + seat.lift(x0) + _EMBED, rng.uniform(0.05, 0.15))
        return Legs(axes, x0, z0, half)
    inset = seat.rim / 2 - half if seat.rim else rng.uniform(0.0, 0.035)  # under a frame seat's rails
    inset = max(inset, 0.3 * seat.corner + 0.005) if seat.corner else inset  # inside a rounded corner
    x0, z0 = seat.width / 2 - inset - half, seat.depth / 2 - inset - half
    return Legs(_corner_legs(b, style, half, x0, z0, seat.under + _EMBED, splay), x0, z0, half)


def _pedestal(b, rng, seat: ChairSeat, room: int):
    col_r = rng.uniform(0.018, 0.032)
    y1 = seat.centre + _EMBED
    if room >= 4 and _chance(rng, 0.5):  # a mechanism plate under the seat
        mech_h = rng.uniform(0.02, 0.05)
        w = rng.uniform(0.1, 0.22)
        b.add(_box(w, mech_h, w * rng.uniform(0.8, 1.2)), _translate(0, y1 - mech_h / 2, 0), "mechanism")
        y1 -= mech_h - 2 * _EMBED
        room -= 1
    base = _pick(rng, ("star", "disc", "tulip")) if room >= 7 else _pick(rng, ("disc", "tulip"))
    if base == "star":
        n = int(rng.integers(4, 6))
        casters = room >= 2 + 2 * n and _chance(rng, 0.6)
        reach, spoke_h, spoke_w = rng.uniform(0.24, 0.34), rng.uniform(0.025, 0.045), rng.uniform(0.03, 0.05)
        caster_r = rng.uniform(0.022, 0.035)
        root_y = (2 * caster_r - _EMBED if casters else 0.0) + spoke_h / 2
        spins = _around(n, rng.uniform(0, np.pi))
        b.add_copies(_box(reach, spoke_h, spoke_w), [s @ _translate(reach / 2, root_y, 0) for s in spins], "spoke")
        if casters:
            # A wheel turns about a horizontal axis (trimesh's cylinder runs along z).
            wheel = (_sphere(caster_r) if _chance(rng, 0.4)
                     else trimesh.creation.cylinder(caster_r, rng.uniform(0.015, 0.025), sections=16))
            xc = reach - caster_r * 0.8
            b.add_copies(wheel, [s @ _translate(xc, caster_r, 0) for s in spins], "caster")
        y0 = root_y - _EMBED
        if _chance(rng, 0.6):
            hub_h = spoke_h * rng.uniform(1.2, 1.8)
            b.add(_cylinder(col_r * rng.uniform(1.7, 2.5), hub_h), _translate(0, root_y, 0), "hub")
    else:
        y0 = _disc_or_tulip(b, rng, base, col_r, 0.27, 28)
    b.add(_cylinder(col_r, y1 - y0, 20), _translate(0, (y0 + y1) / 2, 0), "column")


def _side_x(rng, seat: ChairSeat, r: float) -> float:
    """x of a side frame of half width r under the seat (under a frame seat's rails)."""
    return seat.width / 2 - (seat.rim / 2 if seat.rim else rng.uniform(0.0, 0.04) + r)


def _tube_rails(rng, seat: ChairSeat) -> tuple[float, float, float, float]:
    """(tube radius, x of the rails, y of their axes under the seat, z where they start at the back)
    of a bent-tube frame (the sled's and the cantilever's)."""
    r = rng.uniform(0.009, 0.014)
    x = _side_x(rng, seat, r)
    return r, x, seat.under + seat.lift(x) - r + _EMBED, -seat.depth / 2 + rng.uniform(0.01, 0.04)


def _sled(b, rng, seat: ChairSeat, room: int):
    """Two bent-tube side frames: a floor runner, front and rear uprights and a rail under the seat."""
    r, x, rail_y, z_back = _tube_rails(rng, seat)
    z_front = seat.depth / 2 - rng.uniform(0.02, 0.06)
    z_rear_floor, z_front_floor = z_back - rng.uniform(0.0, 0.08), z_front + rng.uniform(-0.02, 0.06)
    corners = [(0, rail_y, z_back + 0.05), (0, rail_y, z_back), (0, r, z_rear_floor), (0, r, z_front_floor),
               (0, rail_y, z_front), (0, rail_y, z_back + 0.04)]
    frame = _tube(_smooth_corners(corners, rng.uniform(0.03, 0.06)), r, 10)
    b.add_copies(frame, [_translate(sx * x, 0, 0) for sx in (-1, 1)], "frame")
    if room >= 1 and _chance(rng, 0.5):
        z = _pick(rng, (z_rear_floor + 0.02, z_front_floor - 0.02))
        b.add(_cylinder(r * 0.8, 2 * x, 12), _between((-x, r, z), (x, r, z)), "stretcher")


def _cantilever(b, rng, seat: ChairSeat, room: int):
    """One bent tube: seat rails, the front bend down to the floor, and a runner joined at the back."""
    r, x, rail_y, z_back = _tube_rails(rng, seat)
    z_front = seat.depth / 2 - rng.uniform(0.0, 0.05)
    z_foot, z_runner = z_front + rng.uniform(-0.03, 0.06), -seat.depth / 2 + rng.uniform(-0.05, 0.08)
    half_path = [(rail_y, z_back), (rail_y, z_front), (r, z_foot), (r, z_runner)]
    path = [(-x, y, z) for y, z in half_path] + [(x, y, z) for y, z in half_path[::-1]]
    b.add(_tube(_smooth_corners(path, rng.uniform(0.04, 0.08), 2), r, 10), np.eye(4), "frame")


def _trestle(b, rng, seat: ChairSeat, room: int):
    """Two side boards from the floor to the seat, often a stretcher between them."""
    t = rng.uniform(0.018, 0.04)
    x = _side_x(rng, seat, t / 2)
    h = seat.under + _EMBED
    depth = seat.depth * rng.uniform(0.7, 1.0)
    board = _box(t, h, depth)
    b.add_copies(board, [_translate(sx * x, h / 2, 0) for sx in (-1, 1)], "side")
    if room >= 1 and _chance(rng, 0.6):
        sh, sd = rng.uniform(0.03, 0.08), rng.uniform(0.02, 0.04)
        y = h * rng.uniform(0.15, 0.5)
        b.add(_box(2 * x, sh, sd), _translate(0, y, rng.uniform(-0.3, 0.3) * depth), "stretcher")


def _x_sides(b, rng, seat: ChairSeat, room: int):
    """Each side two straight bars crossing in an X, from the floor to the seat's underside."""
    s = rng.uniform(0.02, 0.035)
    x = _side_x(rng, seat, s / 2)
    top_y = seat.under + _EMBED
    zf, zr = seat.depth / 2 * rng.uniform(0.6, 0.95), -seat.depth / 2 * rng.uniform(0.6, 0.95)
    spread = rng.uniform(1.0, 1.25)
    bar = _box(s, _dist((0, 0, zf * spread), (0, top_y, zr)), s)
    ends = [((0, 0, zf * spread), (0, top_y, zr)), ((0, 0, zr * spread), (0, top_y, zf))]
    b.add_copies(bar, [_translate(sx * x, 0, 0) @ _between(p, q) for sx in (-1, 1) for p, q in ends], "leg")
    if room >= 1 and _chance(rng, 0.5):
        b.add(_cylinder(s * 0.4, 2 * x, 12), _between((-x, top_y / 2, (zf + zr) / 2), (x, top_y / 2, (zf + zr) / 2)),
              "stretcher")


def _block(b, rng, seat: ChairSeat, room: int):
    h = seat.under + _EMBED
    if seat.round:
        r = seat.width / 2 * rng.uniform(0.6, 0.95)
        b.add(_cylinder(r, h, 28), _translate(0, h / 2, 0), "base")
        return
    inset = seat.rim / 2 if seat.rim else rng.uniform(0.0, 0.05)  # a frame seat rests on it by its rails
    b.add(_rounded_box(np.array([seat.width - 2 * inset, h, seat.depth - 2 * inset]), rng.uniform(0.005, 0.02)),
          _translate(0, h / 2, 0), "base")


SUPPORT_BUILDERS = {"legs": _legs, "pedestal": _pedestal, "sled": _sled, "cantilever": _cantilever,
                    "trestle": _trestle, "x_sides": _x_sides, "block": _block}


# -- backs --------------------------------------------------------------------------------------
@dataclass
class Back:
    """Where the back stands, for the arms and the headrest: its frame, posts and top."""

    frame: np.ndarray  # back frame: origin at the seat's top at the back, +y up the (leaning) back
    tilt: float
    z: float  # z of the frame's origin
    post_x: float  # x of the posts' axes (0: no posts)
    post_half: float
    top: float  # the back's top, in the frame's y
    width: float  # the back's width at its top


def _band(path_x: np.ndarray, bow: float, height: float, thick: float):
    """A curved band across x: bowed back by `bow` at the middle, `height` tall, `thick` deep."""
    half = path_x.max()
    path = np.stack([path_x, np.zeros_like(path_x), -bow * (1 - (path_x / half) ** 2)], 1)
    return _tube(path, thick / 2, 8, up=_Y, aspect=height / thick)


def build_back(b, rng, seat: ChairSeat, plan: Plan, room: int) -> Back | None:
    kind = plan["back"]
    if kind == "none":
        return None
    lounge = plan["seat"] == "upholstered" or plan["support"] == "block"
    tilt = rng.uniform(0.1, 0.35) if lounge else rng.uniform(0.05, 0.26)
    tall = plan.has("headrest") or _chance(rng, 0.12)
    height = rng.uniform(0.55, 0.75) if tall else rng.uniform(0.30, 0.55)
    if seat.top > 0.55:  # a stool's back is low
        height = rng.uniform(0.2, 0.35)
    post_half = rng.uniform(0.012, 0.022)
    if seat.round:
        post_x = seat.width / 2 * rng.uniform(0.45, 0.7)
    else:
        post_x = seat.width / 2 - rng.uniform(0.0, 0.035) - post_half
    z = -seat.half_depth(post_x) + post_half + rng.uniform(0.0, 0.02)
    frame = _translate(0, seat.top, z) @ _rotate(-tilt, _X)
    proxy = _Seat(2 * (post_x + post_half) if seat.round else seat.width, seat.depth, seat.thick, seat.top)
    if kind in ("slab", "frame_panel", "slats_v", "slats_h", "spindles"):
        style = {"slab": "panel", "frame_panel": "posts_panel"}.get(kind, kind)
        full = plan["arms"] != "none"
        _chair_back(b, rng, proxy, style, post_x, z, post_half, height, tilt, full_width=full, budget=room)
        width = proxy.width if kind == "slab" else 2 * (post_x + post_half)
        return Back(frame, tilt, z, post_x if kind != "slab" else 0.0, post_half, height, width)
    posts = kind == "ladder" or _chance(rng, 0.6)
    if posts:
        bottom = -seat.thick * 0.6
        post = _box(2 * post_half, height - bottom, 2 * post_half * rng.uniform(1.0, 1.4)) if _chance(rng, 0.6) \
            else _cylinder(post_half, height - bottom)
        b.add_copies(post, [frame @ _translate(sx * post_x, (height + bottom) / 2, 0) for sx in (-1, 1)], "back_post")
    xs = np.linspace(-post_x, post_x, 9)
    if kind == "curved":
        h = height * rng.uniform(0.45, 0.85) if posts else height
        t, bow = rng.uniform(0.012, 0.03), rng.uniform(0.02, 0.08)
        edge = (post_x + post_half * 0.5) if posts else post_x
        band = _band(np.linspace(-edge, edge, 11), bow, h, t)
        low = height - h if posts else -(_EMBED + t)
        shift = bow * (1 - (post_x / edge) ** 2) if posts else 0.0  # centred on the posts where it meets them
        b.add(band, frame @ _translate(0, low + h / 2, shift), "back")
        return Back(frame, tilt, z, post_x if posts else 0.0, post_half, height if posts else low + h, 2 * edge)
    # ladder: bowed horizontal slats between the posts
    n = max(min(int(rng.integers(3, 6)), room - 2), 1)
    slat_h, slat_t, bow = rng.uniform(0.04, 0.07), rng.uniform(0.01, 0.018), rng.uniform(0.0, 0.04)
    y_lo, y_hi = height * rng.uniform(0.3, 0.45), height - slat_h / 2 - rng.uniform(0.0, 0.03)
    slat = _band(xs, max(bow, 1e-4), slat_h, slat_t)
    for y in np.linspace(y_lo, y_hi, n):
        b.add(slat, frame @ _translate(0, y, 0), "back_slat")
    return Back(frame, tilt, z, post_x, post_half, height, 2 * (post_x + post_half))


# -- arms ---------------------------------------------------------------------------------------
def build_arms(b, rng, seat: ChairSeat, back: Back | None, plan: Plan) -> None:
    kind = plan["arms"]
    if kind == "none":
        return
    arm_y = seat.top + rng.uniform(0.18, 0.25)
    if back is not None:
        arm_y = min(arm_y, seat.top + back.top * np.cos(back.tilt) - 0.05)
    if kind in ("sides", "blocks"):
        block = kind == "blocks"
        w = rng.uniform(0.08, 0.18) if block else rng.uniform(0.02, 0.05)
        y0 = 0.0 if block else max(seat.under - rng.uniform(0.0, 0.1), 0.08)
        d = seat.depth * (rng.uniform(0.9, 1.05) if block else rng.uniform(0.8, 1.0))
        tpl = (_rounded_box(np.array([w, arm_y - y0, d]), rng.uniform(0.01, 0.03)) if block
               else _box(w, arm_y - y0, d))
        x = seat.width / 2 + w / 2 - _EMBED
        b.add_copies(tpl, [_translate(sx * x, (arm_y + y0) / 2, 0) for sx in (-1, 1)], "arm")
        return
    arm_w, arm_t = rng.uniform(0.035, 0.07), rng.uniform(0.02, 0.04)
    posted = back is not None and back.post_x > 0
    x = back.post_x if posted else seat.width / 2 - arm_w / 2
    if seat.round:
        x = min(x, seat.width / 2 * 0.7)
    half_d = seat.half_depth(x)
    if back is not None:
        z_rear = back.z - (arm_y - seat.top) * np.tan(back.tilt)
    else:
        z_rear = -half_d + rng.uniform(0.02, 0.05)
    z_front = half_d + rng.uniform(-0.04, 0.03)
    b.add_copies(_box(arm_w, arm_t, z_front - z_rear), [_translate(sx * x, arm_y, (z_front + z_rear) / 2)
                                                         for sx in (-1, 1)], "arm")
    sup_half = rng.uniform(0.01, 0.02)
    y0, y1 = seat.top - 2 * _EMBED, arm_y - arm_t / 2 + _EMBED
    sup = _box(2 * sup_half, y1 - y0, 2 * sup_half) if _chance(rng, 0.5) else _cylinder(sup_half, y1 - y0, 12)
    zs = [min(z_front - rng.uniform(0.02, 0.07) - sup_half, half_d - sup_half - 0.005)]
    if back is None:
        zs.append(z_rear + sup_half + 0.01)
    b.add_copies(sup, [_translate(sx * x, (y0 + y1) / 2, z) for z in zs for sx in (-1, 1)], "arm_support")


# -- extras -------------------------------------------------------------------------------------
def _apron(b, rng, seat: ChairSeat, legs: Legs) -> None:
    h, t = rng.uniform(0.04, 0.09), rng.uniform(0.015, 0.025)
    y = seat.under - h / 2 + _EMBED
    x0, z0, half = legs.x0, legs.z0, legs.half
    front = _box(2 * x0, h, t)
    b.add_copies(front, [_translate(0, y, sz * (z0 + half - t / 2)) for sz in (-1, 1)], "apron")
    side = _box(t, h, 2 * z0)
    b.add_copies(side, [_translate(sx * (x0 + half - t / 2), y, 0) for sx in (-1, 1)], "apron")


def _leg_rings(b, rng, seat: ChairSeat, legs: Legs) -> None:
    """Stretchers: between the four corner legs (a box or an H), or a ring on a round seat's legs."""
    if legs.axes:
        y = legs.axes[0][0][1] * rng.uniform(0.15, 0.4)
        _stretchers(b, legs.axes, y, legs.half * rng.uniform(0.45, 0.7), _pick(rng, ("box", "H")))
        return
    y = (seat.under + _EMBED) * rng.uniform(0.25, 0.4)
    b.add(_torus(legs.x0, legs.half * rng.uniform(0.5, 0.8)), _translate(0, y, 0), "footrest")


def _headrest(b, rng, back: Back) -> None:
    h, t = rng.uniform(0.1, 0.18), rng.uniform(0.04, 0.09)
    w = max(back.width, rng.uniform(0.25, 0.4))
    b.add(_rounded_box(np.array([w, h, t]), min(t * 0.4, 0.02)), back.frame @ _translate(0, back.top + h / 2 - _EMBED, 0),
          "headrest")


def _cushion(b, rng, seat: ChairSeat) -> None:
    t = rng.uniform(0.04, 0.08)
    if seat.round:
        tpl = _cylinder(seat.width / 2 * rng.uniform(0.85, 0.97), t, 28)
    else:
        tpl = _rounded_box(np.array([seat.width * rng.uniform(0.85, 0.98), t, seat.depth * rng.uniform(0.85, 0.98)]),
                           min(t * 0.4, 0.02))
    b.add(tpl, _translate(0, seat.top + t / 2 - _EMBED, 0), "cushion")


def build(b, rng, plan: Plan) -> None:
    """Seat, support, extras, back, arms: each slot gets what is left of the 20-part budget."""
    seat = build_seat(b, rng, plan)
    arms = arm_parts(plan)
    extras = sum(_EXTRA_PARTS[e] for e in plan.extras)
    legs = SUPPORT_BUILDERS[plan["support"]](b, rng, seat, budget(b, arms + extras + _BACK_MIN[plan["back"]]))
    if plan.has("cushion"):
        _cushion(b, rng, seat)  # the back and arms stand on the seat itself; the cushion rests between them
    if plan.has("stretchers"):
        _leg_rings(b, rng, seat, legs)
    if plan.has("apron"):
        _apron(b, rng, seat, legs)
    back = build_back(b, rng, seat, plan, budget(b, arms + plan.has("headrest")))
    if plan.has("headrest") and back is not None:
        _headrest(b, rng, back)
    build_arms(b, rng, seat, back, plan)


GRAMMAR = Grammar("chair", {"support": SUPPORTS, "seat": SEATS, "back": BACKS, "arms": ARMS}, EXTRAS, fits, build)
