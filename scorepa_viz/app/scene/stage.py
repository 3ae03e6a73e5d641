"""The scene of one session: the references, the rows of samples, the ground, the camera.

A `Stage` owns the scene nodes of one session and draws what it is told: a shape's references, K
samples per sampler row at a recorded frame, the best-sample markers. Display choices (meshes or
clouds, which references, traces, arrows) are read from the session's panels. Callers serialise
drawing (the session's `drawing` lock), and so does the one callback the stage registers itself.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from . import nodes as sc
from ..pacing import FINAL_PHASES
from ..controls.layout import DRAW_OPTIONS, POSE_OPTIONS, Panels
from ..trace import RunTrace, RunScores, narrate_rows, wrapped
from ..resources import PreparedShape
from .labels import (CAPTION_CHARS, CAPTION_SCALE, LABEL_SCALE, LABEL_ZOOM_MIN, POSES_SHOWN, REF_LABELS, caption_rise,
                     ref_label, score_label)

PANEL_PX = 330  # width of viser's control panel over the right of the canvas, CSS pixels
# Framing sets this vertical field of view (viser's default is 75 deg): from farther away the back rows
# shrink less against the front ones, so their screen-sized labels still fit between them.
FRAME_FOV = math.radians(45.0)

# The camera follows the noise in: at noise level σ it also frames FOLLOW_SIGMA σ
# beyond the layout (where most parts of the noise-free mean x̄ are), at most FOLLOW_CAP layouts.
FOLLOW_SIGMA, FOLLOW_CAP = 1.0, 1.0


class Stage:
    """Scene nodes of one client (or of a server, in tests and exports): `refs`, `lanes`, ground, camera."""

    def __init__(self, target: viser.ClientHandle | viser.ViserServer, panels: Panels, drawing):
        self.target, self.scene, self.panels = target, target.scene, panels
        self._drawing = drawing  # the session's drawing lock (a context manager)
        self.shape: PreparedShape | None = None
        self.refs: dict[str, sc.AssemblyNodes] = {}  # "gt", "input", "bglobal"
        self.lanes: list[list[sc.AssemblyNodes]] = []  # [row][sample]
        self.lane_names: tuple[str, ...] = ()
        self._lanes_key: tuple | None = None  # what the lane nodes were built for (see _layout_key)
        self._best: list[viser.LineSegmentsHandle] = []
        self._ground: viser.GridHandle | None = None
        self._camera_key: tuple | None = None
        self._box: tuple | None = None  # (shape, lo, hi): the box of the shape shown (PreparedShape.box)
        self._caption: viser.LabelHandle | None = None  # the narration over the samples (`narrate`)
        self._caption_state: tuple | None = None  # (text, position) it was last given
        self._label_zoom = 1.0  # how much smaller the follow-in view draws the layout (labels shrink with it)
        # CSS pixels per shape unit at the layout's depth as last framed; the tab's device pixels per CSS
        # pixel (links.Links reads it: the canvas reports device pixels); what the caption last narrated
        self._px_per_unit, self.device_pixel_ratio, self._narrated = 68.0, 1.0, None
        self._sigma_shown, self._watching_resize = None, False  # the camera's σ(t) on show; presentation mode's resize hook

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
        layout = self.layout()
        gt = sc.AssemblyNodes(scene, "/gt", tuple(layout.gt), s.geoms, s.colors, as_mesh, REF_LABELS["gt"],
                              label_y=s.label_y)
        gt.set_poses(s.gt_pose7)
        inputs = sc.AssemblyNodes(scene, "/input", tuple(layout.inputs), s.geoms, s.colors,
                                  as_mesh, REF_LABELS["input"], label_y=0.6)
        grid = sc.canonical_grid_positions(s.num_parts)
        inputs.set_poses(np.concatenate([grid, np.tile([1.0, 0, 0, 0], (s.num_parts, 1))], -1))
        self.refs = {"gt": gt, "input": inputs}
        if s.bglobal_pose7 is not None:
            bg = sc.AssemblyNodes(scene, "/bglobal", tuple(layout.bglobal), s.geoms, s.colors,
                                  as_mesh, s.bglobal_text, label_y=s.label_y)
            bg.set_poses(s.bglobal_pose7)
            self.refs["bglobal"] = bg
        self.apply_visibility()
        self.apply_presentation()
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

    def layout(self) -> sc.Layout:
        """Where everything sits for the current shape, K, rows and references (scene.plan_layout)."""
        s = self.shape
        if self._box is None or self._box[0] is not s:
            self._box = (s, *s.box())
        _, lo, hi = self._box
        bglobal = s.bglobal_pose7 is not None and bool(self.panels.gui_bglobal.value)
        return sc.plan_layout(lo, hi, self.k_shown(), max(len(self.lane_names), 1), bglobal,
                              s.num_parts if self.input_rows() else 0)

    def sample_origin(self, lane: int, k: int) -> np.ndarray:
        """(3,) where sample k of a lane sits (its root's position)."""
        return self.layout().samples[lane, k]

    def place_refs(self, layout: sc.Layout | None = None) -> None:
        """Move the ground truth, B-Global and the input grid to where `layout` puts them."""
        layout = layout or self.layout()
        if "gt" in self.refs:
            self.refs["gt"].frame.position = tuple(layout.gt)
            self.refs["input"].frame.position = tuple(layout.inputs)
        if "bglobal" in self.refs and layout.bglobal is not None:
            self.refs["bglobal"].frame.position = tuple(layout.bglobal)

    def fit_camera(self, aspect: float, fov: float, panel: float = 0.0, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(position, look_at) fitting the whole layout, labels included (and `margin` around it), into a
        viewport of `aspect` (width / height) and vertical `fov` (radians), the right `panel` share free."""
        corners = self.layout().corners()
        lo, hi = corners.min(0) - margin, corners.max(0) + margin
        if margin:
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        return sc.fit_camera(corners, aspect, fov, ndc_x=(-0.95, 0.95 - 2 * panel))

    def apply_visibility(self) -> None:
        ref = self.panels.gui_reference.value
        if "gt" in self.refs:
            self.refs["gt"].frame.visible = ref in ("ground truth", "both")
            self.refs["input"].frame.visible = ref in ("input parts", "both")
        if "bglobal" in self.refs:
            self.refs["bglobal"].frame.visible = bool(self.panels.gui_bglobal.value)
        if self.shape is not None:
            self.place_refs()

    def place_ground(self) -> None:
        if self.shape is None:
            return
        lo, hi = self.layout().bounds()
        (x0, z0), (x1, z1) = lo[[0, 2]] - 0.8, hi[[0, 2]] + 0.8
        width, depth, (cx, cz) = math.ceil(x1 - x0), math.ceil(z1 - z0), ((x0 + x1) / 2, (z0 + z1) / 2)
        if self._ground is not None:
            self._ground.remove()
        self._ground = self.scene.add_grid("/ground", width=width, height=depth, plane="xz", cell_size=0.25,
                                           section_size=1.0, position=(cx, self.shape.ground_y, cz))

    def frame_camera(self, force: bool = False, sigma: float | None = None) -> None:
        """Point the camera at the whole layout when the layout or the canvas changed (or when asked).

        sigma: widen the view by the noise level shown (`follow_margin`), so the early, noisy frames
        keep their parts in view and the camera follows them in as they settle.
        """
        if self.shape is None:
            return
        aspect, fov, panel, height = self._viewport()
        corners = self.layout().corners()
        margin = self.follow_margin(corners, sigma) if sigma is not None else 0.0
        key = (corners.round(3).tobytes(), aspect, fov, margin)  # a new shape, K, row, reference or σ re-frames
        if key == self._camera_key and not force:
            return
        self._camera_key = key
        size = float((corners.max(0) - corners.min(0)).max())
        # The wider view draws each assembly smaller; its screen-sized labels shrink along (to
        # LABEL_ZOOM_MIN), else in the noisy start they cover each other.
        self._label_zoom = max(LABEL_ZOOM_MIN, size / (size + 2 * margin)) if size > 0 else 1.0
        self.apply_presentation()
        position, look_at = self.fit_camera(aspect, fov, panel, margin)
        depth = max(float(np.linalg.norm(position - look_at)), 1e-6)
        self._px_per_unit = height / self.device_pixel_ratio / (2 * depth * math.tan(fov / 2))
        camera = self.target.camera if isinstance(self.target, viser.ClientHandle) else self.target.initial_camera
        camera.fov = fov
        camera.position = position  # position first: the client moves the look-at point along with it
        camera.look_at = look_at
        if self._narrated is not None:  # the caption's height follows the new scale (and presentation mode)
            self.narrate(*self._narrated)

    @staticmethod
    def follow_margin(corners: np.ndarray, sigma: float) -> float:
        """How far beyond the layout the view reaches at noise level sigma: FOLLOW_SIGMA σ, at most
        FOLLOW_CAP times the layout's size, in steps of a twentieth of it (fewer camera moves)."""
        size = float((corners.max(0) - corners.min(0)).max())
        step = size / 20
        return round(min(FOLLOW_SIGMA * sigma, FOLLOW_CAP * size) / step) * step

    def _viewport(self) -> tuple[float, float, float, int]:
        """(aspect, vertical fov, share of the width under the GUI panel, height in device pixels) of the
        client's canvas; 1280x800 before it has reported its camera (and for a server's initial camera)."""
        width, height = 1280, 800
        if isinstance(self.target, viser.ClientHandle):
            try:
                width, height = self.target.camera.image_width, self.target.camera.image_height
            except AssertionError:  # no camera message from the browser yet
                pass
        width, height = max(int(width), 1), max(int(height), 1)
        return round(width / height, 3), FRAME_FOV, min(PANEL_PX * self.device_pixel_ratio / width, 0.5), height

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
        self.lanes, self.lane_names, self._best, self._lanes_key, self._narrated = [], (), [], None, None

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
        layout = self.layout()
        for l in range(len(names)):
            self.lanes.append([
                sc.AssemblyNodes(self.scene, f"/lane/{l}/sample/{i}", tuple(layout.samples[l, i]), s.geoms, s.colors,
                                 self.as_mesh(), self.sample_label(l, i), trace_len=trace_len, arrows=True,
                                 label_y=s.label_y)
                for i in range(k)
            ])
            self._best.append(self.scene.add_line_segments(
                f"/best/{l}", self._best_points(layout, l, 0), colors=sc.BEST_RGB, thickness=4.0,
                thickness_units="screen", visible=False))
        self.place_refs(layout)
        self.apply_presentation()
        self.place_ground()
        self.frame_camera()

    def _best_points(self, layout: sc.Layout, lane: int, k: int) -> np.ndarray:
        """(4, 2, 3) a square outline on the ground around sample k's area."""
        o = layout.samples[lane, k]
        cx, cz = o[0] + 0.5 * (layout.lo[0] + layout.hi[0]), o[2] + 0.5 * (layout.lo[2] + layout.hi[2])
        hx, hz = 0.5 * (layout.hi[0] - layout.lo[0]) + 0.12, 0.5 * (layout.hi[2] - layout.lo[2]) + 0.12
        y = self.shape.ground_y
        c = np.array([[cx - hx, y, cz - hz], [cx + hx, y, cz - hz], [cx + hx, y, cz + hz], [cx - hx, y, cz + hz]],
                     dtype=np.float32)
        return np.stack([c, np.roll(c, -1, axis=0)], axis=1)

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

    def draw(self, recs: list[RunTrace], frame: int) -> list[str]:
        """Pose every row at recorded `frame` (clamped per row); returns each row's read-out line."""
        p = self.panels
        noisy = p.gui_poses.value == POSE_OPTIONS[1]
        trace_len = int(p.gui_trace_len.value) if p.gui_traces.value else 0
        arrow_scale = float(p.gui_arrow_scale.value) if p.gui_arrows.value else 0.0
        lines = []
        _, lo, hi = self._box
        for rec, nodes in zip(recs, self.lanes):
            j = min(frame, rec.n_frames - 1)
            self._draw_lane(rec, nodes, j, noisy, trace_len, arrow_scale, (lo, hi))
            lines.append((f"**{rec.name}** " if len(recs) > 1 else "") + rec.readout(j))
        lines.append(POSES_SHOWN[noisy])
        if recs:  # the noisy start framed wider, then followed in (both modes: else its parts are out of view)
            self._sigma_shown, self._narrated = float(recs[0].sigma[min(frame, recs[0].n_frames - 1)]), (recs, frame)
            self.frame_camera(sigma=self._sigma_shown)  # which narrates this frame when it re-frames
        self.narrate(recs, frame)  # (a no-op then: the same text at the same place)
        return lines

    def presenting(self) -> bool:  # presentation mode
        return bool(self.panels.gui_present.value)

    def apply_presentation(self) -> None:
        """Label sizes for presentation mode on or off (`CAPTION_SCALE`, `LABEL_SCALE`, the labels
        times the follow-in view's zoom)."""
        on = self.presenting()
        scale = LABEL_SCALE[on] * self._label_zoom
        for nodes in [*self.refs.values(), *(n for lane in self.lanes for n in lane)]:
            if nodes.label.font_screen_scale != scale:
                nodes.label.font_screen_scale = scale
        for key, nodes in self.refs.items():  # the references' labels, shorter in presentation mode
            nodes.label.text = ref_label(REF_LABELS.get(key) or self.shape.bglobal_text, on)
        if self._caption is not None and self._caption.font_screen_scale != CAPTION_SCALE[on]:
            self._caption.font_screen_scale = CAPTION_SCALE[on]
        if on and not self._watching_resize and isinstance(self.target, viser.ClientHandle):
            # The browser reports its canvas with each camera message: a resized window re-fits
            # (frame_camera's key holds the aspect); an orbit alone leaves the key, and the view, as it is.
            self._watching_resize = True
            self.target.camera.on_update(lambda _: self._refit())

    def _refit(self) -> None:  # presentation mode's re-fit of a resized window, on viser's thread
        with self._drawing:
            if self.presenting():
                self.frame_camera(sigma=self._sigma_shown)

    def narrate(self, recs: list[RunTrace], frame: int) -> None:
        """The caption over the samples: what the update shown does (trace.NARRATION), in large type;
        one line per row when the rows are in different phases (PC beside FPC)."""
        p, self._narrated = self.panels, (recs, frame)
        said = narrate_rows(recs, frame, bool(p.gui_equation.value)) if p.gui_caption.value and self.lanes else ""
        text = wrapped(said, CAPTION_CHARS[self.presenting()])
        origins = self.layout().samples if self.shape is not None else np.zeros((1, 1, 3))  # (lanes, K, 3)
        lines = max((n.label.text.count("\n") + 1 for lane in self.lanes for n in lane), default=1)
        rise = caption_rise(lines, self.presenting(), self._label_zoom, self._px_per_unit)  # over the labels
        y = (self.shape.label_y if self.shape is not None else 0.0) + rise
        position = (float(origins[..., 0].mean()), float(y), float(origins[..., 2].min()))
        if self._caption_state == (text, position):
            return
        self._caption_state = (text, position)
        if self._caption is None:
            self._caption = self.scene.add_label("/caption", text or " ", position=position, anchor="bottom-center",
                                                 font_screen_scale=CAPTION_SCALE[self.presenting()])
        self._caption.text = text or " "
        self._caption.position = position
        self._caption.visible = bool(text)

    @staticmethod
    def _draw_lane(rec: RunTrace, nodes: list[sc.AssemblyNodes], j: int, noisy: bool,
                   trace_len: int, arrow_scale: float, area: tuple[np.ndarray, np.ndarray]) -> None:
        """Pose a lane's K samples at frame j; parts outside their area (lo, hi) fade, trails only at small σ."""
        pose7 = rec.pose7(j, noisy)  # (K, P, 7)
        centres = None
        if trace_len > 1 and rec.sigma[j] < sc.TRAIL_SIGMA and rec.phase[j] not in FINAL_PHASES:
            # Short: spread over ~1/16 of the run whatever N is, and only through frames at small σ,
            # where the parts settle (before, a trail is a long straight line across the view). None in
            # the final stage: there the parts barely move and a trail would scribble over the result.
            stride = max(1, (rec.x.shape[0] - 1) // (16 * trace_len))
            idx = np.arange(j, -1, -stride)[:trace_len][::-1].copy()
            idx = idx[rec.sigma[idx] < sc.TRAIL_SIGMA]
            centres = (rec.x if noisy else rec.x_mean)[idx, :, :, :3].numpy()  # (L', K, P, 3)
        vectors = None
        if arrow_scale > 0 and j > 0:
            vectors = rec.score_t[j].numpy() * (rec.sigma[j] ** 2 * arrow_scale)  # (K, P, 3)
        fade = sc.fade_level(pose7[..., :3], *area)  # (K, P)
        for k, node in enumerate(nodes):
            node.set_poses(pose7[k])
            node.set_fade(fade[k])
            node.set_trace(None if centres is None else centres[:, k])
            node.set_arrows(None if vectors is None else pose7[k, :, :3], None if vectors is None else vectors[k])

    def mark_scores(self, scores: list[RunScores]) -> None:
        """Each sample's SCD / PA / CA in its label, and a gold outline under each row's best sample (K > 1)."""
        for l, (s, lane) in enumerate(zip(scores, self.lanes)):
            several = len(lane) > 1  # a best of one is no information
            for k, nodes in enumerate(lane):
                star = "★ best · " if several and k == s.best else ""
                failed = s.failed_contacts[k] if k < len(s.failed_contacts) else None
                shown = failed is not None and len(failed) > 0 and bool(self.panels.gui_failed.value)
                nodes.label.text = score_label(f"{star}{self.sample_label(l, k)}", s.scd[k], s.pa[k], s.ca[k],
                                               len(failed) if shown else 0, compact=self.presenting())
                nodes.set_failed_contacts(self.scene, failed if shown else None)
            self._best[l].points = self._best_points(self.layout(), l, s.best)
            self._best[l].visible = several
        if self._narrated is not None:  # a fourth line (failed contacts) lifts the caption
            self.narrate(*self._narrated)

    def unmark_scores(self) -> None:
        """Plain sample labels and no best marker (the final metrics are not on show)."""
        for l, lane in enumerate(self.lanes):
            for k, nodes in enumerate(lane):
                nodes.label.text = self.sample_label(l, k)
                nodes.set_failed_contacts(self.scene, None)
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
