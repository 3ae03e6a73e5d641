"""Tables as a free combination of slots: use x top x support, and extras (compose.Grammar).

The use sets the height and the top's size. Heights are those of Panero and Zelnik, "Human
Dimension and Interior Space" (Whitney, 1979), ch. 6-7: dining and desk tops 71-76 cm, coffee
tables 38-48 cm, side and end tables 50-66 cm, bar tops 102-107 cm. Top sizes are the common retail
ranges: dining 120-220 x 75-100 cm (round 90-130 cm across), coffee 80-140 x 50-70 cm, side
40-60 cm square or round, desks 100-160 x 50-80 cm, bar tables 60-120 x 60-80 cm; tops 1.8-5 cm
thick, legs 3-7 cm across.
"""

from __future__ import annotations

import numpy as np

from .common import _EMBED, MAX_PARTS, _corner_legs, _stretchers
from .compose import Grammar, Plan
from .compose_chair import _rounded_slab
from .primitives import _axis_at, _between, _box, _chance, _cylinder, _dist, _pick, _translate
from .table import _Top, _aprons, _drawers, _pedestal_under, _trestle_under

USES = {"dining": 2.0, "coffee": 1.2, "side": 1.0, "desk": 0.8, "bar": 0.5}
TOPS = {"slab": 2.0, "round": 1.0, "oval": 0.6, "planks": 0.7, "rounded": 0.7}
SUPPORTS = {"legs": 3.0, "pedestal": 1.0, "trestle": 0.8, "panels": 0.8, "x_legs": 0.5, "cabinet": 0.5}
EXTRAS = {"aprons": 0.4, "stretchers": 0.3, "shelf": 0.3, "drawer": 0.25}

# use -> (height range, rectangular width range, depth / width range, round diameter range), metres
_SIZES = {
    "dining": ((0.71, 0.76), (1.2, 2.2), (0.45, 0.8), (0.9, 1.3)),
    "coffee": ((0.38, 0.48), (0.8, 1.4), (0.45, 0.75), (0.6, 1.0)),
    "side": ((0.50, 0.66), (0.4, 0.6), (0.75, 1.05), (0.4, 0.6)),
    "desk": ((0.71, 0.76), (1.0, 1.6), (0.45, 0.7), (0.8, 1.1)),
    "bar": ((1.02, 1.07), (0.6, 1.2), (0.6, 1.0), (0.6, 0.9)),
}
_ROUND = ("round", "oval")


def fits(plan: Plan) -> bool:
    use, top, support = plan["use"], plan["top"], plan["support"]
    if top in _ROUND and (support not in ("legs", "pedestal") or plan.has("aprons") or plan.has("shelf")):
        return False
    if support in ("trestle", "x_legs") and use not in ("dining", "desk", "coffee"):
        return False
    if support == "cabinet" and use not in ("desk", "side"):
        return False
    if use == "bar" and support not in ("legs", "pedestal"):
        return False
    if (plan.has("aprons") or plan.has("stretchers")) and support != "legs":
        return False
    if plan.has("drawer") and not plan.has("aprons"):
        return False
    return not (plan.has("shelf") and support not in ("legs", "panels"))


def build_top(b, rng, plan: Plan) -> _Top:
    (h_lo, h_hi), width, ratio, diameter = _SIZES[plan["use"]]
    height, thick = rng.uniform(h_lo, h_hi), rng.uniform(0.018, 0.05)
    kind = plan["top"]
    if kind in _ROUND:
        d = rng.uniform(*diameter)
        stretch = rng.uniform(1.2, 1.6) if kind == "oval" else 1.0
        mesh = _cylinder(d / 2, thick, 32)
        mesh.apply_scale((stretch, 1.0, 1.0))
        b.add(mesh, _translate(0, height - thick / 2, 0), "top")
        return _Top(d * stretch, d, thick, height, True)
    w = rng.uniform(*width)
    top = _Top(w, w * rng.uniform(*ratio), thick, height, False)
    y = height - thick / 2
    if kind == "planks":  # boards along x, edge to edge, on two battens
        n = int(rng.integers(3, 8))
        gap = rng.uniform(0.0, 0.003)
        board_d = (top.depth - (n - 1) * gap) / n
        zs = -top.depth / 2 + board_d / 2 + np.arange(n) * (board_d + gap)
        b.add_copies(_box(w, thick, board_d), [_translate(0, y, z) for z in zs], "top_plank")
        bh, bw = rng.uniform(0.02, 0.04), rng.uniform(0.04, 0.08)
        bx = w / 2 - rng.uniform(0.1, 0.25) * w / 2
        b.add_copies(_box(bw, bh, top.depth * 0.9), [_translate(sx * bx, top.bottom - bh / 2 + _EMBED, 0)
                                                     for sx in (-1, 1)], "batten")
        return top
    mesh = _rounded_slab(w, thick, top.depth, rng.uniform(0.03, 0.2)) if kind == "rounded" else _box(w, thick, top.depth)
    b.add(mesh, _translate(0, y, 0), "top")
    return top


def _legs(b, rng, top: _Top, plan: Plan):
    style = _pick(rng, ("box", "round", "taper", "turned"))
    half = rng.uniform(0.015, 0.035)
    splay = rng.uniform(0.03, 0.1) if _chance(rng, 0.25) and not plan.has("aprons") else 0.0
    if top.round:  # legs on a smaller ellipse under the top
        f = rng.uniform(0.5, 0.72) / np.sqrt(2)
        x0, z0 = top.width / 2 * f, top.depth / 2 * f
    else:
        inset = (0.0, 0.05) if plan.has("aprons") else (0.02, min(0.12, top.depth / 4))
        x0 = top.width / 2 - rng.uniform(*inset) - half
        z0 = top.depth / 2 - rng.uniform(*inset) - half
    axes = _corner_legs(b, style, half, x0, z0, top.bottom + _EMBED, splay)
    return axes, x0, z0, half


