"""Videos of a sampling run: which updates to show, the title card and captions, the framing, mp4 / GIF writing.

One capture path for the viewer's Record button and for `scorepa-viz record`. `plan_video` picks the
recorded frame of every video frame: a title card (category, shape, sampler settings), the run
spread evenly in log σ(t) as the playback paces it (or every n-th update), then a hold on the final
assembly with its metrics. For each distinct frame the session draws that recorded frame (one atomic
batch), the browser tab renders exactly it (`Session.render_frame` -> viser's `get_render`), the
caption (step, phase, σ(t); the metrics at the end) is drawn into the pixels with PIL and the frame
goes to the writer, which writes a temporary file that replaces the target only once it reads back
whole (scorepa_viz.atomic).
"""

from __future__ import annotations

import errno
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable, Iterator

import imageio_ffmpeg
import matplotlib
import numpy as np
import viser
from PIL import Image, ImageDraw, ImageFont

from ..atomic import MIN_FREE_BYTES, atomic_path, check_output_path
from .pacing import PACES, video_frames
from .recording import PHASE_LABELS, Cancelled, Recording, RunScores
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


TITLE_S = 1.0  # the title card (category, shape, sampler settings) opens a video for this long
HOLD_S = 1.5  # the final assembly, with its metrics, stays on screen this long at the end
# Distinct renders per second of video; the frames between repeat the last render. A render costs
# ~0.5-0.9 s in headless chromium's software WebGL here (benchmarks/record.py), so rendering all 30
# frames of a second would take ~20 s of wall time per second of video.
RENDER_FPS = 10.0
GIF_FPS = 10.0  # GIFs default to fewer frames a second: each frame is a full palette image
GIF_MAX_FRAMES = 200  # the GIF frame budget (20 s at GIF_FPS); more is refused, not written
DEFAULT_DURATION_S = 10.0


@dataclass(frozen=True)
class VideoPlan:
    """What a video shows, frame by frame: `title` frames of the title card, then `shown`.

    shown: (n,) recorded frame index of each video frame after the title card, the hold on the
    final frame included. Consecutive equal entries are rendered once.
    """

    title: int
    shown: np.ndarray
    fps: float

    @property
    def n_frames(self) -> int:
        return self.title + len(self.shown)

    @property
    def renders(self) -> int:
        """Distinct renders the plan needs (a run of equal frames is one)."""
        s = self.shown
        return int(len(s) and 1 + np.count_nonzero(s[1:] != s[:-1]))

    @property
    def seconds(self) -> float:
        return self.n_frames / self.fps


