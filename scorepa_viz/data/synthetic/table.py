"""Table families: four-leg, apron, shelf, pedestal, trestle and desk tables.

Each family builder takes a `_Builder` and a numpy Generator and returns `b.finish()`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .common import (Family, _Builder, _corner_legs, _CORNERS, _EMBED, _leg_template, MAX_PARTS, _rounded_box,
                     _stretchers)
from .primitives import (_around, _axis_at, _between, _box, _chance, _cylinder, _dist, _lerp, _pick, _revolved,
                         _rotate, _translate, _Y)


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


def _aprons(b: _Builder, rng, top: _Top, x0, z0, half, label="apron", height=(0.05, 0.12)):
    """Four aprons under the top between the leg tops; returns their height and thickness."""
    h, t = rng.uniform(*height), rng.uniform(0.015, 0.025)
    y = top.bottom - h / 2 + _EMBED
    xa, za = x0 + half - t / 2, z0 + half - t / 2  # nearly flush with the legs' outer faces
    long_ = _box(2 * x0, h, t)
    b.add_copies(long_, [_translate(0, y, sz * za) for sz in (-1, 1)], label)
    short = _box(t, h, 2 * z0)
    b.add_copies(short, [_translate(sx * xa, y, 0) for sx in (-1, 1)], label)
    return h, t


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
    _pedestal_under(b, rng, top)
    return b.finish()


def _pedestal_under(b: _Builder, rng, top: _Top) -> None:
    """A column under the top's centre on a disc, a dome or three or four feet (the compositional
    generator's pedestal too)."""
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


def _table_trestle(b, rng):
    top = _table_top(b, rng, round_p=0.0, width=(1.0, 2.0), height=(0.65, 0.78))
    _trestle_under(b, rng, top)
    return b.finish()


def _trestle_under(b: _Builder, rng, top: _Top) -> None:
    """Two trestle ends (a foot, an upright and a cleat, or crossed X legs) and a stretcher between them."""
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


def _table_coffee(b, rng):
    """Low coffee table with a shelf under the top: on four legs (a board or slats on rails) or
    between two end panels."""
    top = _table_top(b, rng, round_p=0.3, height=(0.3, 0.48), width=(0.8, 1.4))
    if not top.round and _chance(rng, 0.3):
        pt, inset = rng.uniform(0.02, 0.05), rng.uniform(0.0, 0.12)
        x_panel = top.width / 2 - inset - pt / 2
        panel = _box(pt, top.bottom + _EMBED, top.depth * rng.uniform(0.8, 1.0))
        b.add_copies(panel, [_translate(sx * x_panel, (top.bottom + _EMBED) / 2, 0) for sx in (-1, 1)], "side_panel")
        board = _box(2 * (x_panel - pt / 2 + _EMBED), rng.uniform(0.015, 0.03), top.depth * rng.uniform(0.6, 0.85))
        b.add(board, _translate(0, top.bottom * rng.uniform(0.1, 0.4), 0), "shelf")
        return b.finish()

    axes, x0, z0, half = _table_legs(b, rng, top, inset=(0.02, 0.12), splay_p=0.4)
    y = top.bottom * rng.uniform(0.15, 0.4)
    px, _, pz = _axis_at(axes[0], y)  # the front-right leg axis at shelf height; the shelf reaches it
    thick = rng.uniform(0.015, 0.03)
    if top.round:
        board = _cylinder(pz * np.sqrt(2), thick, 32)  # an ellipse through the four leg axes
        board.apply_scale((px / pz, 1.0, 1.0))
        b.add(board, _translate(0, y, 0), "shelf")
    elif _chance(rng, 0.35):
        rail_h, rail_t = rng.uniform(0.03, 0.06), rng.uniform(0.015, 0.025)
        rail = _box(2 * px, rail_h, rail_t)
        b.add_copies(rail, [_translate(0, y, sz * pz) for sz in (-1, 1)], "stretcher")
        n, slat_w = int(rng.integers(3, 7)), rng.uniform(0.04, 0.1)
        xs = np.linspace(-px + half + slat_w / 2, px - half - slat_w / 2, n)
        slat = _box(slat_w, thick, 2 * pz)
        b.add_copies(slat, [_translate(x, y + rail_h / 2 + thick / 2 - _EMBED, 0) for x in xs], "shelf")
    else:
        b.add(_box(2 * px, thick, 2 * pz), _translate(0, y, 0), "shelf")
    if not top.round and _chance(rng, 0.35) and b.count <= 16:
        _aprons(b, rng, top, x0, z0, half)
    return b.finish()


