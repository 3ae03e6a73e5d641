"""Which recorded update each video frame shows: the plan of a video (title card, the run in log σ(t), the hold)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..pacing import PACES, video_frames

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
    """Recorded frames shown: one in each run of `every` updates, and always the last (the result).

    The j-th pick is update j * every + (j mod every): it moves one place along its window each time.
    A plain 0, every, 2 every, ... would show one phase only whenever `every` is a multiple of the
    updates per step (every 2 with one corrector: every frame a predictor step); this one cycles
    through a step's correctors and its predictor.
    """
    if every < 1:
        raise ValueError(f"--every must be >= 1, got {every}")
    idx = [i for j in range(0, -(-n_frames // every)) if (i := j * every + j % every) < n_frames]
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