def plan_video(sigma: np.ndarray, phase: list[str], fps: float, *, frames: int | None = None,
               duration: float | None = None, every: int | None = None, title_s: float = TITLE_S,
               hold_s: float = HOLD_S, render_fps: float | None = RENDER_FPS, pace: str = PACES[0]) -> VideoPlan:
    """Which recorded frame each video frame shows.

    sigma, phase: (F,) of the run's longest row. Give one of `frames` (video frames in all, title
    and hold included), `duration` (seconds of video at `fps`) or `every` (every n-th update and the
    last, one video frame each, then the title and hold around them). With frames or duration the
    run's frames are spread as the playback paces them (`pacing.video_frames`: evenly in log σ(t) by
    default), at most `render_fps` distinct ones per second of video. A video too short for its
    title and hold drops the title first, then shortens the hold. Raises ValueError (one line).
    """
    n = len(sigma)
    if n < 1:
        raise ValueError("nothing recorded yet: sample first")
    if not 0 < fps <= 120:
        raise ValueError(f"--fps must be in (0, 120], got {fps}")
    if sum(v is not None for v in (frames, duration, every)) > 1:
        raise ValueError("give one of --frames, --duration and --every")
    title, hold = round(title_s * fps), round(hold_s * fps)
    if every is not None:
        idx = frame_indices(n, every)
        return VideoPlan(title, np.concatenate([idx, np.full(hold, n - 1, np.int64)]), float(fps))
    if frames is None:
        duration = DEFAULT_DURATION_S if duration is None else duration
        if not 0 < duration <= 600:
            raise ValueError(f"--duration must be in (0, 600] seconds, got {duration:g}")
        frames = max(round(duration * fps), 2)
    if not 2 <= frames <= 600 * fps:
        raise ValueError(f"--frames must be in [2, {int(600 * fps)}], got {frames}")
    if frames - title - hold < 2:
        title = 0
        hold = max(min(hold, frames - 2), 0)
    run = frames - title - hold
    if render_fps is not None and render_fps < fps:
        run_renders = max(2, math.ceil(run * render_fps / fps))
    else:
        run_renders = run
    if n == 1:
        picks = np.zeros(1, np.int64)
    else:
        picks = video_frames(sigma, phase, min(run_renders, run, n), pace)
    # Video frame i of the run shows render round(i (R - 1) / (run - 1)): the first and last frames
    # are the first and last renders, and each render holds for about run / R frames.
    which = np.round(np.arange(run) * (len(picks) - 1) / max(run - 1, 1)).astype(np.int64)
    shown = np.concatenate([picks[which], np.full(hold, n - 1, np.int64)])
    return VideoPlan(title, shown, float(fps))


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
    """Append (H, W, 3) uint8 frames of one size to `path`; `close()` finishes the file.

    Frames are piped raw to the ffmpeg that imageio-ffmpeg bundles. mp4: H.264 (libx264, yuv420p,
    +faststart for the web), streamed to disk. GIF: frames are streamed losslessly (PNG in Matroska)
    to `<path>.frames.mkv` beside it, then ffmpeg makes one palette for the whole clip (palettegen)
    and maps every frame to it with an ordered dither (paletteuse): a shared palette keeps the
    colours steady, and the ordered dither keeps unchanged pixels unchanged, so each GIF frame
    stores only the rectangle that moved. ffmpeg's messages are kept, not printed: a full disk is an
    OSError(ENOSPC), any other failure a one-line ValueError. Writes in place: `write_video` points
    it at a temporary file (scorepa_viz.atomic).
    """

    def __init__(self, path: str | os.PathLike, fps: float, fmt: str = "mp4"):
        if fmt not in FORMATS:
            raise ValueError(f"video format must be one of {FORMATS}, got {fmt!r}")
        if not 0 < fps <= 120:
            raise ValueError(f"--fps must be in (0, 120], got {fps}")
        self.path, self.fps, self.fmt = Path(path), float(fps), fmt
        self.n_frames = 0
        self._size: tuple[int, int] | None = None
        self._proc: subprocess.Popen | None = None
        self._log = None
        self._frames_file = self.path.with_name(self.path.name + ".frames.mkv") if fmt == "gif" else None

    def append(self, frame: np.ndarray) -> None:
        H, W = frame.shape[:2]
        if self._size is None:
            if H % 2 or W % 2:
                raise ValueError(f"frame size must be even for yuv420p, got {W}x{H}")
            self._size = (W, H)
            self._start(W, H)
        elif (W, H) != self._size:
            raise ValueError(f"frame {self.n_frames} is {W}x{H}, the video is {self._size[0]}x{self._size[1]}")
        if self.fmt == "gif" and self.n_frames >= GIF_MAX_FRAMES:
            raise ValueError(f"a GIF takes at most {GIF_MAX_FRAMES} frames; make it shorter, or an mp4")
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame[..., :3], dtype=np.uint8).tobytes())
        except BrokenPipeError:  # ffmpeg stopped (a full disk, say): say why
            self._finish()
            raise ValueError(f"{self.path}: ffmpeg stopped taking frames") from None
        self.n_frames += 1

    def _start(self, W: int, H: int) -> None:
        if self.fmt == "mp4":
            out = ["-c:v", "libx264", "-preset", "medium", "-crf", "23", "-pix_fmt", "yuv420p",
                   "-movflags", "+faststart", "-f", "mp4", str(self.path)]
        else:
            out = ["-c:v", "png", "-f", "matroska", str(self._frames_file)]
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{W}x{H}", "-r", f"{self.fps:g}", "-i", "-", *out]
        self._log = tempfile.TemporaryFile()
        # Its own session: a terminal's Ctrl-C reaches us, and we stop ffmpeg (abort), not it on its own.
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                      start_new_session=True)

    def _finish(self) -> None:
        """Close ffmpeg's input and wait for it; raise (see the class) if it failed."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
        except BrokenPipeError:
            pass
        proc.wait()
        self._log.seek(0)
        log = self._log.read().decode(errors="replace")
        self._log.close()
        if proc.returncode != 0:
            _raise_ffmpeg(log, self.path)

    def close(self) -> Path:
        """Finish the file and return its path. Raises ValueError when no frame was appended."""
        if self.n_frames == 0:
            raise ValueError("no frames to write")
        try:
            self._finish()
            if self.fmt == "gif":
                _gif_from_frames(self._frames_file, self.path, self.fps)
        finally:
            if self._frames_file is not None:
                self._frames_file.unlink(missing_ok=True)
        return self.path

    def abort(self) -> None:
        """Stop writing and delete what was written (the file and any intermediate)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            proc.kill()
            proc.wait()
            self._log.close()
        self.path.unlink(missing_ok=True)
        if self._frames_file is not None:
            self._frames_file.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            self.abort()


