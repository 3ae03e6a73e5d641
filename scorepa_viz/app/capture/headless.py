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
from contextlib import contextmanager
from pathlib import Path
from dataclasses import dataclass
from typing import Optional

import numpy as np
from playwright.sync_api import sync_playwright
from tqdm import tqdm

from ...atomic import check_output_path
from ...configs import CHROMIUM, SamplerFlags, Source, SourceField, sampler_config
from ...constants import MAX_SAMPLES
from ...samplers import SamplerConfig
from .replay import export_replay, private_server
from ..resources import Resources, load_resources
from ..server import start_viewer
from ..session import Session
from .plan import GIF_FPS, GIF_MAX_FRAMES, RENDER_FPS, frame_indices, parse_size, plan_video, video_format
from .encode import VideoWriter
from .video import capture_video, settle_camera, video_framing
from .stills import DEFAULT_SIGMAS, filmstrip, parse_sigmas

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]
CONNECT_TIMEOUT_S = 90.0  # software WebGL on a loaded CPU is slow to start


def _run_knobs(sampler, resources: Resources) -> SamplerConfig:
    """The knobs a run of a config takes: a SamplerConfig as given; flags on top of the category's;
    flags left at their defaults, the resources' own (a script's `Resources.sampler`, else the category's)."""
    if isinstance(sampler, SamplerConfig):
        return sampler
    if sampler == SamplerFlags():
        return resources.initial_config()
    return sampler_config(sampler, resources.category)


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
    """Debian's headless chromium (a fresh profile dir) with a page of exactly `size` (width, height).

    Device scale 1, so a WIDTHxHEIGHT page renders WIDTHxHEIGHT pixels. Signals are left to us
    (handle_sigint=False ...): by default Playwright's driver kills the browser on the terminal's
    Ctrl-C, and the render being waited on then fails with a traceback instead of our clean exit
    130. (The driver itself ignores SIGINT; the browser runs in its own process group.)
    Raises ValueError when the executable is missing: we never download a browser.
    """
    check_chromium(executable)
    return playwright.chromium.launch_persistent_context(
        str(profile_dir), executable_path=executable, headless=True, args=CHROMIUM_ARGS,
        viewport={"width": size[0], "height": size[1]}, device_scale_factor=1,
        handle_sigint=False, handle_sigterm=False, handle_sighup=False)


@dataclass(frozen=True)
class RecordConfig:
    """Record a coarse-to-fine sampling video (mp4 or GIF) of one test shape, headless; and/or export a replay.

    The video opens on a title card (1 s), plays the run evenly in log σ(t) as the viewer does,
    and holds the final assembly with its metrics (1.5 s). Written atomically: an existing file at
    --out is replaced only by a finished video that reads back whole.
    """

    out: Optional[Path] = None  # the video to write; .mp4 (H.264) or .gif (also --gif).
    source: SourceField = Source()
    shape: int = 0  # index into the test split.
    samples: int = 4  # K samples side by side (1-10).
    seed: int = 0  # seed of the initial noise.
    duration: Optional[float] = None  # seconds of video at --fps, title and hold included (default 10 when neither --frames nor --every).
    frames: Optional[int] = None  # video frames in all, instead of --duration.
    every: Optional[int] = None  # instead, one frame for every n-th update of the reverse SDE (and the last), any number.
    fps: Optional[float] = None  # frames per second of the video (default 30; 10 for a GIF) and of the replay.
    render_fps: Optional[float] = RENDER_FPS  # distinct renders per second of video, the frames between repeat (a render takes ~0.5-1 s here).
    size: str = "1280x720"  # video size WIDTHxHEIGHT (rounded down to even); chromium's page is this size, and so is the video.
    gif: bool = False  # force a GIF; without it, the extension of --out decides (.gif or .mp4).
    compare: bool = False  # two rows, PC and FPC from the same initial noise.
    replay_out: Optional[Path] = None  # also write a standalone replay folder here; without --out, only that (no browser needed).
    chromium: str = CHROMIUM  # the chromium executable (Debian's; never downloaded).
    sampler: SamplerFlags = SamplerFlags()  # the sampler (--sampler fpc|pc|fpc-nodecay|ode) and its knobs (--sampler.steps N, ...).


