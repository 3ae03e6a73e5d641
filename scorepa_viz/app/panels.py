"""The GUI of one session: folders of controls and read-outs, handles named `gui_*`.

Only layout and value ranges live here; what the controls do is wired up in `session.py`.
"""

from __future__ import annotations

from dataclasses import dataclass

import viser

from ..samplers import SAMPLERS, SamplerConfig

REFERENCE_OPTIONS = ("ground truth", "input parts", "both", "none")
DRAW_OPTIONS = ("meshes", "point clouds")
POSE_OPTIONS = ("noise-free mean x̄", "with noise x")
MAX_SAMPLES = 10
RECORD_SIZES = ("browser window", "1280x720", "1920x1080", "640x360")  # video sizes offered by Record


@dataclass(frozen=True)
class Knob:
    """A typed-in number's valid range; out-of-range values are clamped and the user is told."""

    label: str
    lo: float
    hi: float
    integer: bool

    def clamp(self, value: float) -> tuple[float, bool]:
        """(value inside [lo, hi] (rounded for integers), whether it had to change)."""
        v = float(value)
        fixed = min(max(v, self.lo), self.hi)
        if self.integer:
            fixed = int(round(fixed))
        return fixed, fixed != v


KNOBS = {
    "steps": Knob("N steps", 2, 2000, True),
    "corrector_steps": Knob("C correctors", 0, 10, True),
    "final_corrector_steps": Knob("C_F final correctors", 0, 500, True),
    "decay": Knob("d decay", 0.0, 10.0, False),
    "snr": Knob("r snr", 0.01, 2.0, False),
    "k": Knob("K samples", 1, MAX_SAMPLES, True),
    "seed": Knob("Seed", 0, 2**31 - 1, True),
    "speed": Knob("Playback (steps/s)", 1, 500, True),
    "trace_len": Knob("Trace length", 2, 60, True),
    "arrow_scale": Knob("Arrow scale", 0.01, 10.0, False),
    "record_every": Knob("Every n-th update", 1, 100, True),
    "record_fps": Knob("Video fps", 1, 60, True),
}


