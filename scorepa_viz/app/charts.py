"""The Metrics folder of one session: the per-sample table and two uPlot charts (SCD and σ(t) per update)."""

from __future__ import annotations

import colorsys

import numpy as np
import viser

from .panels import Panels
from .recording import Recording, RunScores, format_scores

LANE_RGB = ("rgb(31,119,180)", "rgb(214,39,40)")  # SCD-plot colour families: lane 0 blue-ish, lane 1 red-ish
HINT = "Metrics appear when a run completes: SCD, PA and CA per sample, QDS and WQDS across samples."
WAITING = "The final metrics appear when the playback reaches the end of the run."


class Charts:
    """Writes a finished run's scores into `panels`' Metrics folder of `gui`."""

    def __init__(self, gui: viser.GuiApi, panels: Panels):
        self.gui = gui
        self.panels = panels
        self.reset()

    def reset(self, waiting: bool = False) -> None:
        """Back to the hint (`waiting`: a scored run not yet played to its end); charts hidden.

        A hidden chart is reused by the next `show` (a removal would stay in viser's replay buffer).
        """
        p = self.panels
        for handle in (p.gui_scd_plot, p.gui_sigma_plot):
            if handle is not None:
                handle.visible = False
        p.gui_metrics.content = WAITING if waiting else HINT

    def show(self, recs: list[Recording], scores: list[RunScores], frames: np.ndarray, n_frames: int) -> None:
        """The metrics table of every row, SCD of each sample at `frames`, σ(t) over all `n_frames`."""
        p = self.panels
        p.gui_metrics.content = "\n\n".join(format_scores(f"{rec.name} ({rec.config.sampler})", s)
                                            for rec, s in zip(recs, scores))
        series = [viser.uplot.Series(label="update")]
        data = [frames.astype(np.float64)]
        for l, (rec, s) in enumerate(zip(recs, scores)):
            n = s.curve_scd.shape[1]
            for k in range(n):
                series.append(viser.uplot.Series(label=f"{rec.name} #{k}", stroke=shade(l, k, n), width=1.5))
                data.append(np.maximum(s.curve_scd[:, k], 1e-6))
        sigma_series = [viser.uplot.Series(label="update")]
        sigma_data = [np.arange(n_frames, dtype=np.float64)]
        for l, rec in enumerate(recs):
            pad = np.full(n_frames - rec.n_frames, rec.sigma[rec.n_frames - 1])  # a shorter row holds its last σ
            sigma_series.append(viser.uplot.Series(label=f"σ(t) {rec.name}", stroke=LANE_RGB[l % 2], width=2.0))
            sigma_data.append(np.concatenate([rec.sigma[: rec.n_frames], pad]))
        p.gui_scd_plot = self._plot(p.gui_scd_plot, data, series, "SCD of each sample vs update (log)", 1.4)
        p.gui_sigma_plot = self._plot(p.gui_sigma_plot, sigma_data, sigma_series, "σ(t) vs update (log)", 2.0)

    def _plot(self, handle: viser.GuiUplotHandle | None, data: list[np.ndarray], series: list, title: str,
              aspect: float) -> viser.GuiUplotHandle:
        """Update a chart in place when its series are unchanged, else (re)create it in the Metrics folder."""
        if handle is not None and tuple(handle.series) == tuple(series):
            handle.data = tuple(d.astype(np.float64) for d in data)
            handle.visible = True
            return handle
        if handle is not None:
            handle.remove()
        with self.panels.metrics_folder:
            # Log y; left padding so the y-axis labels are not clipped.
            return self.gui.add_uplot(
                tuple(data), tuple(series), title=title, aspect=aspect, padding=(8, 16, 0, 16),
                scales={"x": {"time": False}, "y": {"distr": 3, "log": 10}})


def shade(lane: int, k: int, n: int) -> str:
    """A colour per sample in a lane's family (blues for lane 0, reds for lane 1)."""
    hue = (0.58 if lane % 2 == 0 else 0.99) + 0.12 * (k / max(n - 1, 1) - 0.5)
    r, g, b = colorsys.hls_to_rgb(hue % 1.0, 0.35 + 0.3 * (k / max(n - 1, 1)), 0.75)
    return f"rgb({round(r * 255)},{round(g * 255)},{round(b * 255)})"