def record(config: RecordConfig, *, resources: Resources | None = None, progress: bool = True) -> dict[str, Path]:
    """Sample one test shape and write its video (`config.out`) and/or its replay folder (`config.replay_out`).

    The video: a title card, the run, a hold on the result (video.plan_video): `duration` seconds
    (default 10) or `frames` video frames at `fps` (default 30 for mp4, 10 for GIF), the run spread
    evenly in log σ(t) with at most `render_fps` distinct renders a second (None: every frame); or
    `every` n-th update, one frame each. resources: shapes and model to use instead of loading the
    source's (scripts and tests). Returns {"video": path, "replay": folder} for what was written.
    Raises ValueError (one line) for bad settings, an unwritable `out` (checked before any work) or a
    missing chromium.
    """
    out, replay_out, shape, samples, seed = config.out, config.replay_out, config.shape, config.samples, config.seed
    every, frames, duration, render_fps = config.every, config.frames, config.duration, config.render_fps
    size, chromium = parse_size(config.size), config.chromium
    gif = True if config.gif else None
    if out is None and replay_out is None:
        raise ValueError("nothing to write: pass --out FILE (.mp4 / .gif) and/or --replay-out DIR")
    if not 1 <= samples <= MAX_SAMPLES:
        raise ValueError(f"--samples must be in [1, {MAX_SAMPLES}], got {samples}")
    out, fmt, fps = _check_video(out, gif, config.fps, every, frames, duration, render_fps, size, chromium)
    if replay_out is not None:
        check_output_path(Path(replay_out) / "index.html")
    if resources is None:
        resources = load_resources(config.source, samples=samples)
    resources.check_shape(shape)
    run = dict(config=_run_knobs(config.sampler, resources), shape=shape, k=samples, seed=seed, compare=config.compare)
    replay_every = every if every is not None else 2
    if out is None:  # a replay needs no browser: a session on a client-less server of its own
        return _said({"replay": _replay_only(resources, run, replay_out, replay_every, fps, progress)})
    viewer = start_viewer(resources, host="127.0.0.1", port=0)
    try:
        with _quiet_teardown(sync_playwright()) as pw, tempfile.TemporaryDirectory(prefix="scorepa-chromium-") as profile:
            ctx = launch_chromium(pw, profile, size, chromium)
            with _quiet_teardown(_Closing(ctx)):
                session = _open_tab(ctx, viewer)
                _sample(session, run, progress)
                _frame_for_video(session, size)
                written = {"video": _capture(session, out, fps, size, fmt, progress, every=every, frames=frames,
                                             duration=duration, render_fps=render_fps, seed=seed)}
                if replay_out is not None:
                    written["replay"] = _export(session, replay_out, replay_every, fps, progress)
        return _said(written)
    finally:
        viewer.stop()


def _said(written: dict[str, Path]) -> dict[str, Path]:
    """`written`, once its files are named in the terminal (a replay with the command that serves it)."""
    if "video" in written:
        print(f"wrote {written['video']}")
    if "replay" in written:
        print(f"wrote {written['replay']}/ (serve it: scorepa-viz replay {written['replay']})")
    return written


def _check_video(out, gif, fps, every, frames, duration, render_fps, size, chromium) -> tuple[Path | None, str | None, float]:
    """(the video's path with its extension, its format, its fps) once every video setting has been checked.

    Raises ValueError (one line) before any work: conflicting lengths, a bad size or fps, a GIF over its
    frame budget, an unwritable `out`, a missing chromium. Without `out`, only the shared settings.
    """
    if sum(v is not None for v in (every, frames, duration)) > 1:
        raise ValueError("give one of --every, --frames and --duration")
    if every is not None:
        frame_indices(1, every)  # validates every
    if render_fps is not None and not 0 < render_fps <= 120:
        raise ValueError(f"--render-fps must be in (0, 120], got {render_fps}")
    W, H = size
    if W < 16 or H < 16 or W % 2 or H % 2:
        raise ValueError(f"--size must be even and at least 16x16, got {W}x{H}")
    if out is None:
        return None, None, fps if fps is not None else 30.0
    out = Path(out)
    fmt = video_format(out, gif)
    if fmt == "gif" and out.suffix.lower() == ".mp4":
        raise ValueError(f"--gif writes a GIF, but --out is {out.name}: name it .gif")
    if not out.suffix:
        out = out.with_suffix(f".{fmt}")
    fps = fps if fps is not None else (GIF_FPS if fmt == "gif" else 30.0)
    VideoWriter(out, fps, fmt)  # validates fps (creates nothing)
    # Validates frames / duration (and the GIF frame budget) on a stand-in run of typical length.
    stand_in = np.geomspace(25.0, 0.01, 550)
    plan = plan_video(stand_in, ["predictor"] * 550, fps, frames=frames, duration=duration, every=every,
                      render_fps=render_fps)
    if fmt == "gif" and every is None and plan.n_frames > GIF_MAX_FRAMES:
        raise ValueError(f"a GIF takes at most {GIF_MAX_FRAMES} frames, this one needs {plan.n_frames}: "
                         f"lower --fps or --duration, or write an mp4")
    check_output_path(out)
    check_chromium(chromium)
    return out, fmt, fps


def _replay_only(resources: Resources, run: dict, replay_out, every: int, fps: float, progress: bool) -> Path:
    """Sample on a client-less server of its own and export the replay (no browser)."""
    server = private_server()
    session = None
    try:
        session = Session(server, resources)
        _sample(session, run, progress)
        return _export(session, replay_out, every, fps, progress)
    finally:
        if session is not None:
            session.close()
        server.stop()


def _open_tab(ctx, viewer) -> Session:
    """The session of a new tab of `ctx` on `viewer`, its lights set for speed."""
    page = ctx.pages[0] if ctx.pages else ctx.new_page()
    # fixedDpr=1: viser's client otherwise lowers its pixel ratio on a slow (software) GPU,
    # and the frames come out upscaled from 75 % of the size.
    page.goto(f"{viewer.url}/?fixedDpr=1")
    session = viewer.wait_for_session(CONNECT_TIMEOUT_S)
    # The parts neither cast nor receive shadows, so the lights' shadow maps are work for nothing.
    session.target.scene.configure_default_lights(True, cast_shadow=False)
    return session


