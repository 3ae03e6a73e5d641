"""Videos of a sampling run: the viewer's Record control, and `scorepa-viz record` (headless chromium).

One capture path for both: for each shown update, the session draws that recorded frame (one atomic
batch), the browser tab renders exactly it (`Session.render_frame` -> viser's `get_render`), the
caption is drawn into the pixels (video.py) and the frame goes to the writer. Headless, the tab is
Debian's chromium driven by Playwright at the video's size, so a video shows what people see.
"""

from __future__ import annotations

import io
import math
import os
import re
import tempfile
import time
import traceback
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Literal

import numpy as np
import viser

from . import scene as sc
from .panels import KNOBS, RECORD_SIZES
from .recording import Cancelled
from .video import VideoWriter, annotate, caption, frame_indices, parse_size, video_format

if TYPE_CHECKING:
    from .session import Resources, Session

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]
CONNECT_TIMEOUT_S = 90.0  # software WebGL on a loaded CPU is slow to start

Progress = Callable[[int, int], None]  # (frames done, frames in all)


def recordings_dir() -> Path:
    """Where the viewer saves videos and replays: recordings/ under the working directory."""
    return Path.cwd() / "recordings"


def run_title(session: "Session") -> str:
    """The first caption line: category, shape, sampler row(s), K; flags an untrained model."""
    recs, shape = session.recordings, session.shape
    names = " vs ".join(r.name for r in recs)
    title = f"Score-PA · {session.res.category} · {shape.record.shape_id} · {names} · K={recs[0].x.shape[1]}"
    return title + (" · UNTRAINED model" if "UNTRAINED" in session.res.model_label else "")


def run_stem(session: "Session") -> str:
    """A file-name stem for this run: category_shape_samplers_timestamp."""
    names = "-".join(r.config.sampler for r in session.recordings)
    stem = f"{session.res.category}_{session.shape.record.shape_id}_{names}_{time.strftime('%Y%m%d-%H%M%S')}"
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", stem)


def camera_pose(client: viser.ClientHandle) -> tuple[np.ndarray, np.ndarray, float]:
    """The tab's current view as (wxyz, position, vertical fov in radians)."""
    cam = client.camera
    return np.array(cam.wxyz), np.array(cam.position), float(cam.fov)


def settle_camera(client: viser.ClientHandle, quiet_s: float = 0.5, timeout_s: float = 10.0) -> None:
    """Wait until the tab stops reporting camera moves (viser's client animates a camera change)."""
    deadline = time.monotonic() + timeout_s
    last, since = client.camera.update_timestamp, time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.05)
        now = client.camera.update_timestamp
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return


