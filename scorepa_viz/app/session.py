"""One viewer session: the state, GUI and scene of one browser tab, and its sampling thread.

Threads. GUI callbacks run on viser's thread pool. Sampling runs in one background thread per session
(`scorepa-sample-*`) and replay in another (`scorepa-play-*`); starting either first cancels and joins
whatever runs, under `_control`, so a session never has two loops. A task (recording a video,
exporting a replay: `run_task`, `scorepa-record-*`) runs over the finished run; sampling, loading a
shape or closing the tab cancels and joins it. The worker records every update and
streams at most `max_fps` frames a second (intermediate frames are dropped to the socket, never to the
recording); each frame is sent inside one `atomic()` block so the browser never shows half a step.
Queuing a viser message never blocks, so the Python side never waits for the browser.

Locks: `_control` serialises starting / stopping threads and is never taken by a worker, so joining
under it cannot deadlock; `_draw` (re-entrant) serialises drawing between the worker, the player and
scrubbing callbacks.
"""

from __future__ import annotations

import colorsys
import random
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch
import viser

from ..data.dataset import collate
from ..data.process import ShapeRecord
from ..geometry import apply_pose7
from ..metrics import assembly_metrics
from ..model import Condition, ScoreNet
from ..samplers import SamplerConfig, default_snr, initial_state, sample_steps
from . import scene as sc
from .panels import DRAW_OPTIONS, KNOBS, POSE_OPTIONS, Panels
from .record import Recorder
from .recording import Cancelled, Recording, RunScores, ShapeTruth, curve_frames, format_scores, score_recording

LANE_RGB = ("rgb(31,119,180)", "rgb(214,39,40)")  # SCD-plot colour families: lane 0 blue-ish, lane 1 red-ish


@dataclass
class Resources:
    """What all sessions share, read-only: the test shapes and the models.

    shapes: anything with len() and [i] -> ShapeRecord (a ShapeFile, or a list in tests).
    """

    category: str
    shapes: Sequence[ShapeRecord]
    model: ScoreNet
    model_label: str
    bglobal: torch.nn.Module | None = None
    max_fps: float = 30.0
    default_k: int = 4
    read_lock: threading.Lock = field(default_factory=threading.Lock)  # h5py reads from many client threads

    def record(self, i: int) -> ShapeRecord:
        with self.read_lock:
            return self.shapes[i]


@dataclass
class PreparedShape:
    """One test shape, ready to sample: tensors (1, P, ...), its condition, its drawing.

    part_pcs (1, P, N, 3); instance (1, P, 20); valid (1, P) bool; cond: the model's Condition for
    this one shape (repeat it to K); gt_pose7 (P, 7) numpy; bglobal_pose7 (P, 7) numpy or None.
    """

    index: int
    record: ShapeRecord
    part_pcs: torch.Tensor
    instance: torch.Tensor
    valid: torch.Tensor
    cond: Condition
    truth: ShapeTruth
    geoms: list[sc.PartGeometry]
    colors: np.ndarray
    gt_pose7: np.ndarray
    ground_y: float  # just under the ground-truth assembly
    label_y: float  # just over it
    bglobal_pose7: np.ndarray | None = None
    bglobal_text: str = ""

    @property
    def num_parts(self) -> int:
        return self.part_pcs.shape[1]


def prepare_shape(res: Resources, index: int) -> PreparedShape:
    """Read shape `index`, collate it, and compute everything that depends only on its parts."""
    rec = res.record(index)
    batch = collate([rec])
    P = batch.part_pcs.shape[1]
    order = batch.order[0].tolist()  # record part index at each slot (identity without shuffling)
    truth = ShapeTruth(batch.part_pcs[0], batch.poses7[0], batch.geo_part_ids[0], batch.contact_points[0], batch.valid[0],
                       batch.sym[0])
    meshes = rec.meshes
    geoms = [sc.PartGeometry(batch.part_pcs[0, p].numpy(), meshes[order[p]] if meshes is not None else None)
             for p in range(P)]
    with torch.inference_mode():
        cond = res.model.condition(batch.part_pcs, batch.instance, batch.valid)
    assembled = apply_pose7(batch.poses7[0], batch.part_pcs[0])  # (P, N, 3)
    shape = PreparedShape(
        index, rec, batch.part_pcs, batch.instance, batch.valid, cond, truth, geoms,
        sc.part_colors(batch.geo_part_ids[0].numpy()), batch.poses7[0].numpy(),
        ground_y=float(assembled[..., 1].min()) - 0.02, label_y=float(assembled[..., 1].max()) + 0.08,
    )
    if res.bglobal is not None:
        with torch.inference_mode():
            pred = res.bglobal.predict(batch.part_pcs, batch.instance, batch.valid)[0]  # (P, 7)
        m = assembly_metrics(truth.part_pcs, pred[None], truth.gt_pose7, truth.geo_part_ids,
                             truth.contact_points, truth.valid, with_diversity=False, sym=truth.sym)
        pa = float(m.part_correct.sum()) / max(m.n_parts, 1)
        shape.bglobal_pose7 = pred.numpy()
        shape.bglobal_text = f"B-Global (deterministic)\nSCD {float(m.scd[0]):.4f}\nPA {100 * pa:.0f}% · CA {100 * float(m.ca[0]):.0f}%"
    return shape


