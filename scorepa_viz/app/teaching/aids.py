"""Teaching aids over a session's samples (issue 17): the denoised estimate, one update split into its terms,
and parts coloured by correctness or by semantic label.

- **Denoised estimate** ("ghost"): at update i, the network's guess of the clean assembly, the Tweedie
  estimate x̂_0 = x_{i-1} + σ(t_i)² s(x_{i-1}, t_i) of the VE SDE (p_0t = N(x_0, σ_t² I)), taken on the
  whole 6-D pose vector as the sampler uses it (translation, then Euler xyz radians) and converted to a
  pose; drawn as a translucent copy of each part.
- **Split update**: for one chosen part, arrows from where the update started: the predictor's drift
  g² s Δt (orange), the corrector's Langevin step ε s with ε = 2 (r ‖z‖ / ‖s‖)² (blue) and the injected
  noise (grey), chained tip to tail through the PC step so far (its correctors, then its predictor), so
  that at scale 1 the chain ends where the part now is (translation only; the read-out gives the
  rotation terms' sizes too).
- **Colours**: each part green when it passes the PA test at the shown frame (part chamfer to the
  truth below metrics.PA_THRESHOLD, after equivalent parts are matched as `metrics.assembly_metrics`
  matches them), red when not; or one colour per semantic label (seat, leg, back, ...) when the data
  carries labels. Each with a legend.

The pure functions (terms.py: `tweedie_pose6`, `split_terms`, `placed_parts`, `label_colors`) read a
RunTrace and know no viser; `Teaching` draws them into a session's stage and owns its GUI folder. The session calls
`show_shape` when it loads a shape and `draw` inside each frame's atomic update (under its `drawing` lock).
"""

from __future__ import annotations

import html

import numpy as np
import torch
import viser

from ...metrics import PA_THRESHOLD
from ..scene import nodes as sc
from ..controls.layout import POSE_OPTIONS
from ..trace import RunTrace
from .terms import Term, ghost_pose7, label_colors, placed_parts, split_terms

GHOST_OPACITY = 0.3
GHOST_WHITE = 0.55  # point clouds have no opacity: ghost points are their colour blended this far to white
TERM_RGB = {"drift": (235, 125, 20), "langevin": (40, 110, 230), "noise": (120, 120, 120)}
TERM_TEXT = {"drift": "drift g²·s·Δt (predictor)", "langevin": "Langevin step ε·s (corrector, size set by r)",
             "noise": "injected noise"}
PLACED_RGB = (40, 170, 70)
MISPLACED_RGB = (215, 45, 40)
COLOUR_OPTIONS = ("part colours", "correct placement (PA test)", "semantic labels")
NO_LABELS = "this data carries no semantic labels: parts keep their own colours"


def _swatch(rgb, text: str) -> str:
    r, g, b = (int(c) for c in rgb)
    return (f'<span style="display:inline-block;margin:1px 10px 1px 0;white-space:nowrap">'
            f'<span style="display:inline-block;width:12px;height:12px;border-radius:2px;vertical-align:-1px;'
            f'margin-right:4px;background:rgb({r},{g},{b})"></span>{html.escape(text)}</span>')


def _legend(items, note: str = "") -> str:
    body = "".join(_swatch(rgb, text) for rgb, text in items)
    tail = f'<div style="color:#666;margin-top:2px">{html.escape(note)}</div>' if note else ""
    return f'<div style="font-size:0.8em;line-height:1.5">{body}{tail}</div>'


def _set_content(handle, text: str) -> None:
    """Set a markdown / HTML handle's content only when it changes (every frame would resend it)."""
    if handle.content != text:
        handle.content = text


def _set_color(node, rgb) -> None:
    if isinstance(node, viser.PointCloudHandle):
        node.colors = np.asarray(rgb, dtype=np.uint8)
    else:
        node.color = tuple(int(c) for c in rgb)