class Panels:
    """All controls of one session, built into `gui` (a client's or the server's GuiApi)."""

    def __init__(self, gui: viser.GuiApi, *, category: str, n_shapes: int, model_label: str,
                 defaults: SamplerConfig, k: int, has_meshes: bool, has_bglobal: bool):
        self.gui_header = gui.add_markdown(f"**Score-PA part assembly** · {category} · {n_shapes} test shapes\n\n{model_label}")

        with gui.add_folder("Shape"):
            # A one-shape file still gets a usable slider: max must exceed min.
            self.gui_shape = gui.add_slider("Shape index", min=0, max=max(n_shapes - 1, 1), step=1, initial_value=0,
                                            disabled=n_shapes < 2)
            self.gui_random = gui.add_button("Random shape", disabled=n_shapes < 2)
            self.gui_shape_info = gui.add_markdown("")
            self.gui_reference = gui.add_dropdown("Reference", REFERENCE_OPTIONS, initial_value="both",
                                                  hint="The input parts in their canonical frames, the ground-truth assembly, or both")
            self.gui_draw_as = gui.add_dropdown("Draw parts as", DRAW_OPTIONS if has_meshes else DRAW_OPTIONS[1:],
                                                initial_value=DRAW_OPTIONS[0] if has_meshes else DRAW_OPTIONS[1])
            self.gui_bglobal = gui.add_checkbox("Show B-Global", True, visible=has_bglobal,
                                                hint="The deterministic B-Global baseline's single answer, right of the samples")
            self.gui_frame_camera = gui.add_button("Frame all")

        with gui.add_folder("Sampler"):
            self.gui_sampler = gui.add_dropdown("Sampler", SAMPLERS, initial_value=defaults.sampler)
            self.gui_steps = self._number(gui, "steps", defaults.steps, 1)
            self.gui_corrector = self._number(gui, "corrector_steps", defaults.corrector_steps, 1)
            self.gui_final_corrector = self._number(gui, "final_corrector_steps", defaults.final_corrector_steps, 1)
            self.gui_decay = self._number(gui, "decay", float(defaults.decay), 0.1)
            self.gui_snr = self._number(gui, "snr", float(defaults.snr), 0.01)
            self.gui_k = gui.add_slider(KNOBS["k"].label, min=1, max=MAX_SAMPLES, step=1, initial_value=k)
            self.gui_seed = self._number(gui, "seed", 0, 1)
            self.gui_compare = gui.add_checkbox("Compare PC vs FPC", False,
                                                hint="Run PC and FPC from the same initial noise, one row each")
            self.gui_sample = gui.add_button("Sample", color="blue", icon=viser.Icon.PLAYER_PLAY)
            self.gui_stop = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.gui_regenerate = gui.add_button("Regenerate", icon=viser.Icon.REFRESH,
                                                 hint="New samples with a new random seed")

        with gui.add_folder("Progress"):
            self.gui_status = gui.add_markdown("**Status:** idle")
            self.gui_readout = gui.add_markdown("phase —")
            self.gui_progress = gui.add_progress_bar(0.0)

        with gui.add_folder("Timeline"):
            self.gui_timeline = gui.add_slider("Update", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.gui_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.gui_loop = gui.add_checkbox("Loop", True)
            self.gui_speed = gui.add_slider(KNOBS["speed"].label, min=1, max=500, step=1, initial_value=60)

        with gui.add_folder("Record", expand_by_default=False):
            # Wired up in record.py (Recorder): a video or a standalone replay of the run on the timeline.
            self.gui_record_every = self._number(gui, "record_every", 2, 1)
            self.gui_record_fps = self._number(gui, "record_fps", 30, 1)
            self.gui_record_format = gui.add_dropdown("Video format", ("mp4", "gif"), initial_value="mp4")
            self.gui_record_size = gui.add_dropdown("Video size", RECORD_SIZES, initial_value=RECORD_SIZES[0])
            self.gui_record = gui.add_button("Record video", icon=viser.Icon.VIDEO,
                                             hint="Render every n-th update of this run in this tab, captioned with "
                                                  "step, phase and σ(t); saved under recordings/ and downloaded")
            self.gui_export_replay = gui.add_button("Export replay", icon=viser.Icon.FILE_EXPORT,
                                                    hint="A folder that plays this run back in any browser, no Python "
                                                         "needed (viser's client + a .viser recording), downloaded as a zip")
            self.gui_record_progress = gui.add_progress_bar(0.0)
            self.gui_record_status = gui.add_markdown("Sample first, then record the run.")

        with gui.add_folder("Teaching aids"):
            self.gui_poses = gui.add_dropdown("Poses shown", POSE_OPTIONS, initial_value=POSE_OPTIONS[0])
            self.gui_traces = gui.add_checkbox("Trajectories", True, hint="Recent part centres as fading lines")
            self.gui_trace_len = gui.add_slider(KNOBS["trace_len"].label, min=2, max=60, step=1, initial_value=16)
            self.gui_arrows = gui.add_checkbox("Score arrows", False,
                                               hint="σ(t)² × translation score at each part centre: "
                                                    "points at the network's denoised estimate (Tweedie)")
            self.gui_arrow_scale = self._number(gui, "arrow_scale", 1.0, 0.05)

        self.metrics_folder = gui.add_folder("Metrics")
        with self.metrics_folder:
            self.gui_metrics = gui.add_markdown("Metrics appear when a run completes: SCD, PA and CA per sample, "
                                                "QDS and WQDS across samples.")
        # uPlot charts, re-created after each run (series count follows K); None until then.
        self.gui_scd_plot: viser.GuiUplotHandle | None = None
        self.gui_sigma_plot: viser.GuiUplotHandle | None = None

    @staticmethod
    def _number(gui: viser.GuiApi, key: str, value: float, step: float) -> viser.GuiNumberHandle:
        knob = KNOBS[key]
        lo, hi = (int(knob.lo), int(knob.hi)) if knob.integer else (knob.lo, knob.hi)
        return gui.add_number(knob.label, value, min=lo, max=hi, step=step)

    def knob_handles(self) -> dict[str, viser.GuiInputHandle]:
        """The typed-in sampler knobs by `KNOBS` key."""
        return {"steps": self.gui_steps, "corrector_steps": self.gui_corrector,
                "final_corrector_steps": self.gui_final_corrector, "decay": self.gui_decay, "snr": self.gui_snr,
                "k": self.gui_k, "seed": self.gui_seed}

    def sampler_config(self, sampler: str | None = None) -> SamplerConfig:
        """A SamplerConfig from the current knob values (sampler overridable, for comparisons)."""
        return SamplerConfig(
            sampler=sampler or self.gui_sampler.value,
            steps=int(self.gui_steps.value),
            corrector_steps=int(self.gui_corrector.value),
            final_corrector_steps=int(self.gui_final_corrector.value),
            decay=float(self.gui_decay.value),
            snr=float(self.gui_snr.value),
        )
