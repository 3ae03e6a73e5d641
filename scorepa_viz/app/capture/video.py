"""Videos of a sampling run: which updates to show, the title card and captions, the framing, mp4 / GIF writing.

One capture path for the viewer's Record button and for `scorepa-viz record`. `plan_video` picks the
recorded frame of every video frame: a title card (category, shape, sampler settings), the run
spread evenly in log σ(t) as the playback paces it (or every n-th update), then a hold on the final
assembly with its metrics. For each distinct frame the session draws that recorded frame (one atomic
batch), the browser tab renders exactly it (`render_frame` -> viser's `get_render`), the
caption (step, phase, σ(t); the metrics at the end) is drawn into the pixels with PIL and the frame
goes to the writer, which writes a temporary file that replaces the target only once it reads back
whole (scorepa_viz.atomic).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import viser
import viser.transforms as vtf
from PIL import Image

from ...atomic import check_output_path
from ..trace import Cancelled
from ..scene.stage import FRAME_FOV
from ..session import Session
from .captions import Caption, annotate, caption, metrics_lines, run_title, title_card
from .encode import write_video
from .plan import GIF_MAX_FRAMES, HOLD_S, RENDER_FPS, TITLE_S, plan_video, video_format

Progress = Callable[[int, int], None]  # (renders done, renders in all)


def render_frame(session: Session, frame: int, height: int, width: int, camera: tuple | None = None,
                 timeout: float = 30.0) -> np.ndarray:
    """Show recorded `frame` and return this tab's render of exactly it: (height, width, 3) uint8 RGB.

    camera: (wxyz, position, fov radians) to render from, else the tab's current view. The drawing
    lock is held from drawing to the returned pixels, so scrubbing or replay cannot move the scene
    in between; the render request follows the frame's atomic batch on the same socket, and
    viser's client applies a batch before rendering.
    """
    if not isinstance(session.target, viser.ClientHandle):
        raise RuntimeError("rendering needs a browser tab: this session is not a client's")
    pose = {} if camera is None else dict(wxyz=camera[0], position=camera[1], fov=camera[2])
    with session.drawing:
        session.show_frame(frame)
        return session.target.get_render(height, width, timeout=timeout, **pose)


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


def look_at_wxyz(position, look_at, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """The wxyz orientation of a viser camera at `position` looking at `look_at` (OpenCV axes: +z forward, +y down)."""
    forward = np.asarray(look_at, np.float64) - np.asarray(position, np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, np.float64))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return vtf.SO3.from_matrix(np.stack([right, down, forward], axis=1)).wxyz


def follow_camera(session: Session, frame: int, size: tuple[int, int], fov: float = FRAME_FOV) -> tuple:
    """(wxyz, position, fov) of the viewer's follow-in framing at recorded `frame`, for a video of `size`
    (width, height) with no panel: the layout and σ(t) beyond it (Stage.follow_margin), so the noisy
    start keeps its parts in view and the camera follows them in as they settle."""
    stage, rec = session.stage, session.recordings[0]
    sigma = float(rec.sigma[min(frame, rec.n_frames - 1)])
    margin = stage.follow_margin(stage.layout().corners(), sigma)
    position, look_at = stage.fit_camera(size[0] / size[1], fov, 0.0, margin)
    return look_at_wxyz(position, look_at), position, fov


def video_framing(session: Session, aspect: float, fov: float) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) fitting the whole layout, labels included, into a `aspect` (w / h) frame of
    vertical `fov`: the stage's own fit, with no GUI panel to leave room for."""
    return session.stage.fit_camera(aspect, fov)


def _render(session: Session, frame: int, size: tuple[int, int], camera: tuple, twice: bool) -> np.ndarray:
    """The tab's render of recorded `frame` at exactly `size` (width, height).

    twice: render it again and keep the second. viser's labels lay out their glyphs one browser
    frame after a text change, so the first render after the labels appear (the first frame) or
    change (the final metrics) would show them stale.
    """
    W, H = size
    image = render_frame(session, frame, H, W, camera)
    if twice:
        image = render_frame(session, frame, H, W, camera)
    if image.shape[:2] != (H, W):  # never seen; keep the promise of the asked size anyway
        image = np.asarray(Image.fromarray(image[..., :3]).resize((W, H), Image.Resampling.LANCZOS))
    return image