def _raise_ffmpeg(log: str, path: Path) -> None:
    if "No space left" in log:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    lines = [line for line in log.strip().splitlines() if line.strip()] or ["(no message)"]
    raise ValueError(f"{path}: ffmpeg failed: {lines[-1].strip()[:160]}")


def _gif_from_frames(frames_file: Path, out: Path, fps: float) -> None:
    """ffmpeg: one palette for the whole clip, then every frame mapped to it (ordered dither)."""
    graph = ("split[a][b];[a]palettegen=max_colors=256:stats_mode=full[p];"
             "[b][p]paletteuse=dither=bayer:bayer_scale=4:diff_mode=rectangle")
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-i", str(frames_file), "-filter_complex", graph,
           "-r", f"{fps:g}", "-loop", "0", "-f", "gif", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, start_new_session=True)
    if done.returncode != 0:
        _raise_ffmpeg(done.stderr, out)


def count_frames(path: str | os.PathLike) -> int:
    """Frames in a finished mp4 or GIF, read back by decoding it with ffmpeg. Raises ValueError if unreadable."""
    try:
        return int(imageio_ffmpeg.count_frames_and_secs(str(path))[0])
    except (RuntimeError, OSError) as e:
        last = str(e).strip().splitlines()[-1:] or [""]
        raise ValueError(f"{path}: the video can't be read back ({last[0][:120]})") from None


def check_video(path: str | os.PathLike, expected: int) -> None:
    """Refuse a video that does not read back with `expected` frames (a truncated or corrupt write).

    A file that can't be read back while its disk is (nearly) full is reported as the full disk.
    """
    try:
        got = count_frames(path)
    except ValueError:
        if shutil.disk_usage(Path(path).parent).free < MIN_FREE_BYTES:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise
    if got != expected:
        raise ValueError(f"{path}: {got} frames read back, {expected} expected")


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], n_frames: int, fps: float,
                fmt: str | None = None) -> Path:
    """Write `n_frames` frames ((H, W, 3) uint8 each) as a video at `path`, atomically.

    To a temporary file beside `path` (scorepa_viz.atomic), re-opened and its frames counted, then
    renamed over `path`. On any failure or interrupt, the temporary file goes and an existing
    `path` stays as it was; a full or read-only disk is an OutputError (one line). Returns the path.
    """
    path = Path(path)
    with atomic_path(path, verify=lambda tmp: check_video(tmp, n_frames)) as tmp:
        writer = VideoWriter(tmp, fps, fmt or video_format(path))
        try:
            for frame in frames:
                writer.append(frame)
            writer.close()
        except BaseException:
            writer.abort()
            raise
    return path


# -- a session's run as a video ---------------------------------------------------------------------
Progress = Callable[[int, int], None]  # (renders done, renders in all)


def _shape_name(session: Session) -> str:
    """The shape's id without a leading "<category>_" (ids repeat the category: `chair_0012`)."""
    shape_id, category = str(session.shape.record.shape_id), session.res.category
    return shape_id[len(category) + 1:] if shape_id.lower().startswith(category.lower() + "_") else shape_id


def run_title(session: Session) -> str:
    """The first caption line: category, shape, sampler row(s), K; flags an untrained model."""
    recs = session.recordings
    names = " vs ".join(r.name for r in recs)
    title = f"Score-PA · {session.res.category} · shape {_shape_name(session)} · {names} · K={recs[0].x.shape[1]}"
    return title + (" · UNTRAINED model" if session.res.untrained else "")


def run_stem(session: Session) -> str:
    """A file-name stem for this run: category_shape_samplers_timestamp (the category said once)."""
    names = "-".join(r.config.sampler for r in session.recordings)
    stem = f"{session.res.category}_{_shape_name(session)}_{names}_{time.strftime('%Y%m%d-%H%M%S')}"
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", stem)


def sampler_line(rec: Recording) -> str:
    """The sampler settings in the paper's names: "FPC · N 250 · C 1 · C_F 50 · d 1 · r 0.2"."""
    c = rec.config
    parts = [rec.name if rec.name.lower() == c.sampler else f"{rec.name} ({c.sampler})", f"N {c.steps}"]
    if c.sampler != "ode":
        parts.append(f"C {c.corrector_steps}")
    if c.sampler.startswith("fpc"):
        parts += [f"C_F {c.final_corrector_steps}", f"d {c.decay:g}"]
    if c.sampler != "ode":
        parts.append(f"r {c.snr:g}")
    return " · ".join(parts)