# -- drawing ---------------------------------------------------------------------------------------
class Teaching:
    """The teaching aids of one session: a GUI folder, ghost nodes, split arrows and part colours."""

    def __init__(self, session):
        self.session = session
        self.scene = session.target.scene
        gui = session.target.gui
        self._ghosts: dict[int, tuple[object, list]] = {}  # id(AssemblyNodes) -> (those nodes, ghost part nodes)
        self._split: dict[int, tuple[object, viser.ArrowsHandle, int]] = {}  # id(nodes) -> (nodes, arrows, count)
        self._coloured: dict[int, tuple[object, np.ndarray]] = {}  # id(nodes) -> (nodes, the colours they wear)
        self._placed: dict[tuple, tuple[RunTrace, np.ndarray]] = {}  # (id(rec), frame, noisy) -> (rec, (K, P) bool)
        self.placed: list[np.ndarray] = []  # per row, (K, P) bool of the frame last drawn (correctness mode)
        with gui.add_folder("Estimate, split, colours"):
            self.gui_ghost = gui.add_checkbox(
                "Denoised estimate (ghost)", False,
                hint="The network's current guess of the clean assembly: x + σ(t)² × score on the 6-D pose "
                     "(Tweedie), drawn as a translucent ghost of each part")
            self.gui_split = gui.add_checkbox(
                "Split the update", False,
                hint="For one part: the predictor's drift (orange), the corrector's Langevin step (blue, its size "
                     "set by r) and the injected noise (grey), tip to tail through the PC step so far")
            self.gui_split_part = gui.add_dropdown("Part to split", ("0",), initial_value="0")
            self.gui_split_scale = gui.add_number("Split arrow scale", 1.0, min=0.1, max=20.0, step=0.1,
                                                  hint="1: the arrows are the update's true lengths (translation)")
            self.gui_split_legend = gui.add_html(_legend([(TERM_RGB[k], TERM_TEXT[k]) for k in TERM_RGB]),
                                                 visible=False)
            self.gui_split_readout = gui.add_markdown("")
            self.gui_colour = gui.add_dropdown(
                "Colour parts by", COLOUR_OPTIONS, initial_value=COLOUR_OPTIONS[0],
                hint="Correct placement: green when the part passes the PA test at this frame. Semantic "
                     "labels: one colour per role (seat, leg, back...)")
            self.gui_legend = gui.add_html("")
        for handle in (self.gui_ghost, self.gui_split, self.gui_split_part, self.gui_split_scale, self.gui_colour):
            handle.on_update(lambda _: self.refresh())

    # -- hooks the session calls ---------------------------------------------------------------------
    def show_shape(self, shape) -> None:
        """A new shape: its parts in the split dropdown, cached verdicts dropped, references coloured as chosen."""
        labels = self.labels()
        options = tuple(f"{p}" + (f" · {labels[p]}" if labels else "") for p in range(shape.num_parts))
        self.gui_split_part.options = options
        self.gui_split_part.value = options[0]
        self._placed.clear()
        self._ghosts.clear()
        self._split.clear()
        self._coloured.clear()
        self._colour_refs()
        self._show_legend()

    def refresh(self) -> None:
        """A control changed: redraw the frame on show (or just the references' colours before any run)."""
        s = self.session
        if s.recordings:
            s.show_frame(s.frame)
        else:
            with s.drawing, s.target.atomic():
                self._colour_refs()
                self._show_legend()

    def draw(self, recs: list[RunTrace], frame: int) -> None:
        """The aids at recorded `frame` for every row (clamped per row), as the stage has just posed them."""
        stage = self.session.stage
        noisy = stage.panels.gui_poses.value == POSE_OPTIONS[1]  # the poses the stage drew
        self.placed = []
        split_lines = []
        for rec, nodes in zip(recs, stage.lanes):
            j = min(frame, rec.n_frames - 1)
            self._draw_ghosts(rec, nodes, j)
            line = self._draw_split(rec, nodes, j, noisy)
            if line:
                split_lines.append((f"**{rec.name}** " if len(recs) > 1 else "") + line)
            self._colour_lane(rec, nodes, j, noisy)
        self._colour_refs()
        _set_content(self.gui_split_readout, "\n\n".join(split_lines) if self.gui_split.value else "")
        self.gui_split_legend.visible = bool(self.gui_split.value)
        self._show_legend()

    # -- ghosts ------------------------------------------------------------------------------------
    def _ghost_nodes(self, nodes) -> list:
        entry = self._ghosts.get(id(nodes))
        if entry is not None and entry[0] is nodes:
            return entry[1]
        s = self.session.shape
        as_mesh = self.session.stage.as_mesh()
        parts = []
        for p, geom in enumerate(s.geoms):
            name, rgb = f"{nodes.root}/ghost/{p}", tuple(int(c) for c in nodes.colors[p])
            if as_mesh and geom.mesh is not None:
                v, f = geom.mesh
                parts.append(self.scene.add_mesh_simple(name, v.astype(np.float32), f.astype(np.int32), color=rgb,
                                                        opacity=GHOST_OPACITY, side="double", cast_shadow=False,
                                                        receive_shadow=False))
            else:
                light = np.array(rgb, np.float32) * (1 - GHOST_WHITE) + 255 * GHOST_WHITE
                parts.append(self.scene.add_point_cloud(name, geom.points.astype(np.float32),
                                                        colors=light.astype(np.uint8), point_size=0.6 * sc.POINT_SIZE,
                                                        point_shape="circle"))
        self._ghosts[id(nodes)] = (nodes, parts)
        return parts

    def _draw_ghosts(self, rec: RunTrace, lane: list, j: int) -> None:
        pose7 = ghost_pose7(rec, j) if self.gui_ghost.value else None
        for k, nodes in enumerate(lane):
            if pose7 is None:
                entry = self._ghosts.get(id(nodes))
                if entry is not None and entry[0] is nodes:
                    for part in entry[1]:
                        part.visible = False
                continue
            for part, pose in zip(self._ghost_nodes(nodes), pose7[k]):
                part.position = pose[:3]
                part.wxyz = pose[3:]
                part.visible = True

    # -- the split update --------------------------------------------------------------------------
    def split_part(self) -> int:
        return int(str(self.gui_split_part.value).split(" ")[0])

    def _draw_split(self, rec: RunTrace, lane: list, j: int, noisy: bool) -> str:
        terms = split_terms(rec, j) if self.gui_split.value and rec.move is not None else []
        p = min(self.split_part(), rec.x.shape[2] - 1)
        scale = float(self.gui_split_scale.value)
        for k, nodes in enumerate(lane):
            entry = self._split.get(id(nodes))
            if not terms:
                if entry is not None and entry[0] is nodes:
                    entry[1].visible = False
                continue
            start = rec.x[terms[0].frame - 1, k, p, :3].numpy().astype(np.float64)
            segs, colors = [], []
            for term in terms:
                v = term.vector[k, p, :3].numpy().astype(np.float64) * scale
                if np.linalg.norm(v) < 1e-9:  # a zero arrow would draw its head alone
                    continue
                segs.append((start, start + v))
                colors.append(TERM_RGB[term.kind])
                start = start + v
            if not segs:
                if entry is not None and entry[0] is nodes:
                    entry[1].visible = False
                continue
            points = np.array(segs, np.float32)
            cols = np.array(colors, np.uint8)
            if entry is None or entry[0] is not nodes or entry[2] != len(segs):
                if entry is not None and entry[0] is nodes:
                    entry[1].remove()
                arrows = self.scene.add_arrows(f"{nodes.root}/split", points, colors=cols, shaft_radius=0.01,
                                               head_radius=0.03, head_length=0.06)
                self._split[id(nodes)] = (nodes, arrows, len(segs))
            else:
                arrows = entry[1]
                arrows.points = points
                arrows.colors = cols
                arrows.visible = True
        if not terms:
            return ""
        return self._split_text(rec, terms, 0, p)

    def _split_text(self, rec: RunTrace, terms: list[Term], k: int, p: int) -> str:
        """Sample k's terms for part p: |translation| and |rotation| each, ε of a Langevin step, and the sum check."""
        rows = ["| update | term | ‖Δt‖ | ‖Δrot‖ rad |", "|---|---|---|---|"]
        total = torch.zeros(6, dtype=torch.float64)
        for term in terms:
            v = term.vector[k, p].double()
            total += v
            extra = ""
            if term.kind == "langevin":
                s = rec.score[term.frame, k, p].double()
                eps = float(v @ s / (s @ s).clamp_min(1e-30))
                extra = f" (ε = {eps:.3g}, r = {rec.config.snr:g})"
            elif term.kind == "drift" and rec.phase[term.frame] == "ode":
                extra = " (½ g²·s·Δt: ODE)"
            rows.append(f"| {term.frame} | {TERM_TEXT[term.kind]}{extra} | {float(v[:3].norm()):.4f} | "
                        f"{float(v[3:].norm()):.4f} |")
        first, last = terms[0].frame, terms[-1].frame
        moved = (rec.x[last, k, p].double() - rec.x[first - 1, k, p].double())
        rows.append(f"\nsample 0, part {p}: the terms sum to the move x[{last}] − x[{first - 1}] "
                    f"(residual {float((moved - total).abs().max()):.1e})")
        return "\n".join(rows)

    # -- colours -----------------------------------------------------------------------------------
    def labels(self) -> list[str] | None:
        """The shape's semantic label per part slot, or None when its data has none.

        The viewer collates a shape without shuffling, so slot p is the record's part p.
        """
        s = self.session.shape
        labels = s.record.labels if s is not None else None
        if not labels or len(labels) < s.num_parts:
            return None
        return list(labels[: s.num_parts])

    def mode(self) -> str:
        return self.gui_colour.value

    def verdicts(self, rec: RunTrace, j: int, noisy: bool) -> np.ndarray:
        """(K, P) bool: each drawn part of row `rec` passes the PA test at frame j (cached per frame)."""
        key = (id(rec), j, noisy)
        entry = self._placed.get(key)
        if entry is None or entry[0] is not rec:  # a recorded frame never changes; a new run is a new rec
            if len(self._placed) > 4096:
                self._placed.clear()
            pose7 = torch.from_numpy(rec.pose7(j, noisy))
            entry = self._placed[key] = (rec, placed_parts(self.session.shape.truth, pose7).numpy())
        return entry[1]

    def _recolour(self, nodes, colors: np.ndarray | None) -> None:
        """Colour `nodes`' parts (P, 3), or give them back their own colours (None)."""
        entry = self._coloured.get(id(nodes))
        worn = entry[1] if entry is not None and entry[0] is nodes else None
        if colors is None:
            if worn is not None:
                del self._coloured[id(nodes)]
                for part, rgb in zip(nodes.parts, nodes.colors):
                    _set_color(part, rgb)
            return
        if worn is not None and np.array_equal(worn, colors):
            return  # already so: send nothing
        self._coloured[id(nodes)] = (nodes, np.array(colors, np.uint8))
        for part, rgb in zip(nodes.parts, colors):
            _set_color(part, rgb)

    def _colour_lane(self, rec: RunTrace, lane: list, j: int, noisy: bool) -> None:
        mode = self.mode()
        if mode == COLOUR_OPTIONS[1]:
            ok = self.verdicts(rec, j, noisy)
            self.placed.append(ok)
            for k, nodes in enumerate(lane):
                self._recolour(nodes, np.where(ok[k][:, None], PLACED_RGB, MISPLACED_RGB).astype(np.uint8))
        else:
            colors = self._label_colors() if mode == COLOUR_OPTIONS[2] else None
            for nodes in lane:
                self._recolour(nodes, colors)

    def _label_colors(self) -> np.ndarray | None:
        labels = self.labels()
        return None if labels is None else label_colors(labels)[0]

    def _colour_refs(self) -> None:
        """The references take the semantic colours too (correctness is the samples' alone)."""
        colors = self._label_colors() if self.mode() == COLOUR_OPTIONS[2] else None
        for nodes in self.session.stage.refs.values():
            self._recolour(nodes, colors)

    def _show_legend(self) -> None:
        mode = self.mode()
        if mode == COLOUR_OPTIONS[1]:
            counts = ""
            if self.placed:
                names = [r.name for r in self.session.recordings]
                counts = " · ".join(f"{name}: " + ", ".join(f"{int(ok.sum())}/{ok.shape[0]}" for ok in row)
                                    for name, row in zip(names, self.placed))
                counts = f"placed per sample at this frame — {counts}"
            else:
                counts = "sample first: the samples are coloured frame by frame"
            _set_content(self.gui_legend, _legend(
                [(PLACED_RGB, f"placed (part chamfer < {PA_THRESHOLD:g})"), (MISPLACED_RGB, "not placed")], counts))
        elif mode == COLOUR_OPTIONS[2]:
            labels = self.labels()
            if labels is None:
                _set_content(self.gui_legend, _legend([], NO_LABELS))
            else:
                legend = label_colors(labels)[1]
                _set_content(self.gui_legend, _legend([(rgb, label) for label, rgb in legend.items()]))
        else:
            _set_content(self.gui_legend, "")
