"""Stills for slides: a PNG of the current view, and a coarse-to-fine filmstrip of one assembly at chosen σ levels.

The filmstrip shows one sample (row 0, sample 0 unless asked) at the recorded updates whose σ(t) is
nearest each requested level (nearest on a log scale: σ spans four decades), rendered by the browser
tab exactly as the viewer draws it (`capture.video.render_frame`, the same path as a video frame), from a
camera framed on that sample (reaching σ(t) farther in the noisy panels, so their parts stay in view),
one panel per level, each labelled with σ under it.

From the viewer: the Stills folder (`Stills`, attached by the viewer to each tab). Headless:
`headless.write_filmstrip(StillConfig(...))`, the CLI's `scorepa-viz still --sigmas 5,1,0.3 --out strip.png`.
"""

from __future__ import annotations

import contextlib
import io
import math
import time
import traceback
from typing import Callable, Sequence

import numpy as np
import viser
from PIL import Image, ImageDraw

from ..trace import Cancelled
from ..session import Session
from .captions import _font, run_stem
from .video import look_at_wxyz, render_frame

DEFAULT_SIGMAS = (5.0, 1.0, 0.3, 0.1, 0.03)
PANEL = (360, 360)  # one filmstrip panel, width x height, pixels
LABEL_H = 44  # the strip under each panel that carries its σ
SPREAD_CAP = 3.0  # the farthest a panel's view reaches beyond its assembly for the noise (shape units)


def parse_sigmas(text: str | Sequence[float]) -> tuple[float, ...]:
    """"5,1,0.3" (or a sequence) -> (5.0, 1.0, 0.3); raises ValueError unless 1-12 positive numbers."""
    if isinstance(text, str):
        try:
            values = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
        except ValueError:
            raise ValueError(f"--sigmas must be numbers separated by commas, got {text!r}") from None
    else:
        values = tuple(float(v) for v in text)
    if not 1 <= len(values) <= 12 or not all(v > 0 and math.isfinite(v) for v in values):
        raise ValueError(f"--sigmas must be 1 to 12 positive numbers, got {text!r}")
    return values


def nearest_frames(sigma: np.ndarray, levels: Sequence[float], n_frames: int | None = None) -> list[int]:
    """For each σ level, the recorded frame (of the first n_frames) whose σ(t) is nearest it on a log scale.

    sigma: (frames,) σ(t) of each recorded frame. Among equally near frames, the latest (the end of a
    run of correctors at one σ, where that noise level has done its work).
    """
    s = np.log(np.maximum(np.asarray(sigma[: n_frames or len(sigma)], dtype=np.float64), 1e-12))
    out = []
    for level in levels:
        gap = np.abs(s - math.log(level))
        out.append(int(np.flatnonzero(gap <= gap.min() + 1e-12)[-1]))
    return out