def _table_side(b, rng):
    """Small side table or nightstand with a drawer: legs and aprons with a drawer in the front
    apron, or a box carcass on short feet with one to three drawers."""
    w, thick, height = rng.uniform(0.38, 0.6), rng.uniform(0.018, 0.04), rng.uniform(0.5, 0.7)
    top = _Top(w, w * rng.uniform(0.75, 1.05), thick, height, False)
    b.add(_box(top.width, thick, top.depth), _translate(0, height - thick / 2, 0), "top")
    style, half = _pick(rng, ("box", "round", "taper", "turned")), rng.uniform(0.014, 0.024)
    if _chance(rng, 0.6):
        x0 = top.width / 2 - rng.uniform(0.0, 0.04) - half
        z0 = top.depth / 2 - rng.uniform(0.0, 0.04) - half
        axes = _corner_legs(b, style, half, x0, z0, top.bottom + _EMBED)
        h, _ = _aprons(b, rng, top, x0, z0, half, height=(0.09, 0.16))
        y1 = top.bottom + _EMBED
        _drawers(b, rng, (0.0,), y1 - h, y1, z0 + half, 2 * (x0 - half), 1)
        if _chance(rng, 0.5):
            y = top.bottom * rng.uniform(0.12, 0.35)
            px, _, pz = _axis_at(axes[0], y)
            b.add(_box(2 * px, rng.uniform(0.012, 0.025), 2 * pz), _translate(0, y, 0), "shelf")
        return b.finish()

    # Carcass on feet, drawers on its front face.
    foot_h = rng.uniform(0.04, 0.18)
    cw, cd = top.width - 2 * rng.uniform(0.0, 0.03), top.depth - 2 * rng.uniform(0.0, 0.03)
    y0, y1 = foot_h - _EMBED, top.bottom + _EMBED
    ext = np.array([cw, y1 - y0, cd])
    # A carcass this big gets at most 1.5 cm of edge rounding, so the corner feet still meet it.
    cab = _rounded_box(ext, min(0.015, b.soft * ext.min() / 2)) if b.soft > 0 else _box(*ext)
    b.add(cab, _translate(0, (y0 + y1) / 2, 0), "cabinet")
    fx, fz = cw / 2 - half - rng.uniform(0.0, 0.03), cd / 2 - half - rng.uniform(0.0, 0.03)
    foot = _leg_template(style, half, foot_h)
    b.add_copies(foot, [_translate(sx * fx, foot_h / 2, sz * fz) for sx, sz in _CORNERS], "leg")
    n = int(rng.integers(1, 4))
    drawer_top = y1 - rng.uniform(0.01, 0.03)
    drawer_bottom = drawer_top - n * rng.uniform(0.1, 0.16) if _chance(rng, 0.5) else y0 + 0.02
    _drawers(b, rng, (0.0,), max(drawer_bottom, y0 + 0.02), drawer_top, cd / 2, cw * rng.uniform(0.85, 0.95), n)
    return b.finish()


FAMILIES = (
    Family("four_leg", _table_four_leg),
    Family("apron", _table_apron),
    Family("shelf", _table_shelf),
    Family("pedestal", _table_pedestal),
    Family("trestle", _table_trestle),
    Family("desk", _table_desk),
    Family("coffee", _table_coffee),
    Family("side", _table_side, 0.8),
)
