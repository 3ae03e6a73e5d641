"""Videos of a sampling run: which updates to show, the title and captions, the framing, mp4 / GIF writing.

One capture path for the viewer's Record button and for `scorepa-viz record`: for each shown update,
the session draws that recorded frame (one atomic batch), the browser tab renders exactly it
(`Session.render_frame` -> viser's `get_render`), the caption is drawn into the pixels and the frame
goes to the writer. The caption (step, phase, σ(t)) is drawn with PIL rather than taken from viser's
labels: those are HTML overlays, absent from `get_render` and able to lag the scene by a frame.
"""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import imageio.v2 as iio
import matplotlib
import numpy as np
import viser
from PIL import Image, ImageDraw, ImageFont

from . import scene as sc
from .recording import PHASE_LABELS, Cancelled, Recording
from .session import Session

FORMATS = ("mp4", "gif")


def parse_size(size: str) -> tuple[int, int]:
    """"1280x720" -> (1280, 720), rounded down to even numbers (yuv420p needs even sides).

    Raises ValueError for anything else, or a side under 16 pixels.
    """
    try:
        w, h = (int(v) for v in size.lower().replace("×", "x").split("x"))
    except ValueError:
        raise ValueError(f"--size must look like 1280x720, got {size!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"--size must be at least 16x16, got {size!r}")
    return w - w % 2, h - h % 2


def video_format(path: str | os.PathLike, gif: bool | None = None) -> str:
    """'gif' or 'mp4': `gif` when given, else from the file's extension (anything not .gif is mp4)."""
    if gif is not None:
        return "gif" if gif else "mp4"
    return "gif" if Path(path).suffix.lower() == ".gif" else "mp4"


def frame_indices(n_frames: int, every: int) -> np.ndarray:
    """Recorded frames shown in the video: 0, every, 2 every, ... and always the last (the result)."""
    if every < 1:
        raise ValueError(f"--every must be >= 1, got {every}")
    idx = list(range(0, n_frames, every))
    if idx[-1] != n_frames - 1:
        idx.append(n_frames - 1)
    return np.asarray(idx, dtype=np.int64)


@dataclass(frozen=True)
class Caption:
    """What one video frame says: a title, one line per sampler row, and the run's progress in [0, 1]."""

    title: str
    lines: tuple[str, ...]
    progress: float


def caption(recs: list[Recording], frame: int, title: str) -> Caption:
    """The caption of recorded `frame` (clamped per row, as the viewer shows it)."""
    lines = []
    for rec in recs:
        j = min(frame, rec.n_frames - 1)
        phase = PHASE_LABELS.get(rec.phase[j], rec.phase[j])
        step = "—" if j == 0 else f"{rec.step[j] + 1}/{rec.config.steps}"
        name = f"{rec.name}  " if len(recs) > 1 else ""
        lines.append(f"{name}step {step} · {phase} · σ(t) = {rec.sigma[j]:.4g}")
    total = max(r.n_frames for r in recs) - 1
    lines.append(f"update {frame} of {total}")
    return Caption(title, tuple(lines), frame / max(total, 1))


@lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.ImageFont:
    """DejaVu Sans (it has σ): Debian's, else matplotlib's copy, else PIL's default."""
    candidates = ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                  str(Path(matplotlib.__file__).parent / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf")]
    for path in candidates:
        if os.path.exists(path):
            return ImageFont.truetype(path, size)
    return ImageFont.load_default(size)


def annotate(image: np.ndarray, cap: Caption) -> np.ndarray:
    """Draw `cap` onto a render: a translucent box of text top left, a progress bar along the bottom.

    image: (H, W, 3) uint8 RGB, or (H, W, 4) RGBA (composited on white). Returns (H, W, 3) uint8.
    """
    img = Image.fromarray(np.ascontiguousarray(image))
    if img.mode == "RGBA":
        white = Image.new("RGBA", img.size, (255, 255, 255, 255))
        img = Image.alpha_composite(white, img)
    img = img.convert("RGBA")
    W, H = img.size
    size = max(9, round(H / 34))
    font, bold = _font(size), _font(round(size * 1.1))
    overlay = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    pad, gap = round(size * 0.6), round(size * 0.3)
    rows = [(cap.title, bold)] + [(line, font) for line in cap.lines]
    heights = [f.getbbox(text or " ")[3] for text, f in rows]
    width = max(draw.textlength(text, font=f) for text, f in rows)
    box_h = sum(heights) + gap * (len(rows) - 1) + 2 * pad
    draw.rectangle((0, 0, min(W, width + 2 * pad), box_h), fill=(20, 20, 28, 170))
    y = pad
    for (text, f), h in zip(rows, heights):
        draw.text((pad, y), text, font=f, fill=(255, 255, 255, 255))
        y += h + gap
    bar = max(3, H // 90)
    draw.rectangle((0, H - bar, W, H), fill=(20, 20, 28, 90))
    draw.rectangle((0, H - bar, round(W * min(max(cap.progress, 0.0), 1.0)), H), fill=(31, 119, 180, 255))
    return np.asarray(Image.alpha_composite(img, overlay).convert("RGB"))


class VideoWriter:
    """Append (H, W, 3) uint8 frames of one size; `close()` finishes the file.

    mp4: H.264 (libx264, yuv420p, +faststart for the web) through imageio-ffmpeg, streamed to disk.
    GIF: frames are kept palette-quantised (1 byte a pixel) and written by Pillow on close.
    """

    def __init__(self, path: str | os.PathLike, fps: float, fmt: str = "mp4"):
        if fmt not in FORMATS:
            raise ValueError(f"video format must be one of {FORMATS}, got {fmt!r}")
        if not 0 < fps <= 120:
            raise ValueError(f"--fps must be in (0, 120], got {fps}")
        self.path, self.fps, self.fmt = Path(path), float(fps), fmt
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n_frames = 0
        self._size: tuple[int, int] | None = None
        self._gif: list[Image.Image] = []
        self._mp4 = None

    def append(self, frame: np.ndarray) -> None:
        H, W = frame.shape[:2]
        if self._size is None:
            if H % 2 or W % 2:
                raise ValueError(f"frame size must be even for yuv420p, got {W}x{H}")
            self._size = (W, H)
            if self.fmt == "mp4":
                # macro_block_size=1: keep the exact size (imageio would otherwise pad to 16).
                self._mp4 = iio.get_writer(self.path, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                           pixelformat="yuv420p", quality=8, macro_block_size=1,
                                           ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
        elif (W, H) != self._size:
            raise ValueError(f"frame {self.n_frames} is {W}x{H}, the video is {self._size[0]}x{self._size[1]}")
        if self._mp4 is not None:
            self._mp4.append_data(np.ascontiguousarray(frame[..., :3], dtype=np.uint8))
        else:
            rgb = Image.fromarray(np.ascontiguousarray(frame[..., :3], dtype=np.uint8))
            self._gif.append(rgb.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
        self.n_frames += 1

    def close(self) -> Path:
        """Finish the file and return its path. Raises ValueError when no frame was appended."""
        if self.n_frames == 0:
            raise ValueError("no frames to write")
        if self._mp4 is not None:
            self._mp4.close()
            self._mp4 = None
        elif self._gif:
            first, rest = self._gif[0], self._gif[1:]
            # GIF delays are whole centiseconds; loop=0 repeats forever.
            first.save(self.path, save_all=True, append_images=rest, duration=round(1000 / self.fps), loop=0,
                       optimize=False, disposal=1)
            self._gif = []
        return self.path

    def abort(self) -> None:
        """Stop writing and delete the partial file."""
        if self._mp4 is not None:
            self._mp4.close()
            self._mp4 = None
        self._gif = []
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            self.abort()


# -- a session's run as a video ---------------------------------------------------------------------
Progress = Callable[[int, int], None]  # (frames done, frames in all)


def run_title(session: Session) -> str:
    """The first caption line: category, shape, sampler row(s), K; flags an untrained model."""
    recs, shape = session.recordings, session.shape
    names = " vs ".join(r.name for r in recs)
    title = f"Score-PA · {session.res.category} · {shape.record.shape_id} · {names} · K={recs[0].x.shape[1]}"
    return title + (" · UNTRAINED model" if session.res.untrained else "")


def run_stem(session: Session) -> str:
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


def video_framing(session: Session, aspect: float, fov: float) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) fitting the whole layout into a `aspect` (w / h) frame of vertical `fov`.

    scene.camera_for leaves room for the GUI panel over the right of a ~16:9 page; a video has no
    panel and may have any aspect, so this centres the layout and fits it both ways.
    """
    s, p = session, session.panels
    k = s.recordings[0].x.shape[1] + (1 if s.res.bglobal is not None and p.gui_bglobal.value else 0)
    n_lanes = len(s.recordings)
    rows = s.stage.input_rows()  # the input-parts grid is drawn behind the rows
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


def capture_video(session: Session, path: str | os.PathLike, every: int = 2, fps: float = 30.0,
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
    frames = frame_indices(session.frames, every)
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
