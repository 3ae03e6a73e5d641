"""Part granularity as in real furniture: touching parts merged into compound parts, or cut into pieces.

Real chairs and tables (PartNet, flat-pack kits) often come in a few coarse parts: a side frame
that is front leg, rear leg and back post in one piece, a U-shaped pair of legs, a seat with its
apron, a back with its posts, a moulded seat-and-back shell. `merge_parts` makes such cuts from a
generated `RawShape`, before processing frames the parts:

- a rule names the labels it merges and, optionally, an axis that splits them into two sides
  (x: left / right, z: front / back). Both sides merge or neither does, so mirror pairs merge alike;
- every group a rule merges must be connected (its parts touch), and all its members are taken
  whole, so copies of one template are never split between a compound and a single part;
- the two sides of a split rule share one template when one is a rigid motion of the other
  (a side frame and its mirror image usually are), so equivalent parts stay equivalent; otherwise
  they are two templates, as mirror-image parts of real data are.

The other way, real furniture is often finer than one piece a slot: a table top or a bench seat of
glued boards, a shelf of planks, a floor lamp's pole in screw-together sections, a lamp base on a
plinth. `split_parts` cuts such parts of a shape below its drawn part count (a `Cut` names the
label, the pieces' label and how it cuts), so that fine shapes are as common as coarse ones:

- only convex parts are cut (slabs, boxes, rounded boxes, cylinders), each piece the convex hull of
  the part between two cut planes: pieces are closed, they meet face to face, and together they
  fill the part exactly;
- every copy of a template is cut alike, and pieces that are one shape moved (the middle boards of
  a top, the sections of a pole) share one template, so equivalent parts stay equivalent (pieces
  of different shapes with equal boxes and labels, such as the rounded end boards and the middle
  ones, are equivalent too: the DGL convention goes by box and label, process.compute_geo_part_ids);
- pieces keep real sizes: boards at least 5 cm wide, pole sections at least 20 cm long.

Pure numpy / trimesh; no file I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .synthetic import RawPart, RawShape

COARSE_P = 0.4  # share of shapes whose parts are merged at all (the `--coarse-p` knob)
RULE_P = 0.75  # chance that each applicable rule is applied to a shape being merged
FEWER_PIECES_P = 0.3  # chance that split_parts cuts a template into fewer, wider pieces than it could
MIN_MERGED_PARTS = 2
# metres: sampled surfaces closer than this touch. Parts overlap by a few mm, but a back post and
# the leg under it meet inside the seat, up to ~2.5 cm apart, and a side frame joins them.
_TOUCH = 0.03
_SAME = 1e-5  # metres: vertices this close coincide (rigid-copy test)


@dataclass(frozen=True)
class Rule:
    name: str  # label of the compound part
    labels: frozenset[str]
    split: int | None = None  # axis (0 = x, 2 = z) splitting the parts into two sides, or None


def _rule(name, labels, split=None) -> Rule:
    return Rule(name, frozenset(labels), split)


# Labels only the compositional generator makes (cushion, headrest, side, top_plank, batten, switch)
# join the rules their parts belong to. No rule may be added or removed: the rules' count seeds the
# order they are tried in, so a new rule would change how data splits v1-v3 merge.
_BACK = {"back_post", "back", "back_rail", "back_slat", "spindle", "crest_rail", "back_support", "finial", "headrest"}
RULES: dict[str, tuple[Rule, ...]] = {
    "chair": (
        _rule("side_frame", {"leg", "back_post", "arm", "arm_support", "stretcher"}, split=0),
        _rule("leg_pair", {"leg", "stretcher"}, split=0),
        _rule("leg_pair", {"leg", "stretcher"}, split=2),
        _rule("leg_base", {"leg", "stretcher", "footrest", "side"}),
        _rule("back", _BACK),
        _rule("shell", {"seat", "back"}),
        _rule("seat", {"seat", "mechanism", "seat_rail", "seat_slat", "cushion"}),
        _rule("base", {"spoke", "caster", "hub", "column", "base", "foot", "footrest", "footrest_support"}),
        _rule("arm", {"arm", "arm_support"}, split=0),
        _rule("frame", {"frame", "stretcher"}),
    ),
    "table": (
        _rule("top", {"top", "apron", "top_plank", "batten"}),
        _rule("frame", {"leg", "apron", "stretcher"}),
        _rule("leg_pair", {"leg", "stretcher"}, split=0),
        _rule("leg_pair", {"leg", "stretcher"}, split=2),
        _rule("trestle", {"trestle_leg", "trestle_foot", "cleat", "foot"}, split=0),
        _rule("base", {"column", "base", "foot", "feet", "hub", "foot_pad"}),
        _rule("cabinet", {"cabinet", "drawer_box", "drawer_front", "handle"}, split=0),
        _rule("frame", {"side_panel", "shelf", "modesty_panel"}),
    ),
    "lamp": (
        _rule("base", {"base", "stem", "pole", "column", "foot", "tripod", "collar", "switch"}),
        _rule("head", {"shade", "bulb", "socket", "shade_support", "head", "head_cap", "bell"}),
        _rule("arm", {"arm", "joint"}),
        _rule("canopy", {"canopy", "cord"}),
    ),
}


def _world(part: RawPart) -> trimesh.Trimesh:
    mesh = part.template.copy()
    mesh.apply_transform(part.transform)
    return mesh


def _connected(points: list[np.ndarray]) -> bool:
    """Whether parts given by surface samples form one touching group."""
    trees = [cKDTree(p) for p in points]
    reached, frontier = {0}, [0]
    while frontier:
        i = frontier.pop()
        for j in range(len(points)):
            if j not in reached and trees[j].query(points[i], distance_upper_bound=_TOUCH)[0].min() < _TOUCH:
                reached.add(j)
                frontier.append(j)
    return len(reached) == len(points)


def _reflection(normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(4, 4) mirror across the plane through `point` with unit `normal`."""
    m = np.eye(4)
    m[:3, :3] -= 2 * np.outer(normal, normal)
    m[:3, 3] = 2 * normal * (normal @ point)
    return m