def _panels(b, rng, top: _Top):
    pt = rng.uniform(0.02, 0.05)
    x = top.width / 2 - rng.uniform(0.0, 0.12) * top.width / 2 - pt / 2
    panel = _box(pt, top.bottom + _EMBED, top.depth * rng.uniform(0.8, 1.0))
    b.add_copies(panel, [_translate(sx * x, (top.bottom + _EMBED) / 2, 0) for sx in (-1, 1)], "side_panel")
    return x, pt


def _x_legs(b, rng, top: _Top) -> None:
    """At each end two bars crossing in an X, and a stretcher through the crossings."""
    s = rng.uniform(0.03, 0.06)
    x = top.width / 2 - rng.uniform(0.08, 0.25) * top.width / 2
    y = top.bottom + _EMBED
    zf, zb = top.depth / 2 * rng.uniform(0.6, 0.9), top.depth / 2 * rng.uniform(0.7, 1.0)
    bar = _box(s, _dist((0, 0, zb), (0, y, -zf)), s)
    ends = [((0, 0, zb), (0, y, -zf)), ((0, 0, -zb), (0, y, zf))]
    b.add_copies(bar, [_translate(sx * x, 0, 0) @ _between(p, q) for sx in (-1, 1) for p, q in ends], "leg")
    cross_y = y * zb / (zb + zf)
    b.add(_box(2 * x, rng.uniform(0.04, 0.08), s * 0.8), _translate(0, cross_y, 0), "stretcher")


def _cabinet(b, rng, top: _Top) -> None:
    """A drawer cabinet under one end of the top (or both), and a pair of legs or a panel at the other."""
    cab_w = min(rng.uniform(0.32, 0.45), top.width * 0.45)
    depth = top.depth * rng.uniform(0.85, 0.98)
    y_top = top.bottom + _EMBED
    x_cab = top.width / 2 - cab_w / 2 - rng.uniform(0.0, 0.03)
    both = top.width > 1.1 and _chance(rng, 0.4)
    sides = (-1, 1) if both else (_pick(rng, (-1, 1)),)
    cabinet = _box(cab_w, y_top, depth)
    b.add_copies(cabinet, [_translate(sx * x_cab, y_top / 2, 0) for sx in sides], "cabinet")
    n = int(rng.integers(1, 4)) if both else int(rng.integers(2, 5))
    _drawers(b, rng, [sx * x_cab for sx in sides], 0.02, y_top - 0.02, depth / 2, cab_w, n)
    if not both:
        other = -sides[0]
        if top.width < 0.7 or _chance(rng, 0.5):
            if top.width >= 0.7:
                pt = rng.uniform(0.02, 0.04)
                b.add(_box(pt, y_top, depth), _translate(other * (top.width / 2 - pt / 2), y_top / 2, 0), "side_panel")
            return
        half = rng.uniform(0.015, 0.03)
        lx = other * (top.width / 2 - 0.03 - half)
        leg = _box(2 * half, y_top, 2 * half)
        b.add_copies(leg, [_translate(lx, y_top / 2, sz * (depth / 2 - half)) for sz in (-1, 1)], "leg")


def _shelf(b, rng, top: _Top, legs, panels) -> None:
    thick = rng.uniform(0.015, 0.03)
    if legs is not None:
        axes, _, _, _ = legs
        y = top.bottom * rng.uniform(0.12, 0.35)
        px, _, pz = _axis_at(axes[0], y)  # the shelf's corners reach the leg axes
        b.add(_box(2 * px, thick, 2 * pz), _translate(0, y, 0), "shelf")
        return
    x, pt = panels
    board = _box(2 * (x - pt / 2 + _EMBED), thick, top.depth * rng.uniform(0.6, 0.85))
    b.add(board, _translate(0, top.bottom * rng.uniform(0.1, 0.4), 0), "shelf")


def build(b, rng, plan: Plan) -> None:
    top = build_top(b, rng, plan)
    support = plan["support"]
    legs = panels = None
    if support == "legs":
        legs = _legs(b, rng, top, plan)
    elif support == "pedestal":
        _pedestal_under(b, rng, top)
    elif support == "trestle":
        _trestle_under(b, rng, top)
    elif support == "panels":
        panels = _panels(b, rng, top)
    elif support == "x_legs":
        _x_legs(b, rng, top)
    else:
        _cabinet(b, rng, top)
    if plan.has("aprons"):
        axes, x0, z0, half = legs
        h, _ = _aprons(b, rng, top, x0, z0, half, height=(0.09, 0.16) if plan.has("drawer") else (0.05, 0.12))
        if plan.has("drawer"):
            y1 = top.bottom + _EMBED
            _drawers(b, rng, (0.0,), y1 - h, y1, z0 + half, 2 * (x0 - half), 1)
    if plan.has("stretchers") and b.count + 4 <= MAX_PARTS:
        axes, _, _, half = legs
        _stretchers(b, axes, top.bottom * rng.uniform(0.12, 0.3), half * rng.uniform(0.45, 0.7), _pick(rng, ("box", "H")))
    if plan.has("shelf") and b.count < MAX_PARTS:
        _shelf(b, rng, top, legs, panels)


GRAMMAR = Grammar("table", {"use": USES, "top": TOPS, "support": SUPPORTS}, EXTRAS, fits, build)
