"""The Metrics folder of one session: the per-sample table and two uPlot charts tied to the timeline.

σ(t) per update is drawn as soon as a run has frames; SCD per update once the run is scored. Both
carry a cursor at the frame on show (it follows playback and scrubbing) and shaded bands for the
sampler's stages (PC steps, final correctors, final predictor; ODE steps). Until the final metrics
are revealed (the playback reached the end), the SCD curve is drawn only up to the cursor, so the
plot never gives the result away early.

How the cursor and the bands are drawn. viser's uPlot takes data and JSON options only (no drawing
hooks), so both are series of their own on the chart's shared x: each is at a value below the
y-range (clipped away) except across its span, where it rises to the top of the range, with the
x of each edge repeated so the rise is vertical; a band is that series filled down to the bottom.

Clicking a chart cannot scrub: viser 1.1.1's uPlot and Plotly elements send no events back to
Python (`GuiUplotHandle` has no callbacks). The nearest thing is the "Jump to" buttons under the
charts, one per band: a click scrubs to the first update of that stage.
"""

from __future__ import annotations

import colorsys
from typing import Sequence

import numpy as np
import viser

from .keys import stage_of
from .controls.layout import Panels
from .trace import RunTrace, RunScores, format_scores

LANE_RGB = ("rgb(31,119,180)", "rgb(214,39,40)")  # SCD-plot colour families: lane 0 blue-ish, lane 1 red-ish
HINT = "Metrics appear when a run completes: SCD, PA and CA per sample, QDS and WQDS across samples."
WAITING = "The final metrics appear when the playback reaches the end of the run."
BAND_RGBA = {"PC steps": "rgba(90,140,230,0.13)", "final correctors": "rgba(245,160,30,0.22)",
             "final predictor": "rgba(30,170,90,0.45)", "ODE steps": "rgba(150,90,210,0.13)"}
CURSOR_RGB = "rgb(30,30,30)"
CURSOR_LABEL = "now"
MIN_BAND = 0.012  # a stage of one update (the final predictor) is still drawn this share of the x-axis wide
CURSOR_STEPS = 400  # the cursor moves in at most this many steps along a run (fewer chart updates sent)
NO_POINTS = {"show": False}


def phase_spans(phases: Sequence[str]) -> list[tuple[str, float, float]]:
    """The sampler's stages along the frames as (stage, first x, last x); x in frames.

    Consecutive stages share their edge; the prior draw (frame 0) joins the first stage; a stage
    narrower than MIN_BAND of the run is widened backwards to that width (drawn over its neighbour).
    """
    n = len(phases)
    if n < 2:
        return []
    stages = [stage_of(p) for p in phases]
    stages[0] = stages[1]
    starts = [0] + [f for f in range(1, n) if stages[f] != stages[f - 1]]
    width = max(1.0, MIN_BAND * (n - 1))
    spans = []
    for i, a in enumerate(starts):
        b = float(starts[i + 1]) if i + 1 < len(starts) else float(n - 1)
        a = float(a)
        if b - a < width:
            a = max(0.0, b - width)
        spans.append((stages[starts[i]], a, b))
    return spans


def timeline_data(x: np.ndarray, ys: Sequence[np.ndarray], spans: Sequence[tuple[str, float, float]],
                  cursor: float | None, lo: float, hi: float, upto: float | None = None
                  ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], np.ndarray | None]:
    """A chart's data with its bands and cursor: (x', ys', one column per span, the cursor column or None).

    x (F,) increasing; ys positive (F,) each, resampled onto x' along the straight lines the log
    chart draws between points; after `upto` they are lo / 10 (below the range: not drawn; viser
    sends float arrays, so uPlot's null gaps are not available). Every span edge and the
    cursor get three copies of their x in x', so a column can rise from below `lo` to `hi` and fall
    back at one x. A span column is `hi` over its span, the cursor column `hi` at the cursor's middle
    copy; elsewhere both are lo / 10, below a y-range of [lo, hi].
    """
    x = np.asarray(x, dtype=np.float64)
    specials = {v for _, a, b in spans for v in (a, b)}
    if cursor is not None:
        specials.add(float(cursor))
    special = np.array(sorted(specials), dtype=np.float64)
    plain = x[~np.isin(x, special)]
    xs = np.concatenate([plain, np.repeat(special, 3)])
    copy = np.concatenate([np.full(len(plain), -1), np.tile([0, 1, 2], len(special))])
    order = np.lexsort((copy, xs))
    xs, copy = xs[order], copy[order]
    out = []
    bottom = lo / 10.0
    for y in ys:
        v = np.exp(np.interp(xs, x, np.log(np.asarray(y, dtype=np.float64))))
        if upto is not None:
            # Below the range from the cursor's last copy on: the curve ends in a drop the cursor covers.
            v[(xs > upto) | ((xs == upto) & (copy == 2))] = bottom
        out.append(v)
    bands = []
    for _, a, b in spans:
        col = np.full(len(xs), bottom)
        inside = ((xs > a) & (xs < b)) | ((xs == a) & (copy >= 1)) | ((xs == b) & (copy <= 1))
        col[inside] = hi
        bands.append(col)
    cur = None
    if cursor is not None:
        cur = np.full(len(xs), bottom)
        cur[(xs == float(cursor)) & (copy == 1)] = hi
    return xs, out, bands, cur


