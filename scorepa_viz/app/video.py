"""Video frames of a sampling run: which updates to show, their caption, and mp4 / GIF writing.

The caption (step, phase, σ(t)) is drawn into the pixels with PIL rather than taken from viser's
labels: those are HTML overlays, absent from `get_render` and able to lag the scene by a frame.
No viser here; `record.py` grabs the renders and feeds them through.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .recording import PHASE_LABELS, Recording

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
    candidates = ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"]
    try:
        import matplotlib

        candidates.append(str(Path(matplotlib.__file__).parent / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"))
    except ImportError:
        pass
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
                import imageio.v2 as iio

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
