"""One viewer session: the state of one browser tab and its threads.

Public API, used alike by the GUI callbacks, the headless recorder and tests:
`sample(config, shape, k, seed)`, `stop()`, `wait()`, `load_shape(i)`, `show_frame(f)`,
`toggle_play()`, and the read-outs `result` (the last run), `frames` (its recorded frame count),
`state`, `frame`. Drawing is the `stage`'s (scene/stage.py), the Metrics folder the `charts`' (charts.py),
the controls the `panels`' (controls/layout.py); videos and replays attach from outside (capture/).

Threads: sampling (`scorepa-sample-*`, worker.py), playback (`scorepa-play-*`, playback.py) and a
task over the finished run (`scorepa-record-*`: a video, a replay) each run in their own `Background`
slot; starting one first cancels and joins what runs, so a session never has two loops. Locks:
`_control` serialises the actions that start or stop threads and is never taken by a worker, so
joining under it cannot deadlock; `drawing` (re-entrant) serialises drawing between the worker, the
player and scrubbing callbacks; `_starting` makes "may a thread start now?" and its start one step.
A finished run starts its own playback with no wait on `_control` (docs/development.md, "Threads").
"""

from __future__ import annotations

import collections
import random
import threading
import time
import traceback
from dataclasses import replace
from typing import Callable

import viser

from ..samplers import SamplerConfig
from .charts import Charts
from .controls.callbacks import wire_controls
from .teaching.forward_noising import ForwardNoising
from .controls.layout import SEED_MAX, Panels, knob
from .trace import RunTrace, RunScores
from .resources import PreparedShape, Resources, prepare_shape
from .runs import Job, RunResult
from .worker import prepare_timeline, sample_run
from .scene.stage import Stage
from .teaching.aids import Teaching
from .playback import play_timeline
from .threads import Background
from .workarounds import drop_spent_removals, limit_malloc_arenas, return_freed_memory

NOTICES_KEPT = 100  # notifications kept for tests and scripts (`notices`); older ones are dropped
EVENTS_KEPT = 200  # thread starts and stops kept (`events`)