def video_framing(session: "Session", aspect: float, fov: float) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) fitting the whole layout into a `aspect` (w / h) frame of vertical `fov`.

    scene.camera_for leaves room for the GUI panel over the right of a ~16:9 page; a video has no
    panel and may have any aspect, so this centres the layout and fits it both ways.
    """
    s, p = session, session.panels
    k = s.recordings[0].x.shape[1] + (1 if s.res.bglobal is not None and p.gui_bglobal.value else 0)
    n_lanes = len(s.recordings)
    # As Session._input_rows: the input-parts grid is drawn behind the rows.
    rows = -(-s.shape.num_parts // sc.INPUT_COLS) if p.gui_reference.value in ("input parts", "both") else 0
    x0, x1 = -sc.SPACING - 0.6, (k - 1) * sc.SPACING + 0.6
    z_far, z_near = sc.layout_z_range(n_lanes, rows)
    centre = np.array([(x0 + x1) / 2, 0.0, (z_far + z_near) / 2])
    tan_v = math.tan(fov / 2)
    direction = np.array([0.0, 0.45, 1.0]) / math.hypot(0.45, 1.0)  # camera_for's elevation (~24 deg)
    # Distance to fit the width of the nearest row (it is closer than the centre, so wider on screen),
    # and the height: the parts and their labels, plus the layout's depth foreshortened.
    fit_w = (x1 - x0) / (2 * 0.9 * tan_v * aspect) + (z_near - centre[2]) * direction[2]
    fit_h = (1.8 + 0.45 * (z_near - z_far)) / (2 * 0.9 * tan_v)
    return centre + max(fit_w, fit_h, 2.8) * direction, centre


def capture_video(session: "Session", path: str | os.PathLike, every: int = 2, fps: float = 30.0,
                  size: tuple[int, int] = (1280, 720), fmt: str | None = None, camera: tuple | None = None,
                  cancel: Callable[[], bool] = lambda: False, on_progress: Progress | None = None) -> Path:
    """Write every `every`-th recorded update of the session's run (and the last) as a captioned video.

    session: a client session (its browser tab renders the frames). size: (width, height), even.
    fmt: "mp4" or "gif" (default: from the extension). camera: (wxyz, position, fov) for every frame
    (default: the tab's view when the capture starts, so orbiting meanwhile does not shake the video).
    Returns the path. Raises ValueError without a recorded run, Cancelled (deleting the partial
    file) when `cancel()` turns true between frames.
    """
    recs = list(session.recordings)
    if not recs:
        raise ValueError("nothing recorded yet: sample first")
    camera = camera if camera is not None else camera_pose(session.target)
    W, H = size
    frames = frame_indices(session.num_frames, every)
    title = run_title(session)
    path = Path(path)
    back_to = session.frame
    writer = VideoWriter(path, fps, fmt or video_format(path))
    try:
        for n, f in enumerate(frames):
            if cancel():
                raise Cancelled
            image = session.render_frame(int(f), H, W, camera)
            writer.append(annotate(image, caption(recs, int(f), title)))
            if on_progress is not None:
                on_progress(n + 1, len(frames))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    finally:
        session.show_frame(back_to)
    return path


class Recorder:
    """The Record folder of one session: "Record video" and "Export replay" over its finished run."""

    def __init__(self, session: "Session"):
        self.session = session
        self.last_path: Path | None = None  # the last file or folder written (for scripts and tests)
        p = session.panels
        p.gui_record.on_click(lambda _: self.record_video())
        p.gui_export_replay.on_click(lambda _: self.export_replay())

    def record_video(self) -> bool:
        """Start recording the run in the background; False (and a notification) when it can't."""
        s = self.session
        if not isinstance(s.target, viser.ClientHandle):
            s.notify("Can't record", "a video is rendered by a browser tab; open the viewer and press Record there.")
            return False
        every, fps = self._every_fps()
        fmt = s.panels.gui_record_format.value
        size = self._size()
        path = recordings_dir() / f"{run_stem(s)}.{fmt}" if s.recordings else None

        def work(cancel) -> None:
            self._status(f"rendering {len(frame_indices(s.num_frames, every))} frames…", 0.0)
            capture_video(s, path, every, fps, size, fmt, cancel=cancel.is_set, on_progress=self._progress)
            data = path.read_bytes()
            s.target.send_file_download(path.name, data, save_immediately=True)
            self.last_path = path
            self._status(f"saved `{_shown(path)}` ({len(data) / 1e6:.1f} MB, {size[0]}×{size[1]}) "
                         f"and sent it to your browser", 100.0)

        return self._start(self._guarded(work, "recording", "Recording"), "record")

    def export_replay(self) -> bool:
        """Start exporting the run as a standalone replay folder (zipped to the browser); False when it can't."""
        from .replay import export_replay

        s = self.session
        every, fps = self._every_fps()
        out = recordings_dir() / f"{run_stem(s)}_replay" if s.recordings else None

        def work(cancel) -> None:
            self._status("exporting the replay…", 0.0)
            export_replay(s, out, every=every, fps=fps, cancel=cancel.is_set, on_progress=self._progress)
            data = zip_folder(out)
            s.target.send_file_download(f"{out.name}.zip", data, save_immediately=True)
            self.last_path = out
            self._status(f"saved `{_shown(out)}/` and sent it to your browser as a zip ({len(data) / 1e6:.1f} MB); "
                         f"serve it with `scorepa-viz replay {_shown(out)}`", 100.0)

        return self._start(self._guarded(work, "export", "Export"), "export")

    # -- helpers -----------------------------------------------------------------------------------
    def _guarded(self, work, what: str, title: str):
        """A background task that reports cancellation and failure in the Record folder, never dies silently."""

        def task(cancel) -> None:
            try:
                work(cancel)
            except Cancelled:
                self._status(f"{what} cancelled", 0.0)
            except Exception as e:
                traceback.print_exc()
                self._status(f"{what} failed: {e}", 0.0)
                self.session.notify(f"{title} failed", f"{type(e).__name__}: {e}", error=True)

        return task

    def _start(self, task, name: str) -> bool:
        s = self.session
        if s.sampling:
            s.notify("Still sampling", "wait for the run to finish, then record it.")
        elif not s.recordings:
            s.notify("Nothing to record", "press Sample first; Record captures the run on the timeline.")
        elif s.busy:
            s.notify("Already recording", "one recording at a time.")
        elif s.run_task(task, name):
            return True
        return False

    def _every_fps(self) -> tuple[int, int]:
        p = self.session.panels
        return self._knob("record_every", p.gui_record_every), self._knob("record_fps", p.gui_record_fps)

    def _knob(self, key: str, handle) -> int:
        value, changed = KNOBS[key].clamp(handle.value)
        if changed:
            handle.value = value
        return int(value)

    def _size(self) -> tuple[int, int]:
        choice = self.session.panels.gui_record_size.value
        if choice == RECORD_SIZES[0]:
            cam = self.session.target.camera
            w, h = int(cam.image_width), int(cam.image_height)
            return (w - w % 2, h - h % 2) if w >= 16 and h >= 16 else (1280, 720)
        return parse_size(choice)

    def _progress(self, done: int, total: int) -> None:
        self._status(f"frame {done} of {total}…", 100.0 * done / max(total, 1))

    def _status(self, text: str, progress: float) -> None:
        p = self.session.panels
        p.gui_record_status.content = text
        p.gui_record_progress.value = progress


def _shown(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def zip_folder(folder: Path) -> bytes:
    """The folder's files as a zip (one top-level directory named like the folder)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, Path(folder.name) / f.relative_to(folder))
    return buf.getvalue()


# -- headless -------------------------------------------------------------------------------------
def check_chromium(executable: str = CHROMIUM) -> None:
    """Raise ValueError (one line) unless the chromium executable exists."""
    if not os.path.exists(executable):
        raise ValueError(f"headless recording needs Debian's chromium at {executable} (apt-get install chromium)")


def launch_chromium(playwright, profile_dir: str | os.PathLike, size: tuple[int, int], executable: str = CHROMIUM):
    """Debian's headless chromium (a fresh profile dir) with a page of `size` (width, height).

    Raises ValueError when the executable is missing: we never download a browser.
    """
    check_chromium(executable)
    return playwright.chromium.launch_persistent_context(
        str(profile_dir), executable_path=executable, headless=True, args=CHROMIUM_ARGS,
        viewport={"width": size[0], "height": size[1]})


def record(out: str | os.PathLike | None = None, *, category: str = "chair", shape: int = 0, sampler: str = "fpc",
           samples: int = 4, seed: int = 0, every: int = 2, fps: float = 30.0, size: tuple[int, int] = (1280, 720),
           gif: bool | None = None, checkpoint: str | os.PathLike | None = None, data: str | os.PathLike | None = None,
           steps: int | None = None, corrector_steps: int | None = None, final_corrector_steps: int | None = None,
           compare: bool = False, replay_out: str | os.PathLike | None = None, resources: "Resources | None" = None,
           chromium: str = CHROMIUM, progress: bool = True) -> dict[str, Path]:
    """Sample one test shape and write its video (`out`) and/or its standalone replay folder (`replay_out`).

    The video is rendered by headless chromium connected to a viewer on 127.0.0.1 (a free port); a
    replay alone needs no browser. resources: shapes and model to use instead of loading `category`'s
    (scripts and tests). Returns {"video": path, "replay": folder} for what was written.
    Raises ValueError (one line) for bad arguments or a missing chromium.
    """
    from ..samplers import SAMPLERS
    from .server import load_models, start_viewer
    from .session import Resources

    if out is None and replay_out is None:
        raise ValueError("nothing to write: pass --out FILE (.mp4 / .gif) and/or --replay-out DIR")
    if sampler not in SAMPLERS:
        raise ValueError(f"--sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if not 1 <= samples <= KNOBS["k"].hi:
        raise ValueError(f"--samples must be in [1, {int(KNOBS['k'].hi)}], got {samples}")
    frame_indices(1, every)  # validates every
    W, H = size
    if W < 16 or H < 16 or W % 2 or H % 2:
        raise ValueError(f"--size must be even and at least 16x16, got {W}x{H}")
    fmt = None
    if out is not None:
        out = Path(out)
        fmt = video_format(out, gif)
        if fmt == "gif" and out.suffix.lower() == ".mp4":
            raise ValueError(f"--gif writes a GIF, but --out is {out.name}: name it .gif")
        if not out.suffix:
            out = out.with_suffix(f".{fmt}")
        VideoWriter(out, fps, fmt)  # validates fps (creates nothing but the folder)
        check_chromium(chromium)
    if resources is None:
        from ..data.h5format import ShapeFile
        from ..paths import test_split

        shapes = ShapeFile(data if data is not None else test_split(category), category=category)
        model, label, bglobal, notes = load_models(category, checkpoint, None)
        for note in notes:
            print(note, flush=True)
        resources = Resources(category, shapes, model, label, bglobal, default_k=samples)
    if not 0 <= shape < len(resources.shapes):
        raise ValueError(f"--shape must be in [0, {len(resources.shapes) - 1}], got {shape}")

    knobs = {"gui_sampler": sampler, "gui_k": samples, "gui_seed": seed, "gui_compare": compare,
             "gui_steps": steps, "gui_corrector": corrector_steps, "gui_final_corrector": final_corrector_steps}
    written: dict[str, Path] = {}
    if out is None:  # a replay needs no browser: a session on a client-less server of its own
        from .replay import private_server
        from .session import Session

        server = private_server()
        session = None
        try:
            session = Session(server, resources)
            _sample(session, shape, knobs, progress)
            written["replay"] = _export(session, replay_out, every, fps, progress)
        finally:
            if session is not None:
                session.close()
            server.stop()
        return written

    from playwright.sync_api import sync_playwright

    viewer = start_viewer(resources, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory(prefix="scorepa-chromium-") as profile:
            ctx = launch_chromium(pw, profile, (W, H), chromium)
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.goto(viewer.url)
                session = viewer.wait_for_session(CONNECT_TIMEOUT_S)
                _sample(session, shape, knobs, progress)
                cam = session.target.camera
                position, look_at = video_framing(session, W / H, float(cam.fov))
                cam.position, cam.look_at = position, look_at  # position first: it drags look_at along
                settle_camera(session.target)
                written["video"] = _capture(session, out, every, fps, (W, H), fmt, progress)
                if replay_out is not None:
                    written["replay"] = _export(session, replay_out, every, fps, progress)
            finally:
                ctx.close()
        return written
    finally:
        viewer.stop()


def _sample(session: "Session", shape: int, knobs: dict, progress: bool) -> None:
    """Load the shape, set the knobs (as typing them would), sample to completion (with a bar)."""
    from tqdm import tqdm

    p = session.panels
    p.gui_shape.value = shape  # its callback loads the shape (nothing to do when already shown)
    for name, value in knobs.items():
        if value is not None:
            getattr(p, name).value = value
    session.sample()
    time.sleep(0.05)
    bar = tqdm(total=None, desc="sampling", unit="update", disable=not progress)
    try:
        while session.sampling:
            recs = session.recordings
            if recs:
                bar.total = sum(r.x.shape[0] - 1 for r in recs)
                bar.n = sum(r.n_updates for r in recs)
                bar.refresh()
            time.sleep(0.1)
        session.wait()
    finally:
        bar.close()
    if session.state != "done":
        raise RuntimeError(f"sampling did not finish: {p.gui_status.content}")


def _capture(session, out, every, fps, size, fmt, progress: bool) -> Path:
    from tqdm import tqdm

    bar = tqdm(total=len(frame_indices(session.num_frames, every)), desc=f"render {Path(out).name}", unit="frame",
               disable=not progress)
    try:
        return capture_video(session, out, every, fps, size, fmt, on_progress=lambda n, _: bar.update(n - bar.n))
    finally:
        bar.close()


def _export(session, replay_out, every, fps, progress: bool) -> Path:
    from tqdm import tqdm

    from .replay import export_replay

    bar = tqdm(total=len(frame_indices(session.num_frames, every)), desc="replay", unit="frame", disable=not progress)
    try:
        return export_replay(session, replay_out, every=every, fps=fps, on_progress=lambda n, _: bar.update(n - bar.n))
    finally:
        bar.close()


def record_cmd(out: Path | None = None, category: Literal["chair", "table", "lamp"] = "chair", shape: int = 0,
               sampler: Literal["fpc", "pc", "fpc-nodecay", "ode"] = "fpc", samples: int = 4, seed: int = 0,
               every: int = 2, fps: float = 30.0, size: str = "1280x720", gif: bool = False,
               checkpoint: Path | None = None, data: Path | None = None, steps: int | None = None,
               corrector_steps: int | None = None, final_corrector_steps: int | None = None,
               compare: bool = False, replay_out: Path | None = None, chromium: str = CHROMIUM) -> None:
    """Record a coarse-to-fine sampling video (mp4 or GIF) of one test shape, headless; and/or export a replay.

    Args:
        out: the video to write; .mp4 (H.264) or .gif (also --gif).
        category: chair, table or lamp.
        shape: index into the test split.
        sampler: fpc, pc, fpc-nodecay or ode.
        samples: K samples side by side (1-10).
        seed: seed of the initial noise.
        every: render every n-th update of the reverse SDE (the last one always).
        fps: frames per second of the video (and of the replay).
        size: video size WIDTHxHEIGHT (rounded down to even); chromium's page is this size.
        gif: force a GIF; without it, the extension of --out decides (.gif or .mp4).
        checkpoint: the score network (default: the shipped one, or an UNTRAINED network).
        data: an HDF5 dataset file (default: the fixed test split).
        steps: N, predictor steps (default: the paper's 250).
        corrector_steps: C, corrector steps per predictor step (default 1).
        final_corrector_steps: C_F, FPC's final correction steps (default 50).
        compare: two rows, PC and FPC from the same initial noise.
        replay_out: also write a standalone replay folder here; without --out, only that (no browser needed).
        chromium: the chromium executable (Debian's; never downloaded).
    """
    written = record(out, category=category, shape=shape, sampler=sampler, samples=samples, seed=seed, every=every,
                     fps=fps, size=parse_size(size), gif=True if gif else None, checkpoint=checkpoint, data=data,
                     steps=steps, corrector_steps=corrector_steps, final_corrector_steps=final_corrector_steps,
                     compare=compare, replay_out=replay_out, chromium=chromium)
    if "video" in written:
        print(f"wrote {written['video']}")
    if "replay" in written:
        print(f"wrote {written['replay']}/ (serve it: scorepa-viz replay {written['replay']})")