def rigid_copy(a: trimesh.Trimesh, b: trimesh.Trimesh, axis: int) -> np.ndarray | None:
    """A proper rigid transform (4, 4) taking mesh a onto mesh b (same vertices), or None.

    Tries the mirror across the plane x_axis = 0 composed with a mirror across each of a's own box
    planes (two mirrors make a rotation), and the half turn about the vertical axis.
    """
    if len(a.vertices) != len(b.vertices):
        return None
    to_box, _ = trimesh.bounds.oriented_bounds(a)
    frame = np.linalg.inv(to_box)  # box frame -> world: columns are the box axes, last is the centre
    side = np.zeros(3)
    side[axis] = 1.0
    candidates = [_reflection(side, np.zeros(3)) @ _reflection(frame[:3, k], frame[:3, 3]) for k in range(3)]
    candidates.append(trimesh.transformations.rotation_matrix(np.pi, (0, 1, 0)))
    tree = cKDTree(b.vertices)
    scale = max(float(np.ptp(b.vertices, axis=0).max()), 1e-9)
    for m in candidates:
        moved = trimesh.transform_points(a.vertices, m)
        if tree.query(moved)[0].max() < _SAME * max(scale, 1.0):
            return m
    return None


def merge_parts(raw: RawShape, rng: np.random.Generator, coarse_p: float = COARSE_P,
                rule_p: float = RULE_P, target: int | None = None) -> RawShape:
    """With probability coarse_p, merge touching parts of `raw` into compound parts (module docstring).

    target: merge towards this part count instead (coarse_p and rule_p unused). The rules are tried
    in a random order; one is applied only when it brings the count nearer the target, and merging
    stops once the count is at or below it. Without a target every applicable rule fires with
    chance rule_p, which cuts a shape far below any count it was drawn for.
    Deterministic given rng. Returns `raw` itself when nothing is merged.
    """
    if not 0 <= coarse_p <= 1 or not 0 <= rule_p <= 1:
        raise ValueError(f"coarse_p and rule_p must be in [0, 1], got {coarse_p}, {rule_p}")
    if target is not None:
        if target < MIN_MERGED_PARTS:
            raise ValueError(f"target must be >= {MIN_MERGED_PARTS}, got {target}")
        if len(raw.parts) <= target:
            return raw
    elif rng.random() >= coarse_p:
        return raw
    parts = list(raw.parts)
    taken = [False] * len(parts)
    samples = {}

    def points(i: int) -> np.ndarray:
        if i not in samples:
            samples[i] = trimesh.sample.sample_surface(_world(parts[i]), 300, seed=rng)[0]
        return samples[i]

    def centre(i: int) -> np.ndarray:
        return trimesh.transform_points(parts[i].template.bounds.mean(0)[None], parts[i].transform)[0]

    merged: list[tuple[str, list[int]]] = []  # (label, members) in the order they were made
    sides_of: list[tuple[int, int, int]] = []  # (index in merged of side a, of side b, split axis)
    rules = list(RULES.get(raw.category, ()))
    for r in rng.permutation(len(rules)):
        rule = rules[int(r)]
        singles = sum(not t for t in taken)
        now = singles + len(merged)  # the part count so far
        if target is not None and now <= target:
            break
        if target is None and rng.random() >= rule_p:
            continue
        members = [i for i, p in enumerate(parts) if not taken[i] and p.label in rule.labels]
        if rule.split is not None:  # a part on the mirror plane belongs to neither side
            members = [i for i in members if abs(centre(i)[rule.split]) > 1e-3]
        # Whole templates only: a template with copies outside the rule's members stays single.
        keys = {parts[i].template_key for i in members}
        inside = set(members)
        if any(p.template_key in keys and i not in inside for i, p in enumerate(parts)):
            continue
        if rule.split is None:
            groups = [members]
        else:
            groups = [[i for i in members if centre(i)[rule.split] < 0], [i for i in members if centre(i)[rule.split] > 0]]
            if len(groups[0]) != len(groups[1]):
                continue
        cut = sum(len(g) - 1 for g in groups)
        if target is None:  # as splits v1-v4 were merged (rng draws included; `singles` omits compounds)
            if any(len(g) < 2 or not _connected([points(i) for i in g]) for g in groups):
                continue
            if singles - cut < MIN_MERGED_PARTS:
                continue
        elif (any(len(g) < 2 for g in groups) or now - cut < MIN_MERGED_PARTS
              or abs(now - cut - target) >= abs(now - target)
              or not all(_connected([points(i) for i in g]) for g in groups)):
            continue
        for g in groups:
            for i in g:
                taken[i] = True
            merged.append((rule.name, g))
        if rule.split is not None:
            sides_of.append((len(merged) - 2, len(merged) - 1, rule.split))
    if not merged:
        return raw

    next_key = max(p.template_key for p in parts) + 1
    compounds: list[RawPart | None] = [None] * len(merged)
    meshes = [trimesh.util.concatenate([_world(parts[i]) for i in g]) for _, g in merged]
    for a, b, axis in sides_of:
        m = rigid_copy(meshes[a], meshes[b], axis)
        if m is not None:  # side b is side a moved: one template, two placements
            compounds[a] = RawPart(meshes[a], np.eye(4), merged[a][0], next_key)
            compounds[b] = RawPart(meshes[a], m, merged[b][0], next_key)
            next_key += 1
    for k, (label, _) in enumerate(merged):
        if compounds[k] is None:
            compounds[k] = RawPart(meshes[k], np.eye(4), label, next_key)
            next_key += 1
    kept = [p for i, p in enumerate(parts) if not taken[i]]
    return RawShape(raw.category, raw.family, kept + [c for c in compounds if c is not None])


