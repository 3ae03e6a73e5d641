"""Scene primitives: one reusable set of scene nodes per assembly, the row layout, camera framing (colours: palette.py).

Layout (world frame, +y up, shapes normalised so the largest part box is 1):
- lane l (one sampler; two lanes in "Compare samplers"), sample k: root `/lane/{l}/sample/{k}` at
  x = k * SPACING, z = -l * LANE_GAP; its parts `/lane/{l}/sample/{k}/part/{p}` carry the part
  poses directly (translation + quaternion wxyz), so p' = R p + t holds in the root's frame;
- the ground truth `/gt` at x = -SPACING, the input parts in their canonical frames `/input` on a
  grid behind the rows, B-Global `/bglobal` after the last sample of lane 0;
- a ground grid under everything and a gold outline under the best sample.

Nodes are created once per layout and then only moved (`.position` / `.wxyz` / `.points`), so a
long session streams updates instead of re-adding geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

SPACING = 1.5  # between the assemblies of a row (shapes fit in a unit box)
LANE_GAP = 2.2  # between the rows of two samplers
INPUT_SPACING = 1.15  # between canonical parts on the input grid
INPUT_GAP = 2.6  # from the last sampler row back to the input grid
INPUT_COLS = 5  # parts per row of the input grid (20 parts at most: 4 rows)
POINT_SIZE = 0.018
TRACE_RGB = np.array([250, 250, 250], dtype=np.float32)  # traces fade into the light background
BEST_RGB = (235, 170, 20)
MAX_ARROW = 2.0  # longest score arrow drawn, scene units
TRAIL_SIGMA = 0.5  # trajectories are drawn only through frames with σ(t) below this (about a part's size)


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
        self.trace_len = 0
        if trace_len > 1:
            self.resize_trace(scene, trace_len)
        self.arrows = None
        if arrows:
            self.arrows = scene.add_arrows(f"{root}/score", np.zeros((P, 2, 3), np.float32), colors=colors,
                                           shaft_radius=0.012, head_radius=0.035, head_length=0.07, visible=False)

    def set_poses(self, pose7: np.ndarray) -> None:
        """pose7: (P, 7) translation then quaternion wxyz, one row per part."""
        for node, pose in zip(self.parts, pose7):
            node.position = pose[:3]
            node.wxyz = pose[3:]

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

    def remove(self) -> None:
        self.frame.remove()  # removing a node removes its subtree


def canonical_grid_positions(n_parts: int, cols: int = INPUT_COLS) -> np.ndarray:
    """Cell centres (P, 3) of the input-parts grid, rows going back along -z."""
    idx = np.arange(n_parts)
    return np.stack([(idx % cols) * INPUT_SPACING, np.zeros(n_parts), -(idx // cols) * INPUT_SPACING], -1)


def sample_offset(lane: int, k: int) -> tuple[float, float, float]:
    return (k * SPACING, 0.0, -lane * LANE_GAP)


def input_origin(n_lanes: int) -> tuple[float, float, float]:
    """Where the input-parts grid starts: behind the last sampler row."""
    return (0.0, 0.0, -(n_lanes - 1) * LANE_GAP - INPUT_GAP)


def layout_z_range(n_lanes: int, inputs_rows: int) -> tuple[float, float]:
    """(z of the farthest content, z of the nearest) of the whole layout, part extents included."""
    far = -(n_lanes - 1) * LANE_GAP - 0.6
    if inputs_rows:
        far = input_origin(n_lanes)[2] - (inputs_rows - 1) * INPUT_SPACING - 0.6
    return far, 0.6


def camera_for(k: int, n_lanes: int, inputs_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) framing k assemblies per row (reference column included) in n_lanes rows."""
    x_min, x_max = -SPACING - 0.6, (k - 1) * SPACING + 0.6
    z_far, z_near = layout_z_range(n_lanes, inputs_rows)
    width, depth = x_max - x_min, z_near - z_far
    # Look a little right of the middle: the GUI panel covers the right of the viewport.
    centre = np.array([(x_min + x_max) / 2 + 0.15 * width, 0.0, (z_far + z_near) / 2])
    # 75 deg vertical fov on a ~16:9 viewport: a row of width W fits at distance ~0.6 W; margin for the panel.
    dist = max(2.6, 0.75 * width, 0.9 * depth)
    return centre + np.array([0.0, 0.45 * dist, dist]), centre


def best_marker_points(lane: int, k: int, ground_y: float) -> np.ndarray:
    """(4, 2, 3) line segments: a square outline on the ground under sample k of a lane."""
    x, _, z = sample_offset(lane, k)
    h = 0.65
    c = np.array([[x - h, ground_y, z - h], [x + h, ground_y, z - h], [x + h, ground_y, z + h], [x - h, ground_y, z + h]],
                 dtype=np.float32)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def ground_extent(k: int, n_lanes: int, inputs_rows: int) -> tuple[float, float, tuple[float, float]]:
    """(width along x, depth along z, (x centre, z centre)) of a ground grid under the whole layout."""
    x0, x1 = -SPACING - 1.0, (k - 1) * SPACING + 1.0
    z_far, z_near = layout_z_range(n_lanes, inputs_rows)
    z0, z1 = z_far - 0.5, z_near + 0.5
    return math.ceil(x1 - x0) + 2.0, math.ceil(z1 - z0) + 2.0, ((x0 + x1) / 2, (z0 + z1) / 2)
