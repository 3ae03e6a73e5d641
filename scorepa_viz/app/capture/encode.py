"""Writing frames to mp4 (H.264) or GIF through ffmpeg, atomically: a file that reads back whole, or none."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Iterable

import imageio_ffmpeg
import numpy as np

from ...atomic import MIN_FREE_BYTES, atomic_path
from .plan import FORMATS, GIF_MAX_FRAMES, video_format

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