def _frame_for_video(session: Session, size: tuple[int, int]) -> None:
    """Point the tab's camera at the whole layout for a video of `size`, and wait until it has settled."""
    W, H = size
    cam = session.target.camera
    position, look_at = video_framing(session, W / H, float(cam.fov))
    cam.position, cam.look_at = position, look_at  # position first: it drags look_at along
    settle_camera(session.target)


class _Closing:
    """A context manager that closes `thing` on the way out."""

    def __init__(self, thing):
        self.thing = thing

    def __enter__(self):
        return self.thing

    def __exit__(self, *exc) -> None:
        self.thing.close()


@contextmanager
def _quiet_teardown(manager):
    """Enter `manager`; on the way out after an error or an interrupt, a failing exit (the browser or
    Playwright's driver already gone) must not replace the exception that is propagating."""
    value = manager.__enter__()
    try:
        yield value
    except BaseException:
        try:
            manager.__exit__(None, None, None)
        except Exception:
            pass
        raise
    manager.__exit__(None, None, None)


def _sample(session: Session, run: dict, progress: bool) -> None:
    """Sample `run` (Session.sample's arguments) to completion, with a progress bar (drawn when it moves)."""
    session.panels.gui_autoplay.value = False  # the video paces the run itself
    session.sample(**run)
    time.sleep(0.05)
    bar = tqdm(total=None, desc="sampling", unit="update", disable=not progress)
    try:
        while session.sampling:
            recs = session.recordings
            if recs:
                total, n = sum(r.x.shape[0] - 1 for r in recs), sum(r.n_updates for r in recs)
                if (total, n) != (bar.total, bar.n):  # metrics run after the last update: no redraws then
                    bar.total, bar.n = total, n
                    bar.refresh()
            time.sleep(0.1)
        session.wait()
    finally:
        bar.close()
    if session.state != "done":
        raise RuntimeError(f"sampling did not finish: {session.panels.gui_status.content}")


def _capture(session: Session, out: Path, fps: float, size: tuple[int, int], fmt: str, progress: bool,
             **plan) -> Path:
    bar = tqdm(total=None, desc=f"render {Path(out).name}", unit="frame", disable=not progress)

    def step(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        return capture_video(session, out, fps=fps, size=size, fmt=fmt, on_progress=step, **plan)
    finally:
        bar.close()


def _export(session: Session, replay_out, every: int, fps: float, progress: bool) -> Path:
    bar = tqdm(total=len(frame_indices(session.frames, every)), desc="replay", unit="frame", disable=not progress)
    try:
        return export_replay(session, replay_out, every=every, fps=fps, on_progress=lambda n, _: bar.update(n - bar.n))
    finally:
        bar.close()

# -- the filmstrip, headless (scorepa-viz still) -------------------------------------------------

@dataclass(frozen=True)
class StillConfig:
    """Write a coarse-to-fine filmstrip PNG: one sample of a test shape at the updates nearest each σ level, labelled."""

    out: Path  # the PNG to write.
    source: SourceField = Source()
    shape: int = 0  # index into the test split.
    sigmas: str = ",".join(f"{s:g}" for s in DEFAULT_SIGMAS)  # the σ levels, comma-separated, coarse to fine (one panel each).
    seed: int = 0  # seed of the initial noise.
    panel: str = "360x360"  # size of one panel, WIDTHxHEIGHT.
    chromium: str = CHROMIUM  # the chromium executable that renders (Debian's; never downloaded).
    sampler: SamplerFlags = SamplerFlags()  # the sampler and its knobs (--sampler.steps N, ...).


def write_filmstrip(config: StillConfig, *, resources: Resources | None = None) -> Path:
    """Sample one test shape (one sample) in a headless viewer and write its filmstrip PNG; returns its path."""
    out, shape, seed, panel, chromium = config.out, config.shape, config.seed, parse_size(config.panel), config.chromium
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out must be a .png, got {out.name}")
    levels = parse_sigmas(config.sigmas)
    check_chromium(chromium)
    if resources is None:
        resources = load_resources(config.source, samples=1)
    resources.check_shape(shape)
    viewer = start_viewer(resources, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory(prefix="scorepa-chromium-") as profile:
            ctx = launch_chromium(pw, profile, (max(panel[0], 640), max(panel[1], 480)), chromium)
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.goto(viewer.url)
                session = viewer.wait_for_session(CONNECT_TIMEOUT_S)
                session.sample(config=_run_knobs(config.sampler, resources), shape=shape, k=1, seed=seed, compare=False)
                time.sleep(0.05)
                session.wait()
                if session.state != "done":
                    raise RuntimeError(f"sampling did not finish: {session.panels.gui_status.content}")
                img = filmstrip(session, levels, panel)
            finally:
                ctx.close()
    finally:
        viewer.stop()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    img.save(tmp, format="PNG")
    os.replace(tmp, out)
    print(f"wrote {out}")
    return out
