"""Scene primitives: one reusable set of scene nodes per assembly, the row layout, camera framing (colours: palette.py).

Layout (world frame, +y up, shapes normalised so the largest part box is 1), planned by `plan_layout`
from the ground truth's bounding box, so a wide table or a tall lamp gets room of its own:
- lane l (one sampler; two lanes in "Compare samplers"), sample k: root `/lane/{l}/sample/{k}`, in a
  grid of at most GRID_COLS per row (K 10: two rows of 5); columns are spaced by the shape's width,
  rows by its depth plus what the camera's elevation needs so that a row's parts and labels do not
  hide the row behind; its parts `/lane/{l}/sample/{k}/part/{p}` carry the part poses directly
  (translation + quaternion wxyz), so p' = R p + t holds in the root's frame;
- a column of references left of the samples: the ground truth `/gt` in the first row and B-Global
  `/bglobal` in the second (after the first row's last sample when there is one row only);
- the input parts in their canonical frames `/input` on a grid behind the last row, as far back as
  the same rule asks;
- a ground grid under everything and a gold outline under the best sample; `fit_camera` points a
  camera of fixed elevation at all of it.

Nodes are created once per layout and then only moved (`.position` / `.wxyz` / `.points`), so a
long session streams updates instead of re-adding geometry.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import viser

SPACING = 1.5  # a unit-box shape's column pitch (other modules' fixed framings; the stage uses plan_layout)
LANE_GAP = 2.2  # likewise, between the rows of two samplers
GRID_COLS = 5  # samples per row at most: K 10 is two rows of 5
ELEVATION = math.radians(38.0)  # the framed camera's look-down angle; row spacing is planned for it
LABEL_H = 0.45  # room over an assembly for its 3-line label (screen-sized: ~ this many units once framed)
MIN_GAP = 0.35  # free space between two assemblies' boxes
FADE_MARGIN = 0.15  # a part whose centre is this far outside its sample's area starts to fade
FADE_LEN = 0.8  # ... and is faintest this much farther out
FADE_LEVELS = (1.0, 0.65, 0.4, 0.2)  # opacity steps of a fading part (stepped: a change is one message)
INPUT_SPACING = 1.15  # between canonical parts on the input grid
INPUT_GAP = 2.6  # from the last sampler row back to the input grid
INPUT_COLS = 5  # parts per row of the input grid (20 parts at most: 4 rows)
POINT_SIZE = 0.018
TRACE_RGB = np.array([250, 250, 250], dtype=np.float32)  # traces fade into the light background
BEST_RGB = (235, 170, 20)
MAX_ARROW = 2.0  # longest score arrow drawn, scene units
TRAIL_SIGMA = 0.3  # trajectories are drawn only through frames with σ(t) below this (a fraction of a part)


@dataclass(frozen=True)
class PartGeometry:
    """What a part looks like in its canonical frame: a mesh (vertices (V, 3), faces (F, 3)) or a cloud (N, 3)."""

    points: np.ndarray
    mesh: tuple[np.ndarray, np.ndarray] | None


def add_part_node(scene: viser.SceneApi, name: str, geom: PartGeometry, color: np.ndarray,
                  as_mesh: bool) -> viser.SceneNodeHandle:
    """One part under `name`, as a mesh when available and wanted, else as a point cloud."""
    rgb = tuple(int(c) for c in color)
    if as_mesh and geom.mesh is not None:
        v, f = geom.mesh
        return scene.add_mesh_simple(name, v.astype(np.float32), f.astype(np.int32), color=rgb,
                                     side="double", cast_shadow=False, receive_shadow=False)
    return scene.add_point_cloud(name, geom.points.astype(np.float32), colors=rgb,
                                 point_size=POINT_SIZE, point_shape="circle")


FAILED_RGB = (220, 30, 30)  # a failed contact's segment, between where its two contact points landed


class AssemblyNodes:
    """Scene nodes of one assembly under `root`: P parts, a fading trace, score arrows and a label.

    All child coordinates are in the root's frame; `set_poses` takes (P, 7) translation + wxyz.
    """

    def __init__(self, scene: viser.SceneApi, root: str, position: tuple[float, float, float],
                 geoms: list[PartGeometry], colors: np.ndarray, as_mesh: bool, label: str,
                 trace_len: int = 0, arrows: bool = False, label_y: float = 0.75):
        self.root = root
        self.colors = colors
        P = len(geoms)
        self.frame = scene.add_frame(root, show_axes=False, position=position)
        self.parts = [add_part_node(scene, f"{root}/part/{p}", g, colors[p], as_mesh) for p, g in enumerate(geoms)]
        self.label = scene.add_label(f"{root}/label", label, position=(0.0, label_y, 0.0),
                                     anchor="bottom-center", font_screen_scale=0.8)
        self.trace = None
        self.failed: viser.LineSegmentsHandle | None = None  # the red failed contacts (`set_failed_contacts`)
        self.trace_len = 0
        if trace_len > 1:
            self.resize_trace(scene, trace_len)
        self.fade = np.zeros(P, dtype=np.int64)  # each part's FADE_LEVELS step now on screen
        self.arrows = None
        if arrows:
            self.arrows = scene.add_arrows(f"{root}/score", np.zeros((P, 2, 3), np.float32), colors=colors,
                                           shaft_radius=0.012, head_radius=0.035, head_length=0.07, visible=False)

    def set_poses(self, pose7: np.ndarray) -> None:
        """pose7: (P, 7) translation then quaternion wxyz, one row per part."""
        for node, pose in zip(self.parts, pose7):
            node.position = pose[:3]
            node.wxyz = pose[3:]

    def set_fade(self, levels: np.ndarray) -> None:
        """levels: (P,) FADE_LEVELS steps; meshes get the opacity, point clouds (no opacity) smaller points.

        Only changed parts are sent. Opacity, not colour, so colour-coding teaching aids compose with it.
        """
        for p in np.flatnonzero(levels != self.fade):
            node, alpha = self.parts[p], FADE_LEVELS[int(levels[p])]
            if isinstance(node, viser.PointCloudHandle):
                node.point_size = POINT_SIZE * (0.4 + 0.6 * alpha)
            else:
                node.opacity = None if alpha >= 1.0 else alpha
        self.fade = np.asarray(levels, dtype=np.int64).copy()

    def resize_trace(self, scene: viser.SceneApi, trace_len: int) -> None:
        """(Re)create the trace buffer for traces of `trace_len` centres per part."""
        if trace_len == self.trace_len and self.trace is not None:
            return
        self.trace_len = trace_len
        # Constant buffer shape (P * (L - 1), 2, 3) while streaming; unused segments collapse to a point.
        seg = np.zeros((len(self.parts) * (trace_len - 1), 2, 3), dtype=np.float32)
        self.trace = scene.add_line_segments(f"{self.root}/trace", seg, colors=np.zeros_like(seg, dtype=np.uint8),
                                             thickness=2.0, thickness_units="screen", visible=False)

    def set_trace(self, centres: np.ndarray | None) -> None:
        """centres: (L', P, 3) recent part centres, oldest first (L' <= trace_len), or None to hide."""
        if self.trace is None:
            return
        if centres is None or len(centres) < 2:
            self.trace.visible = False
            return
        L = self.trace_len
        c = centres[-L:]
        n, P, _ = c.shape
        # Pad at the old end with the oldest point: zero-length segments draw nothing.
        if n < L:
            c = np.concatenate([np.repeat(c[:1], L - n, axis=0), c], axis=0)
        seg = np.stack([c[:-1], c[1:]], axis=2)  # (L - 1, P, 2, 3)
        age = np.linspace(1.0, 0.0, L - 1, dtype=np.float32)[:, None, None, None]  # 1 oldest .. 0 newest
        rgb = self.colors.astype(np.float32)[None, :, None, :] * (1 - age) + TRACE_RGB * age
        rgb = np.broadcast_to(rgb, seg.shape)
        self.trace.points = seg.transpose(1, 0, 2, 3).reshape(-1, 2, 3).astype(np.float32)
        self.trace.colors = rgb.transpose(1, 0, 2, 3).reshape(-1, 2, 3).astype(np.uint8)
        self.trace.visible = True

    def set_arrows(self, starts: np.ndarray | None, vectors: np.ndarray | None) -> None:
        """starts, vectors: (P, 3) arrow tails and (clipped here) directions, or None to hide."""
        if self.arrows is None:
            return
        if starts is None:
            self.arrows.visible = False
            return
        length = np.linalg.norm(vectors, axis=-1, keepdims=True)
        vectors = vectors * np.minimum(1.0, MAX_ARROW / np.maximum(length, 1e-9))
        self.arrows.points = np.stack([starts, starts + vectors], axis=1).astype(np.float32)
        self.arrows.visible = True

    def set_failed_contacts(self, scene: viser.SceneApi, segments: np.ndarray | None) -> None:
        """segments: (C, 2, 3) the two contact points of each failed contact in this assembly's frame,
        drawn as red segments; None (or none failed) hides them."""
        if self.failed is not None:
            self.failed.remove()
            self.failed = None
        if segments is not None and len(segments):
            seg = np.asarray(segments, np.float32)
            self.failed = scene.add_line_segments(f"{self.root}/failed", seg, colors=FAILED_RGB, thickness=4.0,
                                                  thickness_units="screen")

    def remove(self) -> None:
        self.frame.remove()  # removing a node removes its subtree


def canonical_grid_positions(n_parts: int, cols: int = INPUT_COLS) -> np.ndarray:
    """Cell centres (P, 3) of the input-parts grid, rows going back along -z."""
    idx = np.arange(n_parts)
    return np.stack([(idx % cols) * INPUT_SPACING, np.zeros(n_parts), -(idx // cols) * INPUT_SPACING], -1)


# -- layout by the shape's size ----------------------------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """Where every assembly of one view sits (origins (3,), scene units) and the box it may fill.

    lo, hi: (3,) the ground truth's bounding box around an assembly's origin (every sample, the
    ground truth and B-Global share it). samples: (L, K, 3) origins per lane and sample. inputs: the
    input grid's first cell; inputs_lo / inputs_hi its box in world coordinates. label_h: room kept over
    each box for its label.
    """

    lo: np.ndarray
    hi: np.ndarray
    samples: np.ndarray
    gt: np.ndarray
    bglobal: np.ndarray | None
    inputs: np.ndarray
    inputs_lo: np.ndarray
    inputs_hi: np.ndarray
    cols: int
    label_h: float = LABEL_H

    def boxes(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, lo, hi) world boxes of every area: "gt", "bglobal", "sample l.k", "inputs"; labels excluded."""
        out = [("gt", self.gt + self.lo, self.gt + self.hi)]
        if self.bglobal is not None:
            out.append(("bglobal", self.bglobal + self.lo, self.bglobal + self.hi))
        L, K, _ = self.samples.shape
        out += [(f"sample {l}.{k}", self.samples[l, k] + self.lo, self.samples[l, k] + self.hi)
                for l in range(L) for k in range(K)]
        if self.inputs_hi[0] > self.inputs_lo[0]:
            out.append(("inputs", self.inputs_lo, self.inputs_hi))
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) world corners of everything drawn, labels' room included."""
        boxes = self.boxes()
        lo = np.min([b[1] for b in boxes], axis=0)
        hi = np.max([b[2] for b in boxes], axis=0)
        return lo, hi + np.array([0.0, self.label_h, 0.0])

    def corners(self) -> np.ndarray:
        """(8 n, 3) corners of every area's box, each raised by the room for its label."""
        pts = []
        for _, lo, hi in self.boxes():
            hi = hi + np.array([0.0, self.label_h, 0.0])
            pts.append(np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]))
        return np.concatenate(pts, 0)