class Session:
    """The state, GUI (`self.panels.gui_*`) and scene (`self.stage`) of one client (or, in tests, of the server)."""

    def __init__(self, target: viser.ClientHandle | viser.ViserServer, res: Resources, categories: tuple[str, ...] = ()):
        self.target = target
        self.scene = target.scene
        self.res = res
        self.sde = res.model.sde
        self._control = threading.Lock()
        self.drawing = threading.RLock()
        self._starting = threading.Lock()
        self._quiet = threading.local()
        self._worker = Background("sample", self, join_s=10.0, must_stop=True)
        self._player = Background("play", self, join_s=5.0)
        # A task checks `cancel` between frames; a render times out at 30 s.
        self._task = Background("record", self, join_s=40.0)
        self._rng = random.Random()
        self.closed = False
        self.on_category: Callable[[str], None] | None = None  # the Viewer's switch for the Category selector

        self.shape: PreparedShape | None = None
        self.recordings: list[RunTrace] = []
        self.scores: list[RunScores] = []
        self.state = "idle"  # idle | sampling | metrics | done | stopped | error
        self.frame = 0
        self.revealed = False  # whether the final metrics are on show (only at a scored run's last frame)
        self.stats: dict[str, float] = {}
        self.notices: collections.deque[tuple[str, str]] = collections.deque(maxlen=NOTICES_KEPT)
        # (seconds, thread, event): what started and stopped the threads, for a test that lost a playback.
        self.events: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=EVENTS_KEPT)
        limit_malloc_arenas()

        self.panels = Panels(target.gui, category=res.category, n_shapes=len(res.shapes), model_label=res.model_label,
                             defaults=res.initial_config(), k=res.default_k,
                             has_meshes=res.has_meshes, has_bglobal=res.bglobal is not None,
                             part_counts=res.part_counts(), categories=categories or (res.category,))
        self.stage = Stage(target, self.panels, self.drawing)
        self.charts = Charts(target.gui, self.panels, self)
        wire_controls(self)
        self.noising = ForwardNoising(self)
        self.teaching = Teaching(self)  # ghost, split update, part colours (teaching/aids.py)
        self.load_shape(0)

    # -- read-outs -------------------------------------------------------------------------------
    @property
    def result(self) -> RunResult:
        """The last run as it stands now (recordings grow while sampling)."""
        return RunResult(self.state, self.shape, tuple(self.recordings), tuple(self.scores), dict(self.stats))

    @property
    def frames(self) -> int:
        """Recorded frames of the run: the longest row's (0 before any run)."""
        return max((r.n_frames for r in self.recordings), default=0)

    @property
    def sampling(self) -> bool:
        """Whether a run is sampling or scoring (its thread may live on a moment to start the playback)."""
        return self.state in ("sampling", "metrics") and self._worker.alive

    @property
    def playing(self) -> bool:
        return self._player.alive

    @property
    def busy(self) -> bool:
        """Whether a task (a video being recorded, a replay being exported) is running."""
        return self._task.alive

    # -- actions ---------------------------------------------------------------------------------
    def load_shape(self, index: int) -> None:
        """Cancel any run, show test shape `index` (its references), clear the old samples."""
        index = int(min(max(index, 0), len(self.res.shapes) - 1))
        with self._control:
            self._stop_threads()
            try:
                shape = prepare_shape(self.res, index)
            except Exception as e:  # a corrupt shape must not kill the session
                self.notify("Can't load shape", f"shape {index}: {e}", error=True)
                return
            with self.drawing, self.target.atomic():
                self.shape = shape
                self.recordings, self.scores = [], []
                self.stage.show_shape(shape)
                self.teaching.show_shape(shape)
                self.charts.reset()
                self.noising.refresh()
                self.panels.show_shape(index, shape.record, self.set_quietly)
                self.set_status("idle — press **Sample**")
            self.stage.frame_camera(force=not self.stage.framed)

    def sample(self, config: SamplerConfig | None = None, shape: int | None = None, k: int | None = None,
               seed: int | None = None, compare: bool | None = None) -> None:
        """Start a batched run of K samples of `shape` (two rows, PC and FPC, when comparing) in the background.

        Each argument left None is the panel's current value; given ones are shown in the panel (they
        do not run its callbacks). Raises ValueError for a k or seed out of range.
        """
        p = self.panels
        for key, value in (("k", k), ("seed", seed)):
            if value is not None:
                knob(key).check(key, value)
        if shape is not None and (self.shape is None or shape != self.shape.index):
            self.load_shape(shape)
        if config is None:
            try:
                config = p.sampler_config()
            except ValueError as e:
                self.notify("Invalid sampler settings", str(e), error=True)
                return
        else:
            p.show_config(config, self.set_quietly)
        for handle, value in ((p.gui_k, k), (p.gui_seed, seed), (p.gui_compare, compare)):
            if value is not None:
                self.set_quietly(handle, value)
        if p.gui_compare.value:
            lanes = (("PC", replace(config, sampler="pc")), ("FPC", replace(config, sampler="fpc")))
        else:
            lanes = ((config.sampler.upper(), config),)
        with self._control:
            self._stop_threads()
            if self.shape is None or self.closed:
                return
            job = Job(self.shape, int(p.gui_k.value), int(p.gui_seed.value), lanes)
            with self.drawing:
                self.stage.ensure_lanes(job.k, tuple(name for name, _ in lanes))
            self.state = "sampling"
            self.log_event(f"start a run: N {lanes[0][1].steps}, C_F {lanes[0][1].final_corrector_steps}, K {job.k}")
            self._worker.start(self._run, job)

    def stop(self) -> None:
        """Cancel sampling and replay; returns once their threads have ended."""
        with self._control:
            self._stop_threads()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the current run (sampling and metrics) ends; True when it did in time."""
        return self._worker.join(timeout)

    def show_frame(self, frame: int) -> None:
        """Draw every row at recorded frame `frame` (clamped per row) as one atomic update."""
        if not threading.current_thread().name.startswith("scorepa-"):  # a callback or a script, not our threads
            self.log_event(f"show frame {frame}")
        with self.drawing:
            recs = self.recordings
            if not recs or not self.stage.lanes or self.closed:
                return
            frame = int(min(max(frame, 0), self.frames - 1))
            p = self.panels
            with self.target.atomic():
                p.gui_readout.content = "\n\n".join(self.stage.draw(recs, frame))
                self.teaching.draw(recs, frame)
                total = max(r.x.shape[0] for r in recs) - 1
                p.gui_progress.value = 100.0 * frame / max(total, 1)
                self.set_quietly(p.gui_timeline, frame)
                self.reveal(bool(self.scores) and frame >= self.frames - 1)
                self.charts.follow(recs, self.scores, frame)
            self.frame = frame

    def present(self, on: bool) -> None:  # presentation mode: large caption, shorter labels, panel font; re-framed
        with self.drawing:
            self.panels.show_presentation(on, self.target.gui, self.set_quietly)
            if self.revealed and self.scores:
                self.stage.mark_scores(self.scores)
            self.stage.frame_camera(force=True)  # which sizes the labels and caption (Stage.apply_presentation)

    def reveal(self, on: bool) -> None:
        """Show the final metrics (labels, best marker, table, charts) or hide them until the end is reached."""
        if on == self.revealed:
            return
        self.revealed = on
        if on:
            with self.target.atomic():  # labels, the best-sample outline; then the table and charts
                self.stage.mark_scores(self.scores)
            self.charts.show(self.recordings, self.scores, self.scores[0].curve_frames, self.frames)
        else:
            self.stage.unmark_scores()
            self.charts.reset(waiting=bool(self.scores))

    def random_shape(self) -> None:
        """Load a test shape other than the current one, at random."""
        n = len(self.res.shapes)
        if n > 1 and self.shape is not None:
            self.load_shape(self._rng.choice([i for i in range(n) if i != self.shape.index]))

    def regenerate(self) -> None:
        """Sample again with a new random seed."""
        self.sample(seed=self._rng.randrange(SEED_MAX))

    def refresh_layout(self) -> None:
        """Apply the reference / B-Global visibility choices; move the ground and camera to fit."""
        with self.drawing:
            self.stage.apply_visibility()
            self.stage.place_ground()
        self.stage.frame_camera()

    def rebuild(self) -> None:
        """Recreate every drawn assembly (meshes <-> point clouds), stopping any run first, and redraw the frame."""
        with self._control:
            self._stop_threads()
            with self.drawing:
                self.stage.build_refs()
                if self.recordings:
                    self.stage.ensure_lanes(len(self.stage.lanes[0]), tuple(r.name for r in self.recordings))
                self.revealed = False  # new nodes carry plain labels: show_frame marks them again at the end
        self.show_frame(self.frame)

    def resize_traces(self, trace_len: int) -> None:
        with self.drawing:
            self.stage.resize_traces(trace_len)
        self.show_frame(self.frame)

    def toggle_play(self) -> None:
        """Play / pause the timeline replay."""
        with self._control, self._starting:
            if self.playing:
                self.log_event("pause the player")
                self._player.stop()
                return
            if not self.recordings or self.sampling or self.busy:
                return
            self._start_player(0 if self.frame >= self.frames - 1 else self.frame)

    def _start_player(self, frame: int) -> None:
        """Play the timeline back from `frame` (callers hold _starting)."""
        self.log_event(f"start the player at frame {frame}")
        self._player.stop()
        self.show_frame(frame)
        self.panels.gui_play.label = "Pause"
        self.panels.gui_play.icon = viser.Icon.PLAYER_PAUSE
        self._player.start(play_timeline, self)

    # -- tasks over a finished run (capture/record_panel.py) ---------------------------------------------------
    def run_task(self, fn, name: str = "record") -> bool:
        """Run `fn(cancel: threading.Event)` in a background thread over the recorded run; stops replay first.

        Refused (False) without a recorded run, while sampling, or while another task runs. Sampling,
        loading a shape or closing the session sets `cancel` and joins the thread."""
        with self._control, self._starting:
            if self.closed or not self.recordings or self.sampling or self.busy:
                return False
            self._player.stop()
            self._task.start(fn, kind=name)
            return True

    def adopt_run(self, other: "Session") -> None:
        """Show `other`'s run here: its shape, display settings, recordings and scores (to export a replay)."""
        with self._control:
            self._stop_threads()
            p, q = self.panels, other.panels
            for name in ("gui_reference", "gui_draw_as", "gui_bglobal", "gui_poses", "gui_caption", "gui_equation", "gui_traces",
                         "gui_trace_len", "gui_arrows", "gui_arrow_scale", "gui_k"):
                self.set_quietly(getattr(p, name), getattr(q, name).value)
            recs, scores = list(other.recordings), list(other.scores)
            if other.shape is None or not recs:
                raise ValueError("nothing to show: the other session has no recorded run")
            with self.drawing, self.target.atomic():
                self.shape = other.shape
                self.stage.show_shape(self.shape)
                self.teaching.show_shape(self.shape)
                self.stage.ensure_lanes(recs[0].x.shape[1], tuple(r.name for r in recs))
                self.recordings, self.scores = recs, scores
                self.revealed = False
                self.reveal(False)
                prepare_timeline(self, running=False)
        self.show_frame(other.frame)

    def notify(self, title: str, body: str, error: bool = False) -> None:
        """A notification in the browser (every client, for a server-level session) and in the log."""
        self.notices.append((title, body))
        if error:
            print(f"[scorepa-viz] {title}: {body}", flush=True)
        clients = ([self.target] if isinstance(self.target, viser.ClientHandle)
                   else list(self.target.get_clients().values()))
        for client in clients:
            try:
                client.add_notification(title, body, auto_close_seconds=8.0, color="red" if error else "blue")
            except Exception:  # the client may have just left
                pass

    def close(self) -> None:
        """Stop the threads; for a server-level session, also remove its GUI and scene nodes."""
        with self._control:
            self.closed = True
            self._stop_threads()
        if isinstance(self.target, viser.ViserServer):
            self.target.gui.reset()
            with self.drawing:
                self.stage.remove()

    # -- the sampling thread ---------------------------------------------------------------------
    def _run(self, cancel: threading.Event, job: Job) -> None:
        try:
            sample_run(self, job, cancel)
        except Exception as e:
            traceback.print_exc()
            self.state = "error"
            self.set_status(f"error: {e}")
            self.notify("Sampling failed", f"{type(e).__name__}: {e}", error=True)
        finally:
            self._after_run(cancel)

    def _after_run(self, cancel: threading.Event) -> None:
        if isinstance(self.target, viser.ViserServer):
            drop_spent_removals(self.target)
        return_freed_memory()
        with self.drawing:
            if self.closed:
                return
            prepare_timeline(self, running=False)
            if self.state == "done" and self.panels.gui_record_status.content.startswith("Sample first"):
                self.panels.gui_record_status.content = "Ready: record this run."
        # Play the finished run back at a watchable pace, from this thread: see "Autoplay" above.
        if self.state != "done" or not self.panels.gui_autoplay.value:
            self.log_event(f"run ended {self.state}, no autoplay (autoplay {self.panels.gui_autoplay.value})")
            return
        with self._starting:
            if not cancel.is_set() and not self.closed and not self.busy and self.frames > 1:
                self._start_player(0)
            else:
                self.log_event(f"no autoplay: cancelled {cancel.is_set()}, closed {self.closed}, busy {self.busy}, "
                          f"frames {self.frames}")

    def set_status(self, text: str) -> None:
        """The status line under the Sample button."""
        self.panels.gui_status.content = f"**Status:** {text}"

    def log_event(self, event: str) -> None:
        """Keep `event` in `events`, with the time, the thread and the action that asked for it."""
        caller = next((f.name for f in reversed(traceback.extract_stack(limit=6)[:-2])
                       if f.name not in ("log_event", "_stop_threads", "_start_player")), "?")
        self.events.append((round(time.monotonic(), 3), threading.current_thread().name, f"{event} (from {caller})"))

    # -- thread control (callers hold _control) ---------------------------------------------------
    def _stop_threads(self) -> None:
        self.log_event(f"stop threads: sampling {self._worker.alive}, playing {self._player.alive}, task {self._task.alive}")
        # The sampling thread first: once it has been joined, it can start no playback (see "Autoplay").
        self._task.stop()
        self._worker.stop()
        self._player.stop()

    # -- for the controls (controls/callbacks.py) ------------------------------------------------------------
    def set_quietly(self, handle: viser.GuiInputHandle, value) -> None:
        """Assign a GUI value without running this session's callbacks for it."""
        self._quiet.on = True
        try:
            handle.value = value
        finally:
            self._quiet.on = False

    def is_quiet(self) -> bool:
        """Whether the value being assigned now comes from the session itself (callbacks then do nothing)."""
        return getattr(self._quiet, "on", False)