@dataclass(frozen=True)
class _Job:
    shape: PreparedShape
    k: int
    seed: int
    lanes: tuple[tuple[str, SamplerConfig], ...]  # (row name, config) per sampler row


class Session:
    """The state, GUI (`self.panels.gui_*`) and scene of one client (or, in tests, of the server)."""

    def __init__(self, target: viser.ClientHandle | viser.ViserServer, res: Resources):
        self.target = target
        self.scene = target.scene
        self.res = res
        self.sde = res.model.sde
        self._control = threading.Lock()
        self._draw = threading.RLock()
        self._quiet = threading.local()
        self._worker: threading.Thread | None = None
        self._cancel = threading.Event()
        self._player: threading.Thread | None = None
        self._play_cancel = threading.Event()
        self._task: threading.Thread | None = None
        self._task_cancel = threading.Event()
        self._rng = random.Random()
        self.closed = False

        self.shape: PreparedShape | None = None
        self.recordings: list[Recording] = []
        self.scores: list[RunScores] = []
        self.state = "idle"  # idle | sampling | metrics | done | stopped | error
        self.frame = 0
        self.stats: dict[str, float] = {}
        self.notices: list[tuple[str, str]] = []

        self._refs: dict[str, sc.AssemblyNodes] = {}
        self._lanes: list[list[sc.AssemblyNodes]] = []
        self._lane_names: tuple[str, ...] = ()
        self._lanes_key: tuple | None = None  # what the lane nodes were built for (see _layout_key)
        self._best: list[viser.LineSegmentsHandle] = []
        self._ground: viser.GridHandle | None = None
        self._camera_key: tuple | None = None

        try:
            has_meshes = res.record(0).meshes is not None
        except Exception:  # load_shape below reports it
            has_meshes = False
        defaults = SamplerConfig(snr=default_snr(res.category))
        self.panels = Panels(target.gui, category=res.category, n_shapes=len(res.shapes), model_label=res.model_label,
                             defaults=defaults, k=res.default_k, has_meshes=has_meshes,
                             has_bglobal=res.bglobal is not None)
        self._wire()
        self.recorder = Recorder(self)  # the Record folder's buttons
        self.load_shape(0)

    # -- public actions --------------------------------------------------------------------------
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
            with self._draw, self.target.atomic():
                self.shape = shape
                self.recordings, self.scores = [], []
                self._clear_lanes()
                self._build_refs()
                self._reset_metrics_panel()
                p = self.panels
                p.gui_timeline.disabled = p.gui_play.disabled = True
                labels = ", ".join(dict.fromkeys(shape.record.labels)) if shape.record.labels else ""
                p.gui_shape_info.content = (f"`{shape.record.shape_id}` · {shape.num_parts} parts"
                                            + (f" ({labels})" if labels else ""))
                p.gui_readout.content = "phase —"
                p.gui_progress.value = 0.0
                self._set_status("idle — press **Sample**")
            self._frame_camera(force=self._camera_key is None)

    def sample(self, seed: int | None = None) -> None:
        """Start a batched run of K samples (two rows when comparing) in the background."""
        if seed is not None:
            self._set_quietly(self.panels.gui_seed, int(seed))
        p = self.panels
        try:
            if p.gui_compare.value:
                lanes = (("PC", p.sampler_config("pc")), ("FPC", p.sampler_config("fpc")))
            else:
                lanes = ((p.gui_sampler.value.upper(), p.sampler_config()),)
        except ValueError as e:
            self.notify("Invalid sampler settings", str(e), error=True)
            return
        with self._control:
            self._stop_threads()
            if self.shape is None or self.closed:
                return
            job = _Job(self.shape, int(p.gui_k.value), int(p.gui_seed.value), lanes)
            with self._draw:
                self._ensure_lanes(job)
            self._cancel = threading.Event()
            self._worker = threading.Thread(target=self._run, args=(job, self._cancel), daemon=True,
                                            name=f"scorepa-sample-{id(self):x}")
            self.state = "sampling"
            self._worker.start()

    def stop(self) -> None:
        """Cancel sampling and replay; returns once their threads have ended."""
        with self._control:
            self._stop_threads()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the current run (sampling and metrics) ends; True when it did in time."""
        worker = self._worker
        if worker is not None:
            worker.join(timeout)
            return not worker.is_alive()
        return True

    @property
    def sampling(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    @property
    def num_frames(self) -> int:
        return max((r.n_frames for r in self.recordings), default=0)

    def show_frame(self, frame: int) -> None:
        """Draw every row at recorded frame `frame` (clamped per row) as one atomic update."""
        with self._draw:
            recs = self.recordings
            if not recs or not self._lanes or self.closed:
                return
            frame = int(min(max(frame, 0), self.num_frames - 1))
            p = self.panels
            noisy = p.gui_poses.value == POSE_OPTIONS[1]
            trace_len = int(p.gui_trace_len.value) if p.gui_traces.value else 0
            arrow_scale = float(p.gui_arrow_scale.value) if p.gui_arrows.value else 0.0
            lines = []
            with self.target.atomic():
                for rec, nodes in zip(recs, self._lanes):
                    j = min(frame, rec.n_frames - 1)
                    self._draw_lane(rec, nodes, j, noisy, trace_len, arrow_scale)
                    lines.append((f"**{rec.name}** " if len(recs) > 1 else "") + rec.readout(j))
                p.gui_readout.content = "\n\n".join(lines)
                total = max(r.x.shape[0] for r in recs) - 1
                p.gui_progress.value = 100.0 * frame / max(total, 1)
                self._set_quietly(p.gui_timeline, frame)
            self.frame = frame

    def toggle_play(self) -> None:
        """Play / pause the timeline replay."""
        with self._control:
            if self._player is not None and self._player.is_alive():
                self._stop_player()
                return
            if not self.recordings or self.sampling or self.busy:
                return
            if self.frame >= self.num_frames - 1:
                self.show_frame(0)
            self._play_cancel = threading.Event()
            self._player = threading.Thread(target=self._play, args=(self._play_cancel,), daemon=True,
                                            name=f"scorepa-play-{id(self):x}")
            self.panels.gui_play.label = "Pause"
            self.panels.gui_play.icon = viser.Icon.PLAYER_PAUSE
            self._player.start()

    # -- tasks over a finished run (record.py, replay.py) --------------------------------------------
    @property
    def busy(self) -> bool:
        """Whether a task (a video being recorded, a replay being exported) is running."""
        return self._task is not None and self._task.is_alive()

    def run_task(self, fn, name: str = "record") -> bool:
        """Run `fn(cancel: threading.Event)` in a background thread over the recorded run.

        Stops replay first. Refused (False) without a recorded run, while sampling, or while another
        task runs. Sampling, loading a shape or closing the session sets `cancel` and joins the thread.
        """
        with self._control:
            if self.closed or not self.recordings or self.sampling or self.busy:
                return False
            self._stop_player()
            self._task_cancel = threading.Event()
            self._task = threading.Thread(target=fn, args=(self._task_cancel,), daemon=True,
                                          name=f"scorepa-{name}-{id(self):x}")
            self._task.start()
            return True

    def render_frame(self, frame: int, height: int, width: int, camera: tuple | None = None,
                     timeout: float = 30.0) -> np.ndarray:
        """Show recorded `frame` and return this tab's render of exactly it: (height, width, 3) uint8 RGB.

        camera: (wxyz, position, fov radians) to render from, else the tab's current view. The drawing
        lock is held from drawing to the returned pixels, so scrubbing or replay cannot move the scene
        in between; the render request follows the frame's atomic batch on the same socket, and
        viser's client applies a batch before rendering.
        """
        if not isinstance(self.target, viser.ClientHandle):
            raise RuntimeError("rendering needs a browser tab: this session is not a client's")
        pose = {} if camera is None else dict(wxyz=camera[0], position=camera[1], fov=camera[2])
        with self._draw:
            self.show_frame(frame)
            return self.target.get_render(height, width, timeout=timeout, **pose)

    def adopt_run(self, other: "Session") -> None:
        """Show `other`'s run here: its shape, display settings, recordings and scores (to export a replay)."""
        with self._control:
            self._stop_threads()
            p, q = self.panels, other.panels
            for name in ("gui_reference", "gui_draw_as", "gui_bglobal", "gui_poses", "gui_traces",
                         "gui_trace_len", "gui_arrows", "gui_arrow_scale", "gui_k"):
                self._set_quietly(getattr(p, name), getattr(q, name).value)
            recs, scores = list(other.recordings), list(other.scores)
            if other.shape is None or not recs:
                raise ValueError("nothing to show: the other session has no recorded run")
            with self._draw, self.target.atomic():
                self.shape = other.shape
                self._clear_lanes()
                self._build_refs()
                self._ensure_lanes(_Job(self.shape, recs[0].x.shape[1], 0, tuple((r.name, r.config) for r in recs)))
                self.recordings, self.scores = recs, scores
                if scores:
                    self._show_scores(scores[0].curve_frames)
                self._prepare_timeline(running=False)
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
            with self._draw:
                self._clear_lanes()
                for nodes in self._refs.values():
                    nodes.remove()
                self._refs = {}
                if self._ground is not None:
                    self._ground.remove()
                    self._ground = None

    # -- the sampling thread ---------------------------------------------------------------------
    def _run(self, job: _Job, cancel: threading.Event) -> None:
        try:
            self._sample_loop(job, cancel)
        except Exception as e:
            traceback.print_exc()
            self.state = "error"
            self._set_status(f"error: {e}")
            self.notify("Sampling failed", f"{type(e).__name__}: {e}", error=True)
        finally:
            self._after_run()

    def _sample_loop(self, job: _Job, cancel: threading.Event) -> None:
        shape, K, model, sde = job.shape, job.k, self.res.model, self.sde
        valid = shape.valid.expand(K, -1)  # (K, P)
        gen = torch.Generator().manual_seed(job.seed)
        x_T = initial_state(sde, valid, gen)  # (K, P, 6)
        # Every row continues from the same generator state: "Compare" rows share x_T, and each row
        # reproduces what its sampler alone would draw with this seed.
        after_prior = gen.get_state()
        with torch.inference_mode():
            cond = shape.cond.repeat(K)
            lanes = []
            for name, cfg in job.lanes:
                g = torch.Generator()
                g.set_state(after_prior)
                box: dict[str, torch.Tensor] = {}

                def score_fn(x, t, box=box):
                    box["score"] = s = model.score(x, t, cond)  # kept so each frame can show its score
                    return s

                sigma_T = float(sde.marginal_std(torch.tensor(cfg.t0, dtype=torch.float64)))
                rec = Recording.start(name, cfg, x_T, sigma_T)
                lanes.append((iter(sample_steps(score_fn, sde, x_T.clone(), valid, cfg, g)), rec, box))
            with self._draw:
                self.recordings, self.scores = [rec for _, rec, _ in lanes], []
                self._prepare_timeline(running=True)
            total = max(rec.x.shape[0] for _, rec, _ in lanes) - 1
            self._set_status(f"sampling — {total} updates × {K} samples")
            self.show_frame(0)

            interval = 1.0 / max(self.res.max_fps, 1e-3)
            start = next_draw = time.perf_counter()
            frames_sent, active = 1, list(lanes)
            while active and not cancel.is_set():
                for lane in list(active):
                    step = next(lane[0], None)
                    if step is None:
                        active.remove(lane)
                        continue
                    lane[1].append(step, lane[2].get("score"))
                now = time.perf_counter()
                if now >= next_draw:
                    self.show_frame(self.num_frames - 1)
                    frames_sent += 1
                    next_draw = now + interval
            elapsed = time.perf_counter() - start
        self.show_frame(self.num_frames - 1)
        updates = sum(rec.n_updates for _, rec, _ in lanes)
        self.stats = {"updates": updates, "seconds": elapsed, "frames_sent": frames_sent + 1,
                      "updates_per_s": updates / max(elapsed, 1e-9), "frames_per_s": (frames_sent + 1) / max(elapsed, 1e-9)}
        if cancel.is_set():
            self.state = "stopped"
            self._set_status(f"stopped at update {self.num_frames - 1} of {total}")
            return

        self.state = "metrics"
        self._set_status(f"computing metrics… ({updates} updates in {elapsed:.1f} s)")
        metrics_start = time.perf_counter()
        frames = curve_frames(self.num_frames)
        scores = []
        try:
            for rec in self.recordings:
                scores.append(score_recording(rec, shape.truth, frames, cancelled=cancel.is_set))
        except Cancelled:
            self.state = "stopped"
            self._set_status("stopped while computing metrics")
            return
        with self._draw:
            self.scores = scores
            self._show_scores(frames)
        self.stats["metrics_seconds"] = time.perf_counter() - metrics_start
        self.state = "done"
        self._set_status(f"done — {updates} updates in {elapsed:.1f} s "
                         f"({self.stats['updates_per_s']:.0f} updates/s, {self.stats['frames_per_s']:.0f} frames/s streamed)")

    def _after_run(self) -> None:
        with self._draw:
            if self.closed:
                return
            self._prepare_timeline(running=False)

    # -- replay ----------------------------------------------------------------------------------
    def _play(self, cancel: threading.Event) -> None:
        interval = 1.0 / max(self.res.max_fps, 1e-3)
        last = time.perf_counter()
        carry = 0.0
        while not cancel.wait(interval):
            now = time.perf_counter()
            carry += float(self.panels.gui_speed.value) * (now - last)
            last = now
            advance = int(carry)  # faster than the frame rate: skip frames, keep the speed
            if advance < 1:
                continue
            carry -= advance
            frame = self.frame + advance
            if frame > self.num_frames - 1:
                if not self.panels.gui_loop.value:
                    self.show_frame(self.num_frames - 1)
                    break
                frame = 0
            self.show_frame(frame)
        self.panels.gui_play.label = "Play"
        self.panels.gui_play.icon = viser.Icon.PLAYER_PLAY

    # -- thread control (callers hold _control) ---------------------------------------------------
    def _stop_player(self) -> None:
        self._play_cancel.set()
        if self._player is not None and self._player is not threading.current_thread():
            self._player.join(timeout=5.0)
        self._player = None

    def _stop_task(self) -> None:
        self._task_cancel.set()
        task = self._task
        if task is not None and task is not threading.current_thread():
            task.join(timeout=40.0)  # it checks `cancel` between frames; a render times out at 30 s
        self._task = None

    def _stop_threads(self) -> None:
        self._stop_task()
        self._stop_player()
        self._cancel.set()
        worker = self._worker
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout=10.0)
            if worker.is_alive():  # a stuck model call; say so rather than start a second loop silently
                raise RuntimeError("the previous sampling thread did not stop")
        self._worker = None

    # -- drawing helpers (callers hold _draw) -----------------------------------------------------
    def _as_mesh(self) -> bool:
        return self.panels.gui_draw_as.value == DRAW_OPTIONS[0]

    def _build_refs(self) -> None:
        """(Re)create the ground truth, the input parts and B-Global for the current shape."""
        for nodes in self._refs.values():
            nodes.remove()
        s, scene = self.shape, self.scene
        as_mesh = self._as_mesh()
        gt = sc.AssemblyNodes(scene, "/gt", (-sc.SPACING, 0.0, 0.0), s.geoms, s.colors, as_mesh, "ground truth",
                              label_y=s.label_y)
        gt.set_poses(s.gt_pose7)
        inputs = sc.AssemblyNodes(scene, "/input", sc.input_origin(max(len(self._lane_names), 1)), s.geoms, s.colors,
                                  as_mesh, "input parts (canonical frames)", label_y=0.6)
        grid = sc.canonical_grid_positions(s.num_parts)
        inputs.set_poses(np.concatenate([grid, np.tile([1.0, 0, 0, 0], (s.num_parts, 1))], -1))
        self._refs = {"gt": gt, "input": inputs}
        if s.bglobal_pose7 is not None:
            bg = sc.AssemblyNodes(scene, "/bglobal", (self._k_shown() * sc.SPACING, 0.0, 0.0), s.geoms, s.colors,
                                  as_mesh, s.bglobal_text, label_y=s.label_y)
            bg.set_poses(s.bglobal_pose7)
            self._refs["bglobal"] = bg
        self._apply_visibility()
        self._place_ground()

    def _k_shown(self) -> int:
        return len(self._lanes[0]) if self._lanes else int(self.panels.gui_k.value)

    def _input_rows(self) -> int:
        if self.panels.gui_reference.value not in ("input parts", "both") or self.shape is None:
            return 0
        return -(-self.shape.num_parts // sc.INPUT_COLS)

    def _apply_visibility(self) -> None:
        ref = self.panels.gui_reference.value
        if "gt" in self._refs:
            self._refs["gt"].frame.visible = ref in ("ground truth", "both")
            self._refs["input"].frame.visible = ref in ("input parts", "both")
        if "bglobal" in self._refs:
            self._refs["bglobal"].frame.visible = bool(self.panels.gui_bglobal.value)

    def _place_ground(self) -> None:
        if self.shape is None:
            return
        k = self._k_shown() + (1 if "bglobal" in self._refs else 0)
        width, depth, (cx, cz) = sc.ground_extent(k, max(len(self._lane_names), 1), self._input_rows())
        if self._ground is not None:
            self._ground.remove()
        self._ground = self.scene.add_grid("/ground", width=width, height=depth, plane="xz", cell_size=0.25,
                                           section_size=1.0, position=(cx, self.shape.ground_y, cz))

    def _frame_camera(self, force: bool = False) -> None:
        """Point the camera at the whole layout when the layout changed (or when asked)."""
        n_lanes = max(len(self._lane_names), 1)
        k = self._k_shown() + (1 if "bglobal" in self._refs else 0)
        key = (k, n_lanes, self._input_rows())
        if key == self._camera_key and not force:
            return
        self._camera_key = key
        position, look_at = sc.camera_for(k, n_lanes, self._input_rows())
        if isinstance(self.target, viser.ClientHandle):
            # Position first: the client moves the look-at point along with a position change.
            self.target.camera.position = position
            self.target.camera.look_at = look_at
        else:
            self.target.initial_camera.position = position
            self.target.initial_camera.look_at = look_at

    def _clear_lanes(self) -> None:
        for lane in self._lanes:
            for nodes in lane:
                nodes.remove()
        for marker in self._best:
            marker.remove()
        self._lanes, self._lane_names, self._best, self._lanes_key = [], (), [], None

    def _ensure_lanes(self, job: _Job) -> None:
        """Nodes for len(job.lanes) rows of K assemblies; reused when the layout is unchanged."""
        names = tuple(name for name, _ in job.lanes)
        if self._lanes and self._lanes_key == self._layout_key(job):
            self._lane_names = names
            for l, lane in enumerate(self._lanes):
                for k, nodes in enumerate(lane):
                    nodes.label.text = self._sample_label(l, k, names)
                    nodes.set_trace(None)
                    nodes.set_arrows(None, None)
            for marker in self._best:
                marker.visible = False
            return
        self._clear_lanes()
        s = self.shape
        self._lane_names = names
        self._lanes_key = self._layout_key(job)
        trace_len = int(self.panels.gui_trace_len.value)
        for l in range(len(names)):
            self._lanes.append([
                sc.AssemblyNodes(self.scene, f"/lane/{l}/sample/{k}", sc.sample_offset(l, k), s.geoms, s.colors,
                                 self._as_mesh(), self._sample_label(l, k, names), trace_len=trace_len, arrows=True,
                                 label_y=s.label_y)
                for k in range(job.k)
            ])
            self._best.append(self.scene.add_line_segments(
                f"/best/{l}", sc.best_marker_points(l, 0, s.ground_y), colors=sc.BEST_RGB, thickness=4.0,
                thickness_units="screen", visible=False))
        if "bglobal" in self._refs:
            self._refs["bglobal"].frame.position = (job.k * sc.SPACING, 0.0, 0.0)
        self._refs["input"].frame.position = sc.input_origin(len(names))
        self._place_ground()
        self._frame_camera()

    def _layout_key(self, job: _Job) -> tuple:
        return (job.shape.index, id(job.shape), job.k, len(job.lanes), self._as_mesh(), int(self.panels.gui_trace_len.value))

    @staticmethod
    def _sample_label(lane: int, k: int, names: tuple[str, ...]) -> str:
        return f"{names[lane]} #{k}" if len(names) > 1 else f"sample {k}"

    def _draw_lane(self, rec: Recording, nodes: list[sc.AssemblyNodes], j: int, noisy: bool,
                   trace_len: int, arrow_scale: float) -> None:
        pose7 = rec.pose7(j, noisy)  # (K, P, 7)
        centres = None
        if trace_len > 1:
            # Spread the trace over ~1/8 of the run so it stays visible for any N.
            stride = max(1, (rec.x.shape[0] - 1) // (8 * trace_len))
            idx = np.arange(j, -1, -stride)[:trace_len][::-1].copy()
            centres = (rec.x if noisy else rec.x_mean)[idx, :, :, :3].numpy()  # (L', K, P, 3)
        vectors = None
        if arrow_scale > 0 and j > 0:
            vectors = rec.score_t[j].numpy() * (rec.sigma[j] ** 2 * arrow_scale)  # (K, P, 3)
        for k, node in enumerate(nodes):
            node.set_poses(pose7[k])
            node.set_trace(None if centres is None else centres[:, k])
            node.set_arrows(None if vectors is None else pose7[k, :, :3], None if vectors is None else vectors[k])

    def _prepare_timeline(self, running: bool) -> None:
        p = self.panels
        n = self.num_frames
        p.gui_stop.disabled = not running
        p.gui_timeline.disabled = p.gui_play.disabled = running or n < 2
        if n >= 2:
            total = max(r.x.shape[0] for r in self.recordings) - 1
            p.gui_timeline.max = total if running else n - 1

    def _show_scores(self, frames: np.ndarray) -> None:
        """Per-sample labels, the best-sample outline, the metrics table and the two charts."""
        p = self.panels
        tables = []
        with self.target.atomic():
            for l, (rec, s, lane) in enumerate(zip(self.recordings, self.scores, self._lanes)):
                for k, nodes in enumerate(lane):
                    star = "★ best · " if k == s.best else ""
                    nodes.label.text = (f"{star}{self._sample_label(l, k, self._lane_names)}\n"
                                        f"SCD {s.scd[k]:.4f}\nPA {100 * s.pa[k]:.0f}% · CA {100 * s.ca[k]:.0f}%")
                self._best[l].points = sc.best_marker_points(l, s.best, self.shape.ground_y)
                self._best[l].visible = True
                tables.append(format_scores(f"{rec.name} ({rec.config.sampler})", s))
            p.gui_metrics.content = "\n\n".join(tables)
        x = frames.astype(np.float64)
        series = [viser.uplot.Series(label="update")]
        data = [x]
        for l, (rec, s) in enumerate(zip(self.recordings, self.scores)):
            for k in range(s.curve_scd.shape[1]):
                series.append(viser.uplot.Series(label=f"{rec.name} #{k}", stroke=_shade(l, k, s.curve_scd.shape[1]), width=1.5))
                data.append(np.maximum(s.curve_scd[:, k], 1e-6))
        sigma_x = np.arange(self.num_frames, dtype=np.float64)
        sigma_series = [viser.uplot.Series(label="update")]
        sigma_data = [sigma_x]
        for l, rec in enumerate(self.recordings):
            sig = np.concatenate([rec.sigma[: rec.n_frames], np.full(self.num_frames - rec.n_frames, rec.sigma[rec.n_frames - 1])])
            sigma_series.append(viser.uplot.Series(label=f"σ(t) {rec.name}", stroke=LANE_RGB[l % 2], width=2.0))
            sigma_data.append(sig)
        p.gui_scd_plot = self._plot(p.gui_scd_plot, data, series, "SCD of each sample vs update (log)", 1.4)
        p.gui_sigma_plot = self._plot(p.gui_sigma_plot, sigma_data, sigma_series, "σ(t) vs update (log)", 2.0)

    def _plot(self, handle: viser.GuiUplotHandle | None, data: list[np.ndarray], series: list, title: str,
              aspect: float) -> viser.GuiUplotHandle:
        """Update a uPlot chart in place when its series are unchanged, else (re)create it in the Metrics folder."""
        if handle is not None and tuple(handle.series) == tuple(series):
            handle.data = tuple(d.astype(np.float64) for d in data)
            handle.visible = True
            return handle
        if handle is not None:
            handle.remove()
        with self.panels.metrics_folder:
            # Log y; left padding so the y-axis labels are not clipped.
            return self.target.gui.add_uplot(
                tuple(data), tuple(series), title=title, aspect=aspect, padding=(8, 16, 0, 16),
                scales={"x": {"time": False}, "y": {"distr": 3, "log": 10}})

    def _reset_metrics_panel(self) -> None:
        # Hide rather than remove: a removal stays in viser's replay buffer, a hidden chart is reused.
        for handle in (self.panels.gui_scd_plot, self.panels.gui_sigma_plot):
            if handle is not None:
                handle.visible = False
        self.panels.gui_metrics.content = ("Metrics appear when a run completes: SCD, PA and CA per sample, "
                                           "QDS and WQDS across samples.")

    def _set_status(self, text: str) -> None:
        self.panels.gui_status.content = f"**Status:** {text}"

    # -- GUI wiring ------------------------------------------------------------------------------
    def _set_quietly(self, handle: viser.GuiInputHandle, value) -> None:
        """Assign a GUI value without running this session's callbacks for it."""
        self._quiet.on = True
        try:
            handle.value = value
        finally:
            self._quiet.on = False

    def _is_quiet(self) -> bool:
        return getattr(self._quiet, "on", False)

    def _clamped(self, key: str, handle: viser.GuiInputHandle):
        """The handle's value clamped to its knob's range; tells the user when it had to change."""
        knob = KNOBS[key]
        value, changed = knob.clamp(handle.value)
        if changed:
            self._set_quietly(handle, value)
            lo, hi = (int(knob.lo), int(knob.hi)) if knob.integer else (knob.lo, knob.hi)
            self.notify(f"{knob.label} out of range", f"{knob.label} must be in [{lo}, {hi}]; using {value}.")
        return value

    def _wire(self) -> None:
        p = self.panels

        @p.gui_shape.on_update
        def _(_) -> None:
            if not self._is_quiet():
                self.load_shape(int(p.gui_shape.value))

        @p.gui_random.on_click
        def _(_) -> None:
            n = len(self.res.shapes)
            if n > 1:
                choices = [i for i in range(n) if i != int(p.gui_shape.value)]
                p.gui_shape.value = self._rng.choice(choices)  # its callback loads the shape

        @p.gui_reference.on_update
        def _(_) -> None:
            with self._draw:
                self._apply_visibility()
                self._place_ground()
            self._frame_camera()

        @p.gui_bglobal.on_update
        def _(_) -> None:
            with self._draw:
                self._apply_visibility()

        @p.gui_draw_as.on_update
        def _(_) -> None:
            with self._control:
                self._stop_threads()
                with self._draw:
                    self._build_refs()
                    if self.recordings:
                        job = _Job(self.shape, len(self._lanes[0]), 0, tuple((r.name, r.config) for r in self.recordings))
                        self._ensure_lanes(job)
            self.show_frame(self.frame)

        @p.gui_frame_camera.on_click
        def _(_) -> None:
            self._frame_camera(force=True)

        for key, handle in p.knob_handles().items():
            def on_knob(_, key=key, handle=handle) -> None:
                if self._is_quiet():
                    return
                self._clamped(key, handle)
                if self.sampling:  # a knob changed mid-run: restart with it (cancel + join first)
                    self.sample()

            handle.on_update(on_knob)

        for handle in (p.gui_sampler, p.gui_compare):
            @handle.on_update
            def _(_) -> None:
                if not self._is_quiet() and self.sampling:
                    self.sample()

        @p.gui_sample.on_click
        def _(_) -> None:
            self.sample()

        @p.gui_stop.on_click
        def _(_) -> None:
            self.stop()

        @p.gui_regenerate.on_click
        def _(_) -> None:
            self.sample(seed=self._rng.randrange(int(KNOBS["seed"].hi)))

        @p.gui_timeline.on_update
        def _(_) -> None:
            if not self._is_quiet() and not self.sampling:
                self.show_frame(int(p.gui_timeline.value))

        @p.gui_play.on_click
        def _(_) -> None:
            self.toggle_play()

        for key, handle in (("speed", p.gui_speed), ("trace_len", p.gui_trace_len), ("arrow_scale", p.gui_arrow_scale)):
            def on_display(_, key=key, handle=handle) -> None:
                if not self._is_quiet():
                    self._clamped(key, handle)
                    if key == "trace_len":
                        with self._draw:
                            for lane in self._lanes:
                                for nodes in lane:
                                    nodes.resize_trace(self.scene, int(handle.value))
                    self.show_frame(self.frame)

            handle.on_update(on_display)

        for handle in (p.gui_traces, p.gui_arrows, p.gui_poses):
            @handle.on_update
            def _(_) -> None:
                self.show_frame(self.frame)


def _shade(lane: int, k: int, n: int) -> str:
    """A colour per sample in a lane's family (blues for lane 0, reds for lane 1)."""
    hue = (0.58 if lane % 2 == 0 else 0.99) + 0.12 * (k / max(n - 1, 1) - 0.5)
    r, g, b = colorsys.hls_to_rgb(hue % 1.0, 0.35 + 0.3 * (k / max(n - 1, 1)), 0.75)
    return f"rgb({round(r * 255)},{round(g * 255)},{round(b * 255)})"
