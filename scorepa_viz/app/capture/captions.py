"""What is drawn into a video frame: the caption (step, phase, σ(t)), the title card, the metrics lines."""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import matplotlib
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..trace import PHASE_LABELS, RunTrace, RunScores, narrate_rows
from ..session import Session

@dataclass(frozen=True)
class Caption:
    """What one video frame says: a title, one line per sampler row, the narration of the phase shown
    (the viewer's caption, `trace.NARRATION`), and the run's progress in [0, 1]."""

    title: str
    lines: tuple[str, ...]
    progress: float
    narration: str = ""


def caption(recs: list[RunTrace], frame: int, title: str, equation: bool = False) -> Caption:
    """The caption of recorded `frame` (clamped per row, as the viewer shows it); `equation` adds
    the update's equation to the narration, as the viewer's "Caption's equation" does."""
    lines = []
    for rec in recs:
        j = min(frame, rec.n_frames - 1)
        phase = PHASE_LABELS.get(rec.phase[j], rec.phase[j])
        step = "—" if j == 0 else f"{rec.step[j] + 1}/{rec.config.steps}"
        name = f"{rec.name}  " if len(recs) > 1 else ""
        lines.append(f"{name}step {step} · {phase} · σ(t) = {rec.sigma[j]:.4g}")
    total = max(r.n_frames for r in recs) - 1
    lines.append(f"update {frame} of {total}")
    return Caption(title, tuple(lines), frame / max(total, 1), narrate_rows(recs, frame, equation))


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
    if cap.narration:  # subtitle-style along the bottom, wrapped to the frame's width
        sub = _font(max(10, round(H / 28)))
        lines = [w for para in cap.narration.split("\n") for w in wrap(para, sub, draw, W - 4 * pad)]
        line_h = sub.getbbox("Ag")[3] + gap
        top = H - bar - pad - line_h * len(lines) - pad
        draw.rectangle((0, top, W, H - bar), fill=(20, 20, 28, 150))
        for i, text in enumerate(lines):
            w = draw.textlength(text, font=sub)
            draw.text(((W - w) / 2, top + pad + i * line_h), text, font=sub, fill=(255, 255, 255, 255))
    draw.rectangle((0, H - bar, W, H), fill=(20, 20, 28, 90))
    draw.rectangle((0, H - bar, round(W * min(max(cap.progress, 0.0), 1.0)), H), fill=(31, 119, 180, 255))
    return np.asarray(Image.alpha_composite(img, overlay).convert("RGB"))




def wrap(text: str, font: ImageFont.ImageFont, draw: ImageDraw.ImageDraw, width: float) -> list[str]:
    """`text` broken at spaces into lines no wider than `width` pixels (a longer word keeps its own line)."""
    lines: list[str] = []
    for word in text.split(" "):
        if lines and draw.textlength(f"{lines[-1]} {word}", font=font) <= width:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return lines or [""]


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


def sampler_line(rec: RunTrace) -> str:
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


def metrics_lines(recs: list[RunTrace], scores: list[RunScores]) -> tuple[str, ...]:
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
