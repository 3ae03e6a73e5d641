"""`record(...)`: sample one test shape and write its video and/or replay, with no one at a browser.

The video is rendered by Debian's chromium, driven by Playwright at the video's size and connected to
a viewer on 127.0.0.1, so a video shows what people see. A replay alone needs no browser: a session
on a private, client-less server samples and exports it. Both drive the session through its public
API (`Session.sample`), never through its widgets.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright
from tqdm import tqdm

from ..constants import MAX_SAMPLES
from ..samplers import SamplerConfig
from .replay import export_replay, private_server
from .resources import Resources, load_resources
from .server import start_viewer
from .session import Session
from .video import VideoWriter, capture_video, frame_indices, settle_camera, video_format, video_framing

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]
CONNECT_TIMEOUT_S = 90.0  # software WebGL on a loaded CPU is slow to start


def check_chromium(executable: str = CHROMIUM) -> None:
    """Raise ValueError (one line) unless `executable` is a chromium: it exists, runs, and says so
    in `--version` (before any sampling, so a wrong --chromium costs nothing)."""
    if not os.path.exists(executable):
        raise ValueError(f"headless recording needs Debian's chromium at {executable} (apt-get install chromium)")
    if not os.path.isfile(executable) or not os.access(executable, os.X_OK):
        raise ValueError(f"--chromium {executable}: not an executable file")
    try:
        version = subprocess.run([executable, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as e:
        raise ValueError(f"--chromium {executable}: does not run ({type(e).__name__})") from None
    if "chrom" not in version.lower():
        raise ValueError(f"--chromium {executable}: not a chromium (its --version says {version.strip()[:60]!r})")


def launch_chromium(playwright, profile_dir: str | os.PathLike, size: tuple[int, int], executable: str = CHROMIUM):
    """Debian's headless chromium (a fresh profile dir) with a page of `size` (width, height).

    Raises ValueError when the executable is missing: we never download a browser.
    """
    check_chromium(executable)
    return playwright.chromium.launch_persistent_context(
        str(profile_dir), executable_path=executable, headless=True, args=CHROMIUM_ARGS,
        viewport={"width": size[0], "height": size[1]})


def record(out: str | os.PathLike | None = None, *, category: str = "chair", shape: int = 0,
           config: SamplerConfig | None = None, samples: int = 4, seed: int = 0, compare: bool = False,
           every: int = 2, fps: float = 30.0, size: tuple[int, int] = (1280, 720), gif: bool | None = None,
           checkpoint: str | os.PathLike | None = None, data: str | os.PathLike | None = None,
           replay_out: str | os.PathLike | None = None, resources: Resources | None = None,
           chromium: str = CHROMIUM, progress: bool = True) -> dict[str, Path]:
    """Sample one test shape and write its video (`out`) and/or its standalone replay folder (`replay_out`).

    config: the sampler (default: SamplerConfig.for_category(category)). compare: two rows, PC and
    FPC, from the same initial noise. resources: shapes and model to use instead of loading
    `category`'s (scripts and tests). Returns {"video": path, "replay": folder} for what was written.
    Raises ValueError (one line) for bad arguments or a missing chromium.
    """
    if out is None and replay_out is None:
        raise ValueError("nothing to write: pass --out FILE (.mp4 / .gif) and/or --replay-out DIR")
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"--samples must be in [1, {MAX_SAMPLES}], got {samples}")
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
        resources = load_resources(category, checkpoint, data, samples=samples)
    if not 0 <= shape < len(resources.shapes):
        raise ValueError(f"--shape must be in [0, {len(resources.shapes) - 1}], got {shape}")
    run = dict(config=config or resources.initial_config(), shape=shape, k=samples, seed=seed, compare=compare)

    written: dict[str, Path] = {}
    if out is None:  # a replay needs no browser: a session on a client-less server of its own
        server = private_server()
        session = None
        try:
            session = Session(server, resources)
            _sample(session, run, progress)
            written["replay"] = _export(session, replay_out, every, fps, progress)
        finally:
            if session is not None:
                session.close()
            server.stop()
        return written

    viewer = start_viewer(resources, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory(prefix="scorepa-chromium-") as profile:
            ctx = launch_chromium(pw, profile, (W, H), chromium)
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.goto(viewer.url)
                session = viewer.wait_for_session(CONNECT_TIMEOUT_S)
                _sample(session, run, progress)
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


def _sample(session: Session, run: dict, progress: bool) -> None:
    """Sample `run` (Session.sample's arguments) to completion, with a progress bar."""
    session.panels.gui_autoplay.value = False  # the video paces the run itself
    session.sample(**run)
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
        raise RuntimeError(f"sampling did not finish: {session.panels.gui_status.content}")


def _capture(session: Session, out: Path, every: int, fps: float, size: tuple[int, int], fmt: str,
             progress: bool) -> Path:
    bar = tqdm(total=len(frame_indices(session.frames, every)), desc=f"render {Path(out).name}", unit="frame",
               disable=not progress)
    try:
        return capture_video(session, out, every, fps, size, fmt, on_progress=lambda n, _: bar.update(n - bar.n))
    finally:
        bar.close()


def _export(session: Session, replay_out, every: int, fps: float, progress: bool) -> Path:
    bar = tqdm(total=len(frame_indices(session.frames, every)), desc="replay", unit="frame", disable=not progress)
    try:
        return export_replay(session, replay_out, every=every, fps=fps, on_progress=lambda n, _: bar.update(n - bar.n))
    finally:
        bar.close()