# --------------------------------------------------------------------------- splitting


@dataclass(frozen=True)
class Cut:
    """Cut convex parts labelled `label` into pieces labelled `into`.

    how: "boards" cuts across the part's middle axis, so the pieces run along its longest one (a
    top of planks); "sections" cuts across the longest axis (a pole in sections); "layers" across
    the up axis (a base on a plinth). `least`: the smallest piece, in metres along the cut axis.
    """

    label: str
    into: str
    how: str
    least: float
    most: int = 6  # pieces at most


# Sizes: glued-board tops and shelves use sawn boards of the common nominal widths, 1x4 to 1x8
# (8.9-18.4 cm actual, the American Softwood Lumber Standard, NIST PS 20); slatted seats and backs
# go down to about 5 cm slats. Floor-lamp poles come in screw-together lengths, and task-lamp arm
# segments are 22-45 cm (the lamp module's sources), so no section is under 20 cm.
CUTS: dict[str, tuple[Cut, ...]] = {
    "chair": (
        Cut("seat", "seat_board", "boards", 0.05, 5),
        Cut("back", "back_board", "boards", 0.05, 4),
    ),
    "table": (
        Cut("top", "top_plank", "boards", 0.08),
        Cut("shelf", "shelf_board", "boards", 0.08, 4),
        Cut("side_panel", "panel_board", "boards", 0.08, 4),
        Cut("modesty_panel", "panel_board", "boards", 0.08, 3),
    ),
    "lamp": (
        Cut("pole", "pole_section", "sections", 0.2, 5),
        Cut("arm", "arm_section", "sections", 0.2, 3),
        Cut("base", "base_layer", "layers", 0.012, 2),
    ),
}
_ROTATIONS = [np.eye(4)] + [trimesh.transformations.rotation_matrix(np.pi, a) for a in np.eye(3)]


