"""The GUI of one session: folders of controls and read-outs, handles named `gui_*`.

Only layout lives here; what the controls do is wired up in `callbacks.py` (and the Record folder in
`capture/record_panel.py`). The Sampler folder is generated from SamplerConfig's fields and their knobs
(`sampler_settings.SAMPLER_KNOBS`: range, label, hint, widget): a field added there gets its control here.
"""

from __future__ import annotations

from dataclasses import fields

import viser

from ...constants import MAX_SAMPLES
from ...metrics import CA_THRESHOLD, PA_THRESHOLD, QDS_TAU
from ...sampler_settings import CUSTOM, PRESETS, SAMPLER_KNOBS, Knob, SamplerConfig
from ..pacing import PACES
from .log_slider import LogSlider

REFERENCE_OPTIONS = ("ground truth", "input parts", "both", "none")
DRAW_OPTIONS = ("meshes", "point clouds")
POSE_OPTIONS = ("noise-free mean x̄", "with noise x")
RECORD_SIZES = ("browser window", "1280x720", "1280x800", "1920x1080", "640x360")  # video sizes offered by Record
SEED_MAX = 2**31 - 1

# Presentation mode's panel font: viser's client is styled by Mantine, whose sizes are CSS variables;
# a style element in the panel resizes them for the whole page.
PRESENT_CSS = ("<style>:root{--mantine-font-size-xs:15px;--mantine-font-size-sm:17px;"
               "--mantine-font-size-md:19px}</style>")

# The other typed-in numbers: what a run is of (K, seed) and how it is shown and recorded.
VIEW_KNOBS: dict[str, Knob] = {
    "k": Knob("K samples", 1, MAX_SAMPLES, True),
    "seed": Knob("Seed", 0, SEED_MAX, True),
    "speed": Knob("Playback length (s)", 1, 120, step=0.5),
    "trace_len": Knob("Trace length", 2, 60, True),
    "arrow_scale": Knob("Arrow scale", 0.01, 10.0, step=0.05),
    "record_length": Knob("Video length (s)", 0, 120, step=0.5),
    "record_every": Knob("Every n-th update (1-100)", 1, 100, True),
    "record_fps": Knob("Video fps", 1, 60, True),
}


def knob(key: str) -> Knob:
    """Any typed-in number or choice of the panel by key: a sampler knob (SAMPLER_KNOBS) or a view one."""
    return SAMPLER_KNOBS[key] if key in SAMPLER_KNOBS else VIEW_KNOBS[key]


# viser's markdown takes no hint, so the metrics are explained in a folder of their own.
METRIC_HELP = "\n".join((
    "- **SCD**: shape chamfer distance between the assembled and the true point clouds (mean squared "
    "nearest-point distance, both ways); lower is better.",
    f"- **PA**: share of parts whose chamfer to the truth is below {PA_THRESHOLD}.",
    f"- **CA**: share of touching part pairs whose contact points end up closer than {CA_THRESHOLD} (squared).",
    f"- **QDS**: mean SCD between the K samples, counting only samples with CA > {QDS_TAU}; **WQDS** weights "
    "each pair by CA_i × CA_j instead. Higher: varied and still well connected.",
    "- **★**: the sample with the lowest SCD.",
    "- **What they do not see**: PA scores each part on its own, so two parts that pass through each "
    "other (a pedestal's disc through a table top) can both count as placed; CA checks only the contacts "
    "the true shape has, and a sample can look right with CA low when its parts touch a few millimetres "
    "off the true contact points."))


def shape_choices(part_counts: list[int]) -> dict[str, int]:
    """Dropdown label -> shape index, fewest parts first: {"#3 · 2 parts": 3, ...}."""
    order = sorted(range(len(part_counts)), key=lambda i: (part_counts[i], i))
    return {f"#{i} · {part_counts[i]} parts": i for i in order}


def choice_of(choices: dict[str, int], index: int) -> str:
    """The label of shape `index` among `choices` ("—" when there are none)."""
    return next((label for label, i in choices.items() if i == index), "—")


def sampler_fields() -> list[str]:
    """SamplerConfig's field names, in declaration order."""
    return [f.name for f in fields(SamplerConfig)]