def title_card(session: Session, size: tuple[int, int], seed: int | None = None) -> np.ndarray:
    """The opening card: what is sampled (category, shape, parts, K) and how (each row's sampler settings).

    Returns (H, W, 3) uint8 RGB: dark text on the viewer's light background.
    """
    W, H = size
    recs, shape = session.recordings, session.shape
    K = recs[0].x.shape[1]
    img = Image.new("RGB", (W, H), (246, 246, 248))
    draw = ImageDraw.Draw(img)
    big, mid, small = _font(max(12, round(H / 12))), _font(max(10, round(H / 24))), _font(max(9, round(H / 32)))
    lines = [(f"Score-PA · {session.res.category}", big, (25, 25, 35)),
             (f"test shape {_shape_name(session)} · {shape.num_parts} parts · K = {K} sample{'s' * (K > 1)}"
              + (f" · seed {seed}" if seed is not None else ""), mid, (40, 40, 55))]
    lines += [(sampler_line(rec), mid, (31, 119, 180)) for rec in recs]
    lines.append(("coarse to fine: from the noise x_T to an assembly", small, (90, 90, 105)))
    if session.res.untrained:
        lines.append(("UNTRAINED model", small, (200, 40, 40)))
    gap = round(H / 40)
    heights = [f.getbbox(text)[3] for text, f, _ in lines]
    y = (H - sum(heights) - gap * (len(lines) - 1)) / 2
    for (text, f, rgb), h in zip(lines, heights):
        w = draw.textlength(text, font=f)
        draw.text(((W - w) / 2, y), text, font=f, fill=rgb)
        y += h + gap
    return np.asarray(img)


def metrics_lines(recs: list[Recording], scores: list[RunScores]) -> tuple[str, ...]:
    """One line per row of the final metrics, for the caption of the held last frame."""
    out = []
    for rec, s in zip(recs, scores):
        name = f"{rec.name}  " if len(recs) > 1 else ""
        best = f"best #{s.best}: " if len(s.scd) > 1 else ""
        line = (f"{name}{best}SCD {s.scd[s.best]:.4f} · PA {100 * s.pa[s.best]:.0f}% · CA {100 * s.ca[s.best]:.0f}%")
        if len(s.scd) > 1:
            line += f" · mean PA {100 * s.pa.mean():.0f}%"
        out.append(line)
    return tuple(out)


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
    image = session.render_frame(frame, H, W, camera)
    if twice:
        image = session.render_frame(frame, H, W, camera)
    if image.shape[:2] != (H, W):  # never seen; keep the promise of the asked size anyway
        image = np.asarray(Image.fromarray(image[..., :3]).resize((W, H), Image.Resampling.LANCZOS))
    return image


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
    tab's view when the capture starts, so orbiting meanwhile does not shake the video). Trajectories
    are off while it renders; the final metrics show only on the held last frame.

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
    longest = max(recs, key=lambda r: r.n_frames)
    plan = plan_video(longest.sigma[: longest.n_frames], longest.phase[: longest.n_frames], fps, frames=frames,
                      duration=duration, every=every, title_s=title_s, hold_s=hold_s, render_fps=render_fps)
    if fmt == "gif" and plan.n_frames > GIF_MAX_FRAMES:
        raise ValueError(f"a GIF takes at most {GIF_MAX_FRAMES} frames, this one needs {plan.n_frames}: "
                         f"lower --fps or --duration, or write an mp4")
    check_output_path(path)
    camera = camera if camera is not None else camera_pose(session.target)
    title = run_title(session)
    p = session.panels
    back_to, traces = session.frame, p.gui_traces.value
    last = session.frames - 1
    session._set_quietly(p.gui_traces, False)  # trails off in a video: at high σ they are lines across the view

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
                raw = _render(session, f, size, camera, twice=done == 0 or f == last)
                cap = caption(recs, f, title)
                if f == last and session.scores:  # the metrics arrive with the result, not before
                    cap = Caption(cap.title, cap.lines[:-1] + metrics_lines(recs, session.scores), 1.0)
                image = annotate(raw, cap)
                done += 1
                if on_progress is not None:
                    on_progress(done, plan.renders)
            yield image

    try:
        write_video(path, frames_of_video(), plan.n_frames, fps, fmt)
    finally:
        session._set_quietly(p.gui_traces, traces)
        session.show_frame(back_to)
    return path