def _cut_axis(extents: np.ndarray, how: str) -> int:
    if how == "layers":
        return 1
    order = np.argsort(extents)  # smallest, middle, longest
    return int(order[1] if how == "boards" else order[2])


def _slab_piece(mesh: trimesh.Trimesh, axis: int, lo: float, hi: float) -> trimesh.Trimesh:
    """The part of convex `mesh` with lo <= x_axis <= hi: the hull of its vertices there and of its
    edges' crossings of the two planes."""
    v = mesh.vertices
    x = v[:, axis]
    points = [v[(x >= lo - 1e-12) & (x <= hi + 1e-12)]]
    a, b = v[mesh.edges_unique[:, 0]], v[mesh.edges_unique[:, 1]]
    for c in (lo, hi):
        da, db = a[:, axis] - c, b[:, axis] - c
        cross = da * db < 0
        t = (da[cross] / (da[cross] - db[cross]))[:, None]
        points.append(a[cross] + t * (b[cross] - a[cross]))
    return trimesh.convex.convex_hull(np.concatenate(points))


def _match(a: trimesh.Trimesh, b: trimesh.Trimesh) -> np.ndarray | None:
    """A rotation (4, 4) about the origin taking centred mesh a onto centred mesh b, or None."""
    if len(a.vertices) != len(b.vertices):
        return None
    tree = cKDTree(b.vertices)
    scale = max(float(np.ptp(b.vertices, axis=0).max()), 1.0)
    for m in _ROTATIONS:
        if tree.query(trimesh.transform_points(a.vertices, m))[0].max() < _SAME * scale:
            return m
    return None


def cut_template(template: trimesh.Trimesh, axis: int, pieces: int) -> list[tuple[int, trimesh.Trimesh, np.ndarray]]:
    """`template` cut into `pieces` equal slabs along `axis`: (piece shape index, its centred mesh, its
    placement in the template's frame), one per piece. Pieces that are one shape moved get the same
    index and the same mesh object."""
    lo, hi = template.bounds[:, axis]
    edges = np.linspace(lo, hi, pieces + 1)
    shapes: list[trimesh.Trimesh] = []
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        piece = _slab_piece(template, axis, a, b)
        centre = piece.bounds.mean(axis=0)
        piece.apply_translation(-centre)
        place = np.eye(4)
        place[:3, 3] = centre
        for k, shape in enumerate(shapes):
            m = _match(shape, piece)
            if m is not None:
                out.append((k, shape, place @ m))
                break
        else:
            shapes.append(piece)
            out.append((len(shapes) - 1, piece, place))
    return out


def split_parts(raw: RawShape, rng: np.random.Generator, target: int) -> RawShape:
    """Cut parts of `raw` into pieces (module docstring) until it has `target` parts, or no cut is left.

    The cuts are tried in a random order, each template of a cut's label once; a template with m
    copies cut into n pieces adds m (n - 1) parts, so n is at most what keeps the count at or below
    the target (and the piece sizes real); with chance FEWER_PIECES_P it is drawn lower, down to 2.
    Deterministic given rng. Returns `raw` itself when nothing is cut.
    """
    parts = list(raw.parts)
    if len(parts) >= target:
        return raw
    cuts = CUTS.get(raw.category, ())
    next_key = max(p.template_key for p in parts) + 1
    for c in rng.permutation(len(cuts)):
        cut = cuts[int(c)]
        keys = sorted({p.template_key for p in parts if p.label == cut.label})
        for key in rng.permutation(keys) if keys else ():
            copies = [i for i, p in enumerate(parts) if p.template_key == key]
            room = (target - len(parts)) // len(copies)
            template = parts[copies[0]].template
            if room < 1 or not template.is_convex:
                continue
            extents = np.ptp(template.vertices, axis=0)
            axis = _cut_axis(extents, cut.how)
            n = min(cut.most, 1 + room, int(extents[axis] // cut.least))
            if n < 2:
                continue
            n = int(rng.integers(2, n + 1)) if rng.random() < FEWER_PIECES_P else n
            pieces = cut_template(template, axis, n)
            keyed = {k: next_key + k for k, _, _ in pieces}
            next_key += len(keyed)
            parts = [q for p in parts for q in ([RawPart(mesh, p.transform @ place, cut.into, keyed[k])
                                                 for k, mesh, place in pieces] if p.template_key == key else [p])]
            if len(parts) >= target:
                return RawShape(raw.category, raw.family, parts)
    return raw if len(parts) == len(raw.parts) else RawShape(raw.category, raw.family, parts)  # a cut always adds parts