def assembly_camera(origin, centre_y: float = 0.0, aspect: float = 1.0, fov_deg: float = 40.0,
                    spread: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """(wxyz, position, fov radians) of a 3/4 view of the assembly at `origin` (3,), close enough that
    its neighbours stay out; `spread` (shape units) widens the view by that much on every side."""
    target = np.asarray(origin, np.float64) + np.array([0.0, centre_y, 0.0])
    fov = math.radians(fov_deg)
    # A unit-box shape (diagonal ~1.7) fills ~60% of the narrower side: room for parts still settling.
    half = 0.5 * 1.7 / 0.6 + max(0.0, spread)
    dist = half / math.tan(fov / 2) / min(aspect, 1.0)
    direction = np.array([0.45, 0.4, 1.0])
    position = target + dist * direction / np.linalg.norm(direction)
    return look_at_wxyz(position, target), position, fov


def label_panel(pixels: np.ndarray, text: str, sub: str = "") -> Image.Image:
    """An (H, W, 3) render with a white strip under it saying `text` (and `sub`, smaller)."""
    H, W, _ = pixels.shape
    img = Image.new("RGB", (W, H + LABEL_H), "white")
    img.paste(Image.fromarray(pixels), (0, 0))
    draw = ImageDraw.Draw(img)
    big, small = _font(22), _font(13)
    draw.text((W / 2, H + 4), text, fill=(20, 20, 20), font=big, anchor="ma")
    if sub:
        draw.text((W / 2, H + 29), sub, fill=(110, 110, 110), font=small, anchor="ma")
    return img


@contextlib.contextmanager
def solo(session: Session, lane: int, k: int):
    """Within the block only sample k of row `lane` is drawn: the other assemblies and every label are hidden.

    The labels are HTML overlays, but the renders do carry them. Visibility is restored afterwards.
    """
    stage = session.stage
    nodes = list(stage.refs.values()) + [n for row in stage.lanes for n in row]
    keep = stage.lanes[lane][k]
    before = [(n.frame.visible, n.label.visible) for n in nodes]
    caption = session.panels.gui_caption
    narrated = caption.value
    with session.drawing, session.target.atomic():
        session.set_quietly(caption, False)  # the narration too (each panel says its σ below it)
        stage.narrate(session.recordings, session.frame)
        for n in nodes:
            n.label.visible = False
            if n is not keep:
                n.frame.visible = False
    try:
        yield
    finally:
        with session.drawing, session.target.atomic():
            for n, (frame, label) in zip(nodes, before):
                n.frame.visible, n.label.visible = frame, label
            session.set_quietly(caption, narrated)
            stage.narrate(session.recordings, session.frame)


def filmstrip(session: Session, levels: Sequence[float], panel: tuple[int, int] = PANEL, lane: int = 0,
              k: int = 0, cancel: Callable[[], bool] = lambda: False,
              on_progress: Callable[[int, int], None] | None = None) -> Image.Image:
    """One image: sample k of row `lane` at the frames nearest each σ level, left to right, each labelled.

    Needs a browser tab (the renders are its). Raises ValueError without a recorded run,
    Cancelled when `cancel()` turns true between panels.
    """
    recs = session.recordings
    if not recs or session.shape is None:
        raise ValueError("nothing to show yet: sample first")
    if not 0 <= lane < len(recs) or not 0 <= k < recs[lane].x.shape[1]:
        raise ValueError(f"no sample {k} in row {lane}")
    rec = recs[lane]
    W, H = panel
    origin = session.stage.sample_origin(lane, k)
    frames = nearest_frames(rec.sigma, levels, rec.n_frames)
    panels = []
    shown = session.frame
    with solo(session, lane, k):
        for n, (level, f) in enumerate(zip(levels, frames)):
            if cancel():
                raise Cancelled
            # Each panel reaches σ(t) farther (at most SPREAD_CAP): the noisy panels keep their parts in
            # view (only this sample is drawn), as the viewer's camera follows the noise in.
            camera = assembly_camera(origin, centre_y=0.0, aspect=W / H, spread=min(float(rec.sigma[f]), SPREAD_CAP))
            pixels = render_frame(session, f, H, W, camera=camera)
            step = "initial noise" if f == 0 else f"update {f} of {rec.x.shape[0] - 1}"
            panels.append(label_panel(pixels, f"σ = {level:g}", f"σ(t) = {rec.sigma[f]:.3g} · {step}"))
            if on_progress is not None:
                on_progress(n + 1, len(frames))
    session.show_frame(shown)
    strip = Image.new("RGB", (W * len(panels), H + LABEL_H), "white")
    for n, img in enumerate(panels):
        strip.paste(img, (n * W, 0))
    draw = ImageDraw.Draw(strip)
    for n in range(1, len(panels)):  # thin separators
        draw.line([(n * W, 0), (n * W, H + LABEL_H)], fill=(200, 200, 200), width=1)
    return strip


def snapshot(session: Session, size: tuple[int, int] | None = None) -> Image.Image:
    """The tab's current view as an image (size (width, height), default the tab's canvas); labels excluded."""
    client = session.target
    if not isinstance(client, viser.ClientHandle):
        raise RuntimeError("a snapshot needs a browser tab: this session is not a client's")
    W, H = size if size is not None else (int(client.camera.image_width) or 1280, int(client.camera.image_height) or 720)
    with session.drawing:  # no frame lands between what is shown and the pixels
        return Image.fromarray(client.get_render(H, W, timeout=30.0))


def png_bytes(img: Image.Image) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


class Stills:
    """The Stills folder of a tab: "Snapshot PNG" and "Filmstrip PNG" (σ levels typed in), both downloaded."""

    def __init__(self, session: Session):
        self.session = session
        self.last: Image.Image | None = None  # the last image made (for scripts and tests)
        gui = session.target.gui
        with gui.add_folder("Stills", expand_by_default=False):
            self.gui_snapshot = gui.add_button("Snapshot PNG", icon=viser.Icon.CAMERA,
                                               hint="This view as a PNG (the 3-D scene; labels are not in it)")
            self.gui_sigmas = gui.add_text("Filmstrip σ levels", ",".join(f"{s:g}" for s in DEFAULT_SIGMAS),
                                           hint="Comma-separated noise levels; each panel is the update nearest one")
            self.gui_filmstrip = gui.add_button("Filmstrip PNG", icon=viser.Icon.PHOTO,
                                                hint="Sample 0 of the first row at each σ level, coarse to fine")
            self.gui_status = gui.add_markdown("")
        self.gui_snapshot.on_click(lambda _: self.take_snapshot())
        self.gui_filmstrip.on_click(lambda _: self.make_filmstrip())

    def take_snapshot(self) -> bool:
        s = self.session
        if not isinstance(s.target, viser.ClientHandle):
            return False
        try:
            self.last = snapshot(s)
        except Exception as e:
            s.notify("Snapshot failed", f"{type(e).__name__}: {e}", error=True)
            return False
        data = png_bytes(self.last)
        stem = run_stem(s) if s.recordings else f"{s.res.category}_view_{time.strftime('%Y%m%d-%H%M%S')}"
        s.target.send_file_download(f"{stem}.png", data, save_immediately=True)
        self.gui_status.content = f"snapshot {self.last.width}×{self.last.height} sent to your browser"
        return True

    def make_filmstrip(self) -> bool:
        """Start the filmstrip in the background (a session task); False when it can't start."""
        s = self.session
        try:
            levels = parse_sigmas(self.gui_sigmas.value)
        except ValueError as e:
            s.notify("Filmstrip", str(e), error=True)
            return False

        def work(cancel) -> None:
            try:
                self.gui_status.content = f"rendering {len(levels)} panels…"
                self.last = filmstrip(s, levels, cancel=cancel.is_set)
                s.target.send_file_download(f"{run_stem(s)}_filmstrip.png", png_bytes(self.last), save_immediately=True)
                self.gui_status.content = f"filmstrip {self.last.width}×{self.last.height} sent to your browser"
            except Cancelled:
                self.gui_status.content = "filmstrip cancelled"
            except Exception as e:
                traceback.print_exc()
                s.notify("Filmstrip failed", f"{type(e).__name__}: {e}", error=True)

        if not isinstance(s.target, viser.ClientHandle) or not s.run_task(work, "still"):
            s.notify("Filmstrip", "sample first (and wait for the run to finish)")
            return False
        return True