def row_pitch(front_lo: np.ndarray, front_hi: np.ndarray, back_lo: np.ndarray, back_hi: np.ndarray,
              label_h: float, elevation: float = ELEVATION) -> float:
    """How far behind (along -z) a row's origin must sit so that, seen from `elevation`, the front row's
    parts and labels stay below the back row's parts on screen (boxes relative to their origins).

    In an orthographic view tilted down by e a point shows at height y cos e - z sin e; the front
    row's highest point (its label's top at its far side) must be under the back row's lowest (its
    near bottom). A perspective camera looks at farther rows from lower down: 25 % more (deep
    layouts such as Compare at K 10 need it, checked with `screen_overlaps`).
    """
    rise = (front_hi[1] + label_h - back_lo[1]) / math.tan(elevation)
    return 1.25 * rise + back_hi[2] - front_lo[2] + MIN_GAP


def grid_columns(k: int, max_cols: int = GRID_COLS) -> int:
    """Samples per grid row: all in one row up to max_cols, else as evenly as the rows allow (10 -> 5, 7 -> 4)."""
    rows = -(-k // max_cols)
    return -(-k // rows)


def plan_layout(lo, hi, k: int, n_lanes: int = 1, bglobal: bool = False, input_parts: int = 0,
                input_box: float = 1.0, label_h: float = LABEL_H, elevation: float = ELEVATION) -> Layout:
    """The view's layout for a shape whose ground truth fills the box [lo, hi] (each (3,)) around its origin.

    k samples per lane in grid rows of `grid_columns(k)`, lanes one after another along -z; the ground
    truth (and B-Global) in a column left of the samples; `input_parts` canonical parts, each within a
    cube of side `input_box` around its origin, on a grid of INPUT_COLS behind the last row (0: none).
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    size = hi - lo
    cols = grid_columns(k)
    rows = -(-k // cols)
    pitch_x = size[0] + max(MIN_GAP, 0.25 * size[0])
    pitch_z = row_pitch(lo, hi, lo, hi, label_h, elevation)
    lane_gap = 0.5 * pitch_z * (n_lanes > 1)  # rows of two samplers: further apart than rows of one
    samples = np.zeros((n_lanes, k, 3))
    z = 0.0
    row_z = []
    for l in range(n_lanes):
        for r in range(rows):
            row_z.append(z)
            for c in range(cols):
                if r * cols + c < k:
                    samples[l, r * cols + c] = (c * pitch_x, 0.0, z)
            z -= pitch_z
        z -= lane_gap
    gt = np.array([-pitch_x, 0.0, 0.0])
    bg = None
    if bglobal:
        bg = np.array([-pitch_x, 0.0, row_z[1]]) if len(row_z) > 1 else np.array([cols * pitch_x, 0.0, 0.0])
    half = 0.5 * input_box
    if input_parts:
        in_lo_rel, in_hi_rel = np.array([-half, -half, -half]), np.array([half, half, half])
        # One more label's room: the grid's own label sits over its first row.
        back = row_z[-1] - row_pitch(lo, hi, in_lo_rel, in_hi_rel, label_h, elevation) - 2 * label_h
        n_rows = -(-input_parts // INPUT_COLS)
        n_cols = min(input_parts, INPUT_COLS)
        inputs = np.array([-pitch_x, 0.0, back])
        inputs_lo = inputs + np.array([-half, -half, -(n_rows - 1) * INPUT_SPACING - half])
        inputs_hi = inputs + np.array([(n_cols - 1) * INPUT_SPACING + half, half, half])
    else:
        inputs = np.array([-pitch_x, 0.0, row_z[-1]])
        inputs_lo = inputs_hi = inputs
    return Layout(lo, hi, samples, gt, bg, inputs, inputs_lo, inputs_hi, cols, label_h)


def fit_camera(points: np.ndarray, aspect: float, fov: float, elevation: float = ELEVATION,
               ndc_x: tuple[float, float] = (-0.94, 0.94), ndc_y: tuple[float, float] = (-0.92, 0.9),
               ) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of the closest camera tilted down by `elevation` (looking along -z) that sees
    every point (n, 3) inside the window `ndc_x` x `ndc_y` of normalised device coordinates.

    aspect: viewport width / height; fov: vertical field of view, radians. With a fixed orientation
    each frustum plane is a linear constraint on the camera position: per screen axis the points
    bound how far forward the camera may come, and at that depth the sideways position is the middle
    of what is left (exact, no search).
    """
    s, c = math.sin(elevation), math.cos(elevation)
    right, up, forward = np.array([1.0, 0, 0]), np.array([0.0, c, -s]), np.array([0.0, -s, -c])
    pts = np.asarray(points, np.float64)
    depth = pts @ forward
    t_y = math.tan(fov / 2)
    placed = []
    limits = []
    for axis, (a0, a1), t in ((right, ndc_x, t_y * aspect), (up, ndc_y, t_y)):
        side = pts @ axis
        low = side - a1 * t * depth  # camera coordinate >= max(low) + a1 t pz
        high = side - a0 * t * depth  # camera coordinate <= min(high) + a0 t pz
        limits.append((high.min() - low.max()) / ((a1 - a0) * t))
        placed.append((low.max(), high.min(), a0 * t, a1 * t))
    pz = min(limits)
    coords = [0.5 * (lo_ + a1t * pz + hi_ + a0t * pz) for lo_, hi_, a0t, a1t in placed]
    position = coords[0] * right + coords[1] * up + pz * forward
    centre = pts.mean(0)
    look_at = position + forward * max(float((centre - position) @ forward), 1e-3)
    return position, look_at


def project(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, aspect: float, fov: float) -> np.ndarray:
    """(n, 2) normalised device coordinates of `points` (n, 3) seen from `position` towards `look_at` (+y up)."""
    forward = np.asarray(look_at, np.float64) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points, np.float64) - position
    d = rel @ forward
    t_y = math.tan(fov / 2)
    return np.stack([(rel @ right) / (d * t_y * aspect), (rel @ up) / (d * t_y)], -1)


def fade_level(centres: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(P,) index into FADE_LEVELS for part centres (P, 3) around a sample's area [lo, hi] (its frame).

    0 (opaque) inside the area grown by FADE_MARGIN; farther out, fainter steps over FADE_LEN. So
    while σ(t) is large the parts that fly away are drawn faint, and the assembly stays readable.
    """
    outside = np.maximum(np.maximum(lo - FADE_MARGIN - centres, centres - hi - FADE_MARGIN), 0.0)
    dist = np.linalg.norm(outside, axis=-1)
    steps = len(FADE_LEVELS) - 1
    return np.minimum(np.ceil(dist / FADE_LEN * steps), steps).astype(np.int64)


def screen_overlaps(layout: Layout, position: np.ndarray, look_at: np.ndarray, aspect: float,
                    fov: float) -> list[tuple[str, str, float]]:
    """(name, name, depth) for every two areas whose fronts overlap on screen; depth: how far (NDC units)
    one would have to move for them to part (separating-axis test on convex quads).

    An area's front is the upright rectangle through the middle of its box (the input grid: through
    its first row), from its bottom to the top of its label's room: what the eye reads as that
    assembly and its label. In perspective it shows as a trapezoid.
    """
    quads = []
    for name, lo, hi in layout.boxes():
        zc = hi[2] - 0.5 * min(hi[2] - lo[2], hi[0] - lo[0] if name == "inputs" else hi[2] - lo[2])
        if name == "inputs":
            zc = hi[2] - 0.5 * INPUT_SPACING
        top = hi[1] + layout.label_h
        corners = np.array([[lo[0], lo[1], zc], [hi[0], lo[1], zc], [hi[0], top, zc], [lo[0], top, zc]])
        quads.append((name, project(corners, position, look_at, aspect, fov)))
    out = []
    for (n1, a), (n2, b) in itertools.combinations(quads, 2):
        depth = _penetration(a, b)
        if depth > 0:
            out.append((n1, n2, depth))
    return out


def _penetration(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest overlap of two convex polygons (n, 2) along their edge normals; 0 when they are apart."""
    best = np.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for ex, ey in edges:
            n = np.array([-ey, ex]) / max(math.hypot(ex, ey), 1e-12)
            pa, pb = a @ n, b @ n
            overlap = min(pa.max(), pb.max()) - max(pa.min(), pb.min())
            if overlap <= 0:
                return 0.0
            best = min(best, overlap)
    return float(best)
