"""The scene of one session: the references, the rows of samples, the ground, the camera.

A `Stage` owns the scene nodes of one session and draws what it is told: a shape's references, K
samples per sampler row at a recorded frame, the best-sample markers. Display choices (meshes or
clouds, which references, traces, arrows) are read from the session's panels. Callers serialise
drawing (the session's `_draw` lock).
"""

from __future__ import annotations

import numpy as np
import viser

from . import scene as sc
from .panels import DRAW_OPTIONS, POSE_OPTIONS, Panels
from .recording import Recording, RunScores
from .resources import PreparedShape


class Stage:
    """Scene nodes of one client (or of a server, in tests and exports): `refs`, `lanes`, ground, camera."""

    def __init__(self, target: viser.ClientHandle | viser.ViserServer, panels: Panels):
        self.target = target
        self.scene = target.scene
        self.panels = panels
        self.shape: PreparedShape | None = None
        self.refs: dict[str, sc.AssemblyNodes] = {}  # "gt", "input", "bglobal"
        self.lanes: list[list[sc.AssemblyNodes]] = []  # [row][sample]
        self.lane_names: tuple[str, ...] = ()
        self._lanes_key: tuple | None = None  # what the lane nodes were built for (see _layout_key)
        self._best: list[viser.LineSegmentsHandle] = []
        self._ground: viser.GridHandle | None = None
        self._camera_key: tuple | None = None

    # -- references --------------------------------------------------------------------------------
    def show_shape(self, shape: PreparedShape) -> None:
        """Clear the samples and draw `shape`'s references (ground truth, input parts, B-Global)."""
        self.shape = shape
        self.clear_lanes()
        self.build_refs()

    def as_mesh(self) -> bool:
        return self.panels.gui_draw_as.value == DRAW_OPTIONS[0]

    def build_refs(self) -> None:
        """(Re)create the ground truth, the input parts and B-Global for the current shape."""
        for nodes in self.refs.values():
            nodes.remove()
        s, scene = self.shape, self.scene
        as_mesh = self.as_mesh()
        gt = sc.AssemblyNodes(scene, "/gt", (-sc.SPACING, 0.0, 0.0), s.geoms, s.colors, as_mesh, "ground truth",
                              label_y=s.label_y)
        gt.set_poses(s.gt_pose7)
        inputs = sc.AssemblyNodes(scene, "/input", sc.input_origin(max(len(self.lane_names), 1)), s.geoms, s.colors,
                                  as_mesh, "input parts (canonical frames)", label_y=0.6)
        grid = sc.canonical_grid_positions(s.num_parts)
        inputs.set_poses(np.concatenate([grid, np.tile([1.0, 0, 0, 0], (s.num_parts, 1))], -1))
        self.refs = {"gt": gt, "input": inputs}
        if s.bglobal_pose7 is not None:
            bg = sc.AssemblyNodes(scene, "/bglobal", (self.k_shown() * sc.SPACING, 0.0, 0.0), s.geoms, s.colors,
                                  as_mesh, s.bglobal_text, label_y=s.label_y)
            bg.set_poses(s.bglobal_pose7)
            self.refs["bglobal"] = bg
        self.apply_visibility()
        self.place_ground()

    def k_shown(self) -> int:
        return len(self.lanes[0]) if self.lanes else int(self.panels.gui_k.value)

    def input_rows(self) -> int:
        """Rows of the input-parts grid behind the samples (0 when it is hidden)."""
        if self.panels.gui_reference.value not in ("input parts", "both") or self.shape is None:
            return 0
        return -(-self.shape.num_parts // sc.INPUT_COLS)

    def columns(self) -> int:
        """Assemblies in the first row: the samples, and B-Global when drawn."""
        return self.k_shown() + (1 if "bglobal" in self.refs else 0)

    def apply_visibility(self) -> None:
        ref = self.panels.gui_reference.value
        if "gt" in self.refs:
            self.refs["gt"].frame.visible = ref in ("ground truth", "both")
            self.refs["input"].frame.visible = ref in ("input parts", "both")
        if "bglobal" in self.refs:
            self.refs["bglobal"].frame.visible = bool(self.panels.gui_bglobal.value)

    def place_ground(self) -> None:
        if self.shape is None:
            return
        width, depth, (cx, cz) = sc.ground_extent(self.columns(), max(len(self.lane_names), 1), self.input_rows())
        if self._ground is not None:
            self._ground.remove()
        self._ground = self.scene.add_grid("/ground", width=width, height=depth, plane="xz", cell_size=0.25,
                                           section_size=1.0, position=(cx, self.shape.ground_y, cz))

    def frame_camera(self, force: bool = False) -> None:
        """Point the camera at the whole layout when the layout changed (or when asked)."""
        n_lanes = max(len(self.lane_names), 1)
        key = (self.columns(), n_lanes, self.input_rows())
        if key == self._camera_key and not force:
            return
        self._camera_key = key
        position, look_at = sc.camera_for(self.columns(), n_lanes, self.input_rows())
        if isinstance(self.target, viser.ClientHandle):
            # Position first: the client moves the look-at point along with a position change.
            self.target.camera.position = position
            self.target.camera.look_at = look_at
        else:
            self.target.initial_camera.position = position
            self.target.initial_camera.look_at = look_at

    @property
    def framed(self) -> bool:
        """Whether the camera has been pointed at a layout yet."""
        return self._camera_key is not None

    # -- sample rows -------------------------------------------------------------------------------
    def clear_lanes(self) -> None:
        for lane in self.lanes:
            for nodes in lane:
                nodes.remove()
        for marker in self._best:
            marker.remove()
        self.lanes, self.lane_names, self._best, self._lanes_key = [], (), [], None

    def ensure_lanes(self, k: int, names: tuple[str, ...]) -> None:
        """Nodes for len(names) rows of k assemblies; reused when the layout is unchanged."""
        key = self._layout_key(k, len(names))
        if self.lanes and self._lanes_key == key:
            self.lane_names = names
            for l, lane in enumerate(self.lanes):
                for i, nodes in enumerate(lane):
                    nodes.label.text = self.sample_label(l, i)
                    nodes.set_trace(None)
                    nodes.set_arrows(None, None)
            for marker in self._best:
                marker.visible = False
            return
        self.clear_lanes()
        s = self.shape
        self.lane_names, self._lanes_key = names, key
        trace_len = int(self.panels.gui_trace_len.value)
        for l in range(len(names)):
            self.lanes.append([
                sc.AssemblyNodes(self.scene, f"/lane/{l}/sample/{i}", sc.sample_offset(l, i), s.geoms, s.colors,
                                 self.as_mesh(), self.sample_label(l, i), trace_len=trace_len, arrows=True,
                                 label_y=s.label_y)
                for i in range(k)
            ])
            self._best.append(self.scene.add_line_segments(
                f"/best/{l}", sc.best_marker_points(l, 0, s.ground_y), colors=sc.BEST_RGB, thickness=4.0,
                thickness_units="screen", visible=False))
        if "bglobal" in self.refs:
            self.refs["bglobal"].frame.position = (k * sc.SPACING, 0.0, 0.0)
        self.refs["input"].frame.position = sc.input_origin(len(names))
        self.place_ground()
        self.frame_camera()

    def _layout_key(self, k: int, n_lanes: int) -> tuple:
        s = self.shape
        return (s.index, id(s), k, n_lanes, self.as_mesh(), int(self.panels.gui_trace_len.value))

    def sample_label(self, lane: int, k: int) -> str:
        names = self.lane_names
        return f"{names[lane]} #{k}" if len(names) > 1 else f"sample {k}"

    def resize_traces(self, trace_len: int) -> None:
        for lane in self.lanes:
            for nodes in lane:
                nodes.resize_trace(self.scene, trace_len)

    def draw(self, recs: list[Recording], frame: int) -> list[str]:
        """Pose every row at recorded `frame` (clamped per row); returns each row's read-out line."""
        p = self.panels
        noisy = p.gui_poses.value == POSE_OPTIONS[1]
        trace_len = int(p.gui_trace_len.value) if p.gui_traces.value else 0
        arrow_scale = float(p.gui_arrow_scale.value) if p.gui_arrows.value else 0.0
        lines = []
        for rec, nodes in zip(recs, self.lanes):
            j = min(frame, rec.n_frames - 1)
            self._draw_lane(rec, nodes, j, noisy, trace_len, arrow_scale)
            lines.append((f"**{rec.name}** " if len(recs) > 1 else "") + rec.readout(j))
        return lines

    @staticmethod
    def _draw_lane(rec: Recording, nodes: list[sc.AssemblyNodes], j: int, noisy: bool,
                   trace_len: int, arrow_scale: float) -> None:
        pose7 = rec.pose7(j, noisy)  # (K, P, 7)
        centres = None
        if trace_len > 1 and rec.sigma[j] < sc.TRAIL_SIGMA:
            # Spread the trace over ~1/8 of the run so it stays visible for any N; only the part of it
            # at small σ: before that the parts fly across the view and a trail is a long straight line.
            stride = max(1, (rec.x.shape[0] - 1) // (8 * trace_len))
            idx = np.arange(j, -1, -stride)[:trace_len][::-1].copy()
            idx = idx[rec.sigma[idx] < sc.TRAIL_SIGMA]
            centres = (rec.x if noisy else rec.x_mean)[idx, :, :, :3].numpy()  # (L', K, P, 3)
        vectors = None
        if arrow_scale > 0 and j > 0:
            vectors = rec.score_t[j].numpy() * (rec.sigma[j] ** 2 * arrow_scale)  # (K, P, 3)
        for k, node in enumerate(nodes):
            node.set_poses(pose7[k])
            node.set_trace(None if centres is None else centres[:, k])
            node.set_arrows(None if vectors is None else pose7[k, :, :3], None if vectors is None else vectors[k])

    def mark_scores(self, scores: list[RunScores]) -> None:
        """Each sample's SCD / PA / CA in its label, and a gold outline under each row's best sample (K > 1)."""
        for l, (s, lane) in enumerate(zip(scores, self.lanes)):
            several = len(lane) > 1  # a best of one is no information
            for k, nodes in enumerate(lane):
                star = "★ best · " if several and k == s.best else ""
                nodes.label.text = (f"{star}{self.sample_label(l, k)}\n"
                                    f"SCD {s.scd[k]:.4f}\nPA {100 * s.pa[k]:.0f}% · CA {100 * s.ca[k]:.0f}%")
            self._best[l].points = sc.best_marker_points(l, s.best, self.shape.ground_y)
            self._best[l].visible = several

    def unmark_scores(self) -> None:
        """Plain sample labels and no best marker (the final metrics are not on show)."""
        for l, lane in enumerate(self.lanes):
            for k, nodes in enumerate(lane):
                nodes.label.text = self.sample_label(l, k)
        for marker in self._best:
            marker.visible = False

    def remove(self) -> None:
        """Remove every node this stage drew."""
        self.clear_lanes()
        for nodes in self.refs.values():
            nodes.remove()
        self.refs = {}
        if self._ground is not None:
            self._ground.remove()
            self._ground = None