def log_range(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """A log y-range [lo, hi] with a little room around every finite positive value."""
    v = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in values])
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        return 1e-3, 1.0
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo * 1.01:
        lo, hi = lo / 2, hi * 2
    return lo / 1.3, hi * 1.3


class Charts:
    """Writes a run's σ(t), SCD curves and (once revealed) scores into `panels`' Metrics folder of `gui`.

    session: the session.Session the charts belong to (for the "Jump to" buttons); None draws only.
    """

    def __init__(self, gui: viser.GuiApi, panels: Panels, session=None):
        self.gui = gui
        self.panels = panels
        self.session = session
        self.revealed = False
        self.cursor: float | None = None  # the cursor's x on the charts now (None: nothing drawn)
        self._drawn: tuple | None = None  # what the charts show now (skip re-sending it)
        self._frame = 0
        self._spans: list[tuple[str, float, float]] = []
        with panels.metrics_folder:
            self.gui_jump = gui.add_button_group("Jump to", ("PC steps",), visible=False,
                                                 hint="Scrub to the first update of a stage (the charts' bands)")
        self.gui_jump.on_click(lambda e: self.jump(str(e.target.value)))
        self.reset()

    def reset(self, waiting: bool = False) -> None:
        """Back to the hint (`waiting`: a scored run not yet played to its end); charts hidden until `follow`.

        A hidden chart is reused by the next draw (a removal would stay in viser's replay buffer).
        """
        p = self.panels
        for handle in (p.gui_scd_plot, p.gui_sigma_plot):
            if handle is not None:
                handle.visible = False
        self.gui_jump.visible = False
        self.revealed = False
        self._drawn = None
        p.gui_metrics.content = WAITING if waiting else HINT

    def show(self, recs: list[RunTrace], scores: list[RunScores], frames: np.ndarray, n_frames: int) -> None:
        """The metrics table of every row and both charts in full (the final metrics revealed)."""
        self.panels.gui_metrics.content = "\n\n".join(format_scores(f"{rec.name} ({rec.config.sampler})", s)
                                                      for rec, s in zip(recs, scores))
        self.revealed = True
        self.follow(recs, scores, min(self._frame, n_frames - 1))

    def follow(self, recs: list[RunTrace], scores: list[RunScores], frame: int) -> None:
        """Put the cursor at recorded `frame`: σ(t) over the frames so far, SCD (when scored) up to it or in full."""
        self._frame = int(frame)
        n = max((r.n_frames for r in recs), default=0)
        if n < 2:
            return
        step = max(1, n // CURSOR_STEPS)
        cursor = float(min(round(frame / step) * step, n - 1))
        key = (id(recs[0]), n, cursor, self.revealed, len(scores))
        if key == self._drawn:
            return
        self._drawn = key
        self.cursor = cursor
        longest = max(recs, key=lambda r: r.n_frames)
        self._spans = phase_spans(longest.phase[: longest.n_frames])
        self._draw_sigma(recs, n, cursor)
        if scores:
            self._draw_scd(recs, scores, cursor)
        elif self.panels.gui_scd_plot is not None:
            self.panels.gui_scd_plot.visible = False
        stages = tuple(stage for stage, _, _ in self._spans)
        if tuple(self.gui_jump.options) != stages:
            self.gui_jump.options = stages
        self.gui_jump.visible = self.session is not None

    def jump(self, stage: str) -> None:
        """Scrub the session to the first update of `stage` (pausing the playback), as a click on its band would."""
        s = self.session
        first = next((a for name, a, _ in self._spans if name == stage), None)
        if s is None or first is None or s.sampling or s.busy or not s.recordings:
            return
        rec = max(s.recordings, key=lambda r: r.n_frames)
        # The band may be widened backwards for visibility: the stage itself starts at its first frame.
        frame = next((f for f in range(int(first), rec.n_frames) if stage_of(rec.phase[f]) == stage), int(first))
        if s.playing:
            s.toggle_play()  # a jump is a pause, as the keys' jumps are
        s.show_frame(frame)

    # -- the two charts ----------------------------------------------------------------------------------
    def _band_series(self) -> list:
        return [viser.uplot.Series(label=stage, stroke="rgba(0,0,0,0)", width=0,
                                   fill=BAND_RGBA.get(stage, "rgba(128,128,128,0.15)"), points=NO_POINTS)
                for stage, _, _ in self._spans]

    def _cursor_series(self):
        return viser.uplot.Series(label=CURSOR_LABEL, stroke=CURSOR_RGB, width=2.0, points=NO_POINTS)

    def _draw_sigma(self, recs: list[RunTrace], n: int, cursor: float) -> None:
        p = self.panels
        series = [viser.uplot.Series(label="update")]
        ys = []
        for l, rec in enumerate(recs):
            m = rec.n_frames
            pad = np.full(n - m, rec.sigma[m - 1])  # a shorter row holds its last σ
            ys.append(np.maximum(np.concatenate([rec.sigma[:m], pad]), 1e-9))
            series.append(viser.uplot.Series(label=f"σ(t) {rec.name}", stroke=LANE_RGB[l % 2], width=2.0,
                                             points=NO_POINTS))
        lo, hi = log_range(ys)
        xs, ys, bands, cur = timeline_data(np.arange(n, dtype=np.float64), ys, self._spans, cursor, lo, hi)
        data = [xs, *ys, *bands, cur]
        series += self._band_series() + [self._cursor_series()]
        p.gui_sigma_plot = self._plot(p.gui_sigma_plot, data, series, "σ(t) vs update (log)", 2.0, (lo, hi), n, 0.3)

    def _draw_scd(self, recs: list[RunTrace], scores: list[RunScores], cursor: float) -> None:
        p = self.panels
        frames = scores[0].curve_frames.astype(np.float64)
        series = [viser.uplot.Series(label="update")]
        ys = []
        for l, (rec, s) in enumerate(zip(recs, scores)):
            K = s.curve_scd.shape[1]
            for k in range(K):
                series.append(viser.uplot.Series(label=f"{rec.name} #{k}", stroke=shade(l, k, K), width=1.5))
                ys.append(np.maximum(s.curve_scd[:, k], 1e-6))
        lo, hi = log_range(ys)
        n = max(r.n_frames for r in recs)
        upto = None if self.revealed else cursor
        xs, ys, bands, cur = timeline_data(frames, ys, self._spans, cursor, lo, hi, upto=upto)
        data = [xs, *ys, *bands, cur]
        series += self._band_series() + [self._cursor_series()]
        title = "SCD of each sample vs update (log)" + ("" if self.revealed else " · so far")
        p.gui_scd_plot = self._plot(p.gui_scd_plot, data, series, title, 1.4, (lo, hi), n, 0.6)

    def _plot(self, handle: viser.GuiUplotHandle | None, data: list[np.ndarray], series: list, title: str,
              aspect: float, y_range: tuple[float, float], n: int, above: float) -> viser.GuiUplotHandle:
        """Update a chart in place when its series are unchanged, else (re)create it in the Metrics folder,
        `above` before the "Jump to" buttons (the SCD chart first, then σ(t))."""
        scales = {"x": {"time": False, "auto": False, "range": [0.0, float(n - 1)]},
                  # Log y over a fixed range: the bands' and the cursor's low ends fall below it, clipped.
                  "y": {"distr": 3, "log": 10, "auto": False, "range": [float(y_range[0]), float(y_range[1])]}}
        data = tuple(np.asarray(d, dtype=np.float64) for d in data)
        if handle is not None and tuple(handle.series) == tuple(series):
            handle.title = title
            handle.scales = scales
            handle.data = data
            handle.visible = True
            return handle
        if handle is not None:
            handle.remove()
        with self.panels.metrics_folder:
            # Left padding so the y-axis labels are not clipped.
            # A legend of names only: hover values of the band and cursor columns would read as noise.
            return self.gui.add_uplot(data, tuple(series), title=title, aspect=aspect, padding=(8, 16, 0, 16),
                                      scales=scales, legend={"live": False}, order=self.gui_jump.order - above)


def shade(lane: int, k: int, n: int) -> str:
    """A colour per sample in a lane's family (blues for lane 0, reds for lane 1)."""
    hue = (0.58 if lane % 2 == 0 else 0.99) + 0.12 * (k / max(n - 1, 1) - 0.5)
    r, g, b = colorsys.hls_to_rgb(hue % 1.0, 0.35 + 0.3 * (k / max(n - 1, 1)), 0.75)
    return f"rgb({round(r * 255)},{round(g * 255)},{round(b * 255)})"