def _plan(recs: list, fmt: str, fps: float, **kw):
    """The video plan of the longest row (`plan_video`'s keywords); ValueError for a GIF over its frame budget."""
    longest = max(recs, key=lambda r: r.n_frames)
    plan = plan_video(longest.sigma[: longest.n_frames], longest.phase[: longest.n_frames], fps, **kw)
    if fmt == "gif" and plan.n_frames > GIF_MAX_FRAMES:
        raise ValueError(f"a GIF takes at most {GIF_MAX_FRAMES} frames, this one needs {plan.n_frames}: "
                         f"lower --fps or --duration, or write an mp4")
    return plan


def capture_video(session: Session, path: str | os.PathLike, every: int | None = None, fps: float = 30.0,
                  size: tuple[int, int] = (1280, 720), fmt: str | None = None, camera: tuple | None = None,
                  cancel: Callable[[], bool] = lambda: False, on_progress: Progress | None = None, *,
                  frames: int | None = None, duration: float | None = None, render_fps: float | None = RENDER_FPS,
                  title_s: float = TITLE_S, hold_s: float = HOLD_S, seed: int | None = None) -> Path:
    """Write the session's run as a captioned video: a title card, the run, a hold on the result.

    Which updates are shown: `plan_video` (every `every`-th update, or `frames` / `duration` spread
    evenly in log σ(t); default a 10 s video). session: a client session (its browser tab renders
    the frames). size: (width, height), even; the video is exactly that size. fmt: "mp4" or "gif"
    (default: from the extension). camera: (wxyz, position, fov) for every frame (default: the
    viewer's follow-in framing at each frame's σ(t), `follow_camera`: the noisy start wide, then in
    on the parts; orbiting the tab meanwhile does not shake the video). Trajectories are off while
    it renders; the final metrics show only on the held last frame.

    Written atomically: to a temporary file beside `path`, re-opened and its frames counted, then
    renamed over `path`. On any failure, Cancelled (`cancel()` turned true between frames) or an
    interrupt, the temporary file goes and an existing `path` is left as it was. Returns the path.
    Raises ValueError without a recorded run, OutputError (one line) when the disk can't take it.
    """
    recs = list(session.recordings)
    if not recs:
        raise ValueError("nothing recorded yet: sample first")
    path = Path(path)
    fmt = fmt or video_format(path)
    plan = _plan(recs, fmt, fps, frames=frames, duration=duration, every=every, title_s=title_s, hold_s=hold_s,
                 render_fps=render_fps)
    check_output_path(path)
    pose = (lambda f: camera) if camera is not None else (lambda f: follow_camera(session, f, size))
    title = run_title(session)
    last, equation = session.frames - 1, bool(session.panels.gui_equation.value)

    def frames_of_video() -> Iterator[np.ndarray]:
        if plan.title:
            card = title_card(session, size, seed)
            for _ in range(plan.title):
                yield card
        image, shown, done = None, -1, 0
        for f in plan.shown.tolist():
            if f != shown:
                if cancel():
                    raise Cancelled
                shown = f
                raw = _render(session, f, size, pose(f), twice=done == 0 or f == last)
                cap = caption(recs, f, title, equation)
                if f == last and session.scores:  # the metrics arrive with the result, not before
                    cap = Caption(cap.title, cap.lines[:-1] + metrics_lines(recs, session.scores), 1.0, cap.narration)
                image = annotate(raw, cap)
                done += 1
                if on_progress is not None:
                    on_progress(done, plan.renders)
            yield image

    with _video_view(session):
        write_video(path, frames_of_video(), plan.n_frames, fps, fmt)
    return path


@contextlib.contextmanager
def _video_view(session: Session):
    """Within the block trails are off (at high σ they are lines across the view) and so is the
    scene's caption (the video draws the narration as its subtitle, `annotate`); afterwards both are
    back, and the tab shows the frame it showed before."""
    p = session.panels
    back_to, before = session.frame, [(h, h.value) for h in (p.gui_traces, p.gui_caption)]  # handles don't hash
    for handle, _ in before:
        session.set_quietly(handle, False)
    try:
        yield
    finally:
        for handle, value in before:
            session.set_quietly(handle, value)
        session.show_frame(back_to)