class Panels:
    """All controls of one session, built into `gui` (a client's or the server's GuiApi)."""

    def __init__(self, gui: viser.GuiApi, *, category: str, n_shapes: int, model_label: str,
                 defaults: SamplerConfig, k: int, has_meshes: bool, has_bglobal: bool, part_counts=(),
                 categories: tuple[str, ...] = ()):
        self.category = category  # whose r the presets use (SamplerConfig.preset)
        self.gui_header = gui.add_markdown(f"**Score-PA part assembly** · {category} · {n_shapes} test shapes\n\n{model_label}")
        # Sample and its status first: they must be in view on a laptop screen without scrolling.
        self.gui_sample = gui.add_button("Sample", color="blue", icon=viser.Icon.PLAYER_PLAY,
                                         hint="Draw K assemblies of this shape with the sampler below, then play them back")
        self.gui_stop = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.gui_status = gui.add_markdown("**Status:** idle")
        self.gui_help = gui.add_button("? Help", hint="The keys, and what each folder is for")

        self._shape_folder(gui, category, tuple(categories) or (category,), n_shapes, has_meshes, has_bglobal,
                           list(part_counts))
        self._sampler_folder(gui, defaults, k)
        self._progress_folder(gui)
        self._timeline_folder(gui)
        self._record_folder(gui)
        self._teaching_folder(gui)
        self._metrics_folder(gui)

    def _shape_folder(self, gui: viser.GuiApi, category: str, categories: tuple[str, ...], n_shapes: int,
                      has_meshes: bool, has_bglobal: bool, part_counts: list[int]) -> None:
        with gui.add_folder("Shape"):
            self.gui_category = gui.add_dropdown("Category", categories, initial_value=category,
                                                 disabled=len(categories) < 2,
                                                 hint="Load another category's model and test shapes (no restart)")
            # A one-shape file still gets a usable slider: max must exceed min.
            self.gui_shape = gui.add_slider("Shape index", min=0, max=max(n_shapes - 1, 1), step=1, initial_value=0,
                                            disabled=n_shapes < 2)
            # Every shape by its part count, fewest first: a lecture starts with easy shapes.
            self.shape_choices = shape_choices(part_counts)
            self.gui_shape_by_parts = gui.add_dropdown(
                "By part count", tuple(self.shape_choices) or ("—",), initial_value=choice_of(self.shape_choices, 0),
                disabled=len(self.shape_choices) < 2, hint="Every test shape, fewest parts first")
            self.gui_random = gui.add_button("Random shape", disabled=n_shapes < 2)
            self.gui_shape_info = gui.add_markdown("")
            self.gui_reference = gui.add_dropdown("Reference", REFERENCE_OPTIONS, initial_value="both",
                                                  hint="The input parts in their canonical frames, the ground-truth assembly, or both")
            self.gui_draw_as = gui.add_dropdown("Draw parts as", DRAW_OPTIONS if has_meshes else DRAW_OPTIONS[1:],
                                                initial_value=DRAW_OPTIONS[0] if has_meshes else DRAW_OPTIONS[1])
            self.gui_bglobal = gui.add_checkbox("Show B-Global", True, visible=has_bglobal,
                                                hint="The deterministic B-Global baseline's single answer, right of the samples")
            self.gui_frame_camera = gui.add_button("Frame all")

    def _sampler_folder(self, gui: viser.GuiApi, defaults: SamplerConfig, k: int) -> None:
        with gui.add_folder("Sampler"):
            self.gui_preset = gui.add_dropdown(
                "Preset", (*PRESETS, CUSTOM), initial_value=defaults.preset_name(self.category),
                hint="default: the paper's N 250 + C_F 50, K 4 in about a second. quality: N 500, twice the "
                     "time, more samples with every part placed. custom: the knobs below match neither")
            # One control per SamplerConfig field, named gui_<field> (gui_sampler, gui_steps, ...).
            self.sampler_handles: dict[str, viser.GuiInputHandle] = {}
            for name in sampler_fields():
                handle = self._control(gui, SAMPLER_KNOBS[name], getattr(defaults, name))
                self.sampler_handles[name] = handle
                setattr(self, f"gui_{name}", handle)
            self.gui_k = gui.add_slider(VIEW_KNOBS["k"].label, min=1, max=MAX_SAMPLES, step=1, initial_value=k,
                                        hint="How many assemblies to draw at once, from independent noise. Paper: 10.")
            self.gui_seed = self._control(gui, VIEW_KNOBS["seed"], 0, "The random seed: the same seed redraws the same samples")
            self.gui_compare = gui.add_checkbox("Compare PC vs FPC", False,
                                                hint="Run PC and FPC from the same initial noise, one row each")
            self.gui_reset = gui.add_button("Reset to defaults", icon=viser.Icon.ARROW_BACK_UP,
                                            hint="Every knob above back to the category's defaults (the paper's, "
                                                 "with r tuned per category), K to its start value, seed 0")
            self.gui_regenerate = gui.add_button("Regenerate", icon=viser.Icon.REFRESH,
                                                 hint="New samples with a new random seed")

    def _progress_folder(self, gui: viser.GuiApi) -> None:
        with gui.add_folder("Progress"):
            self.gui_readout = gui.add_markdown("phase —")
            self.gui_progress = gui.add_progress_bar(0.0)

    def _timeline_folder(self, gui: viser.GuiApi) -> None:
        with gui.add_folder("Timeline"):
            self.gui_timeline = gui.add_slider("Update", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.gui_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.gui_loop = gui.add_checkbox("Loop", False,
                                             hint="Start the playback again from the noise each time it ends. "
                                                  "Off: it plays once and rests on the result, with the metrics")
            self.gui_speed = gui.add_slider(VIEW_KNOBS["speed"].label, min=1, max=120, step=0.5, initial_value=10.0,
                                            hint="Seconds the whole run takes to play back, then it rests on the result (unless Loop is on)")
            self.gui_pace = gui.add_dropdown("Timeline pace", PACES, initial_value=PACES[0],
                                             hint="Even in log σ(t): each halving of the noise gets the same time, "
                                                  "the final correctors a short share. Updates: every update the same time.")
            self.gui_autoplay = gui.add_checkbox("Play back after sampling", True,
                                                 hint="When a run finishes, play it back from the start at this pace")

    def _record_folder(self, gui: viser.GuiApi) -> None:
        # Hidden until a recorder is attached (recorder.Recorder, by the viewer), which wires it up.
        self.record_folder = gui.add_folder("Record", expand_by_default=False, visible=False)
        with self.record_folder:
            self.gui_record_length = self._control(gui, VIEW_KNOBS["record_length"], 10.0,
                                                   "Seconds of video: a title card, the run evenly in log σ(t), a hold "
                                                   "on the result. 0: one frame per n-th update instead")
            self.gui_record_every = self._control(gui, VIEW_KNOBS["record_every"], 2,
                                                  "Used when Video length is 0: every n-th update (and the last), 1 to 100")
            self.gui_record_fps = self._control(gui, VIEW_KNOBS["record_fps"], 30)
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

    def _teaching_folder(self, gui: viser.GuiApi) -> None:
        with gui.add_folder("Teaching aids"):
            self.gui_present = gui.add_checkbox("Presentation mode", False,
                                                hint="For a lecture hall: large caption and labels, a larger panel "
                                                     "font (also --present, or ?present=1 in a link)")
            self.gui_present_style = gui.add_html("")  # the panel's larger font while presenting (PRESENT_CSS)
            self.gui_caption = gui.add_checkbox("Caption", True,
                                                hint="Over the samples, in plain words: what the update shown does")
            self.gui_equation = gui.add_checkbox("Caption's equation", False,
                                                 hint="Add the update's equation under the caption")
            self.gui_poses = gui.add_dropdown("Poses shown", POSE_OPTIONS, initial_value=POSE_OPTIONS[0])
            self.gui_traces = gui.add_checkbox("Trajectories", False, hint="Recent part centres as fading lines")
            self.gui_trace_len = gui.add_slider(VIEW_KNOBS["trace_len"].label, min=2, max=60, step=1, initial_value=16)
            self.gui_arrows = gui.add_checkbox("Score arrows", False,
                                               hint="σ(t)² × translation score at each part centre: "
                                                    "points at the network's denoised estimate (Tweedie)")
            self.gui_arrow_scale = self._control(gui, VIEW_KNOBS["arrow_scale"], 1.0)

    def _metrics_folder(self, gui: viser.GuiApi) -> None:
        self.metrics_folder = gui.add_folder("Metrics")
        with self.metrics_folder:
            self.gui_failed = gui.add_checkbox("Failed contacts in red", True,
                                               hint="On the result: a red segment between the two contact points "
                                                    "of each contact a sample got wrong (what CA counts)")
            with gui.add_folder("What the metrics mean", expand_by_default=False):
                self.gui_metrics_help = gui.add_markdown(METRIC_HELP)
            self.gui_metrics = gui.add_markdown("")
        # uPlot charts (charts.py), re-created when their series change; None until the first run.
        self.gui_scd_plot: viser.GuiUplotHandle | None = None
        self.gui_sigma_plot: viser.GuiUplotHandle | None = None

    @staticmethod
    def _control(gui: viser.GuiApi, knob: Knob, value, hint: str | None = None) -> viser.GuiInputHandle:
        """A dropdown for a knob with choices, a log slider for one spanning decades, a slider (number box
        beside it) when it has marks, else a number input; `hint` overrides the knob's own."""
        hint, marks = hint or knob.hint, knob.marks
        if knob.choices:
            return gui.add_dropdown(knob.label, knob.choices, initial_value=value, hint=hint)
        lo, hi = (int(knob.lo), int(knob.hi)) if knob.integer else (knob.lo, knob.hi)
        value = int(value) if knob.integer else float(value)
        if knob.log:
            return LogSlider(gui, knob, value, hint)
        if marks is not None:  # every tick labelled with its value (a bare number draws an unlabelled tick)
            return gui.add_slider(knob.label, min=lo, max=hi, step=knob.step, initial_value=value,
                                  marks=tuple((m, f"{m:g}") for m in marks if lo <= m <= hi), hint=hint)
        return gui.add_number(knob.label, value, min=lo, max=hi, step=knob.step, hint=hint)

    def number_boxes(self) -> list[viser.GuiInputHandle]:
        """Every control with a number box (number inputs and sliders), for `controls.show_numbers_again`."""
        handles = [*self.number_handles().values(), self.gui_speed, self.gui_trace_len,
                   self.gui_arrow_scale, self.gui_record_every, self.gui_record_fps]
        return [h for h in handles if isinstance(h, (viser.GuiNumberHandle, viser.GuiSliderHandle))]

    def number_handles(self) -> dict[str, viser.GuiInputHandle]:
        """The typed-in numbers that define a run, by knob key (the sampler's, K and the seed)."""
        numbers = {name: h for name, h in self.sampler_handles.items() if not SAMPLER_KNOBS[name].choices}
        return {**numbers, "k": self.gui_k, "seed": self.gui_seed}

    def sampler_config(self, sampler: str | None = None) -> SamplerConfig:
        """A SamplerConfig from the current control values (sampler overridable, for comparisons)."""
        values = {}
        for name, handle in self.sampler_handles.items():
            knob = SAMPLER_KNOBS[name]
            values[name] = handle.value if knob.choices else int(handle.value) if knob.integer else float(handle.value)
        if sampler is not None:
            values["sampler"] = sampler
        return SamplerConfig(**values)

    def show_shape(self, index: int, record, set_value) -> None:
        """A newly loaded shape: its index in both pickers, its name and parts, no run on the timeline yet."""
        set_value(self.gui_shape, index)
        if self.shape_choices:
            set_value(self.gui_shape_by_parts, choice_of(self.shape_choices, index))
        self.gui_timeline.disabled = self.gui_play.disabled = True
        labels = ", ".join(dict.fromkeys(record.labels)) if record.labels else ""
        self.gui_shape_info.content = f"`{record.shape_id}` · {record.num_parts} parts" + (f" ({labels})" if labels else "")
        self.gui_readout.content = "phase —"
        self.gui_progress.value = 0.0

    def show_presentation(self, on: bool, gui: viser.GuiApi, set_value) -> None:
        """Presentation mode's panel: the checkbox, the larger font, a wider panel."""
        set_value(self.gui_present, on)
        self.gui_present_style.content = PRESENT_CSS if on else ""
        gui.configure_theme(control_width="large" if on else "medium")

    def show_config(self, config: SamplerConfig, set_value) -> None:
        """Show `config` in the controls, its preset's name too; `set_value(handle, value)` assigns without
        running callbacks."""
        for name, handle in self.sampler_handles.items():
            set_value(handle, getattr(config, name))
        set_value(self.gui_preset, config.preset_name(self.category))

    def show_preset(self, set_value) -> None:
        """Name in the Preset dropdown the preset the knobs now match, or custom."""
        try:
            name = self.sampler_config().preset_name(self.category)
        except ValueError:  # knobs that make no valid config (eps past t0) are no preset
            name = CUSTOM
        set_value(self.gui_preset, name)
