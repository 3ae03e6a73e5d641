"""Screenshots of the viewer mid-run and at the end, and how fast the server streams a run.

Serves the viewer (`run_viewer`, default checkpoint and test split of the category), drives Debian's
chromium headless (software WebGL), clicks "Sample" with K samples on one test shape, and saves
  viewer_early.png    the assemblies at a fraction `early` of the run,
  viewer_final.png    the final assemblies, with per-sample metrics,
  viewer_metrics.png  the same with the GUI scrolled to the metrics and SCD / sigma charts,
to `out`. Prints the sampler's updates/s and the frames/s the server pushed to the browser
(every update is recorded; streaming is capped at `max_fps` and drops frames beyond it).

With --gallery it instead takes, at 1280x800 with the shipped checkpoints, the finished run of
  layout_chair.png    chair shape 96 (tall, with B-Global), K 4,
  layout_table.png    table shape 37 (wide), K 4,
  layout_lamp.png     lamp shape 55 (the widest shade), K 4,
  layout_k10.png      chair shape 96, K 10 (two rows of five),
  layout_compare.png  chair shape 96, Compare PC vs FPC, K 4,
and checks in each that no two areas of the layout (samples, references, input grid, labels' room)
overlap on screen, with the camera the viewer chose ("Frame all").

With --lecture it instead presses Sample with every default, as a lecturer would, at 1280x720, and
saves lecture_{1,5,10,15,30,60}s.png at those seconds after the click (with --present, in
presentation mode: lecture_present_*.png), printing the read-out and the caption of each moment.

    python benchmarks/viewer_screenshots.py --category chair --samples 4
    python benchmarks/viewer_screenshots.py --gallery
    python benchmarks/viewer_screenshots.py --lecture [--present]
"""

from __future__ import annotations

import contextlib
import itertools
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import tyro

from scorepa_viz.app import run_viewer
from scorepa_viz.app.server import ViewConfig
from scorepa_viz.configs import Source
from scorepa_viz.app.scene.nodes import screen_overlaps

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]


def main(
    out: Path = REPO / "docs" / "screenshots",
    category: str = "chair",
    checkpoint: Path | None = None,
    data: Path | None = None,
    samples: int = 4,
    shape: int = 0,
    seed: int = 0,
    early: float = 0.5,
    max_fps: float = 30.0,
    width: int = 1600,
    height: int = 900,
    timeout_s: float = 600.0,
    gallery: bool = False,
    lecture: bool = False,
    present: bool = False,
) -> None:
    """Save early / final / metrics screenshots of one run to `out` and print streaming rates (or the gallery)."""
    from playwright.sync_api import sync_playwright

    if not os.path.exists(CHROMIUM):
        raise SystemExit(f"Debian chromium is required at {CHROMIUM} (apt-get install chromium)")
    out.mkdir(parents=True, exist_ok=True)
    if gallery:
        return take_gallery(out, max_fps, timeout_s)
    if lecture:
        return take_lecture(out, category, present)
    viewer = run_viewer(ViewConfig(Source(category=category, checkpoint=checkpoint, data=data), port=0,
                                   samples=samples, max_fps=max_fps), block=False)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
            ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                        args=CHROMIUM_ARGS, viewport={"width": width, "height": height})
            page = ctx.new_page()
            page.goto(viewer.url)
            page.get_by_role("button", name="Sample").wait_for(timeout=120_000)
            session = viewer.wait_for_session()
            session.panels.gui_shape.value = shape  # loads the shape (its callback runs here)
            session.panels.gui_k.value = samples
            session.panels.gui_seed.value = seed
            session.panels.gui_autoplay.value = False  # else the player's playback overrides the frames shown below
            _close_notifications(page)

            start = time.perf_counter()
            page.get_by_role("button", name="Sample").click()
            page.get_by_text("done —", exact=False).wait_for(timeout=timeout_s * 1000)
            wall = time.perf_counter() - start
            stats = session.stats
            record = session.shape.record
            print(f"{category} shape {shape} ({record.shape_id}, {session.shape.num_parts} parts), K = {samples}, "
                  f"{session.recordings[0].config}")
            print(f"sampler: {stats['updates']} updates in {stats['seconds']:.2f} s = {stats['updates_per_s']:.1f} updates/s")
            print(f"server pushed {stats['frames_sent']} frames = {stats['frames_per_s']:.1f} frames/s "
                  f"(cap {max_fps:g}; each frame = {samples} x {session.shape.num_parts} part poses in one atomic batch)")
            print(f"metrics (SCD/PA/CA/QDS/WQDS + SCD curve): {stats['metrics_seconds']:.2f} s; "
                  f"click-to-done seen in the browser: {wall:.2f} s; {os.cpu_count()} CPU cores")

            last = session.frames - 1
            _shot(page, session, round(early * last), out / "viewer_early.png")
            _shot(page, session, last, out / "viewer_final.png")
            page.get_by_text("QDS =", exact=False).first.scroll_into_view_if_needed()
            time.sleep(1.0)
            _close_notifications(page, wait_s=0)
            page.screenshot(path=str(out / "viewer_metrics.png"))
            print(f"saved viewer_early.png (update {round(early * last)} of {last}), viewer_final.png, "
                  f"viewer_metrics.png to {out}")
            ctx.close()
    finally:
        viewer.stop()


GALLERY = (  # (file, category, shape, K, compare)
    ("layout_chair.png", "chair", 96, 4, False),
    ("layout_k10.png", "chair", 96, 10, False),
    ("layout_compare.png", "chair", 96, 4, True),
    ("layout_table.png", "table", 37, 4, False),
    ("layout_lamp.png", "lamp", 55, 4, False),
)


def take_gallery(out: Path, max_fps: float, timeout_s: float, size: tuple[int, int] = (1280, 800)) -> None:
    """The finished runs of GALLERY, one viewer per category; prints each view's worst on-screen overlap."""
    for category, views in itertools.groupby(GALLERY, key=lambda v: v[1]):
        viewer = run_viewer(ViewConfig(Source(category=category), port=0, max_fps=max_fps), block=False)
        try:
            with _tab(viewer, size) as (page, session):
                p = session.panels
                p.gui_autoplay.value = False  # stand at the result: metrics on show
                _close_notifications(page)
                for name, _, shape, k, compare in views:
                    p.gui_shape.value = shape
                    session.sample(k=k, seed=0, compare=compare)
                    if not session.wait(timeout_s) or session.state != "done":
                        raise SystemExit(f"{name}: the run did not finish ({session.state})")
                    session.show_frame(session.frames - 1)
                    session.stage.frame_camera(force=True)
                    page.get_by_text("done —", exact=False).first.wait_for(timeout=60_000)
                    time.sleep(2.0)  # software WebGL: let it draw the moved camera and the labels
                    _close_notifications(page, wait_s=0)
                    time.sleep(0.5)
                    page.screenshot(path=str(out / name))
                    worst = screen_overlap(session)
                    print(f"{name}: {category} shape {shape} ({session.shape.record.shape_id}, "
                          f"{session.shape.num_parts} parts), K {k}{', compare' if compare else ''}; "
                          f"deepest on-screen overlap of two areas: {worst:.3f} (NDC units; 0 = none)")
        finally:
            viewer.stop()
    print(f"saved {', '.join(v[0] for v in GALLERY)} to {out}")


LECTURE_S = (1, 5, 10, 15, 30, 60)  # seconds after Sample (issue 27's check)


def take_lecture(out: Path, category: str, present: bool, size: tuple[int, int] = (1280, 720)) -> None:
    """Sample with the defaults and screenshot the tab at LECTURE_S seconds after the click."""
    viewer = run_viewer(ViewConfig(Source(category=category), port=0, present=present), block=False)
    stem = "lecture_present" if present else "lecture"
    try:
        with _tab(viewer, size) as (page, session):
            _close_notifications(page)
            start = time.perf_counter()
            page.get_by_role("button", name="Sample").click()
            for at in LECTURE_S:
                time.sleep(max(0.0, start + at - time.perf_counter()))
                _close_notifications(page, wait_s=0)
                page.screenshot(path=str(out / f"{stem}_{at}s.png"))
                caption = session.stage._caption.text if session.stage._caption is not None else ""
                readout = session.panels.gui_readout.content.split("\n")[0]
                print(f"{at:>2} s: state {session.state}, frame {session.frame} of {session.frames - 1}, "
                      f"metrics {'on' if session.revealed else 'off'} · {readout} · caption: {caption!r}", flush=True)
    finally:
        viewer.stop()
    print(f"saved {', '.join(f'{stem}_{at}s.png' for at in LECTURE_S)} to {out}")


def screen_overlap(session) -> float:
    """The largest on-screen overlap of two areas' fronts (scene.screen_overlaps), as the tab's camera sees them."""
    cam = session.target.camera
    pairs = screen_overlaps(session.stage.layout(), np.asarray(cam.position), np.asarray(cam.look_at),
                            cam.aspect, cam.fov)
    return max((share for _, _, share in pairs), default=0.0)


@contextlib.contextmanager
def _tab(viewer, size: tuple[int, int]):
    """(page, session) of a headless chromium tab of `viewer` at `size`, once its GUI is built."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                    args=CHROMIUM_ARGS, viewport={"width": size[0], "height": size[1]})
        try:
            page = ctx.new_page()
            page.goto(viewer.url)
            page.get_by_role("button", name="Sample").wait_for(timeout=120_000)
            yield page, viewer.wait_for_session()
        finally:
            ctx.close()


def _shot(page, session, frame: int, path: Path) -> None:
    session.show_frame(frame)  # returns once the frame's poses are sent (the read-out may sit in a folded folder)
    if session.frame != frame:
        raise SystemExit(f"the viewer did not show frame {frame} (it shows {session.frame})")
    time.sleep(2.0)  # let software WebGL draw a few frames
    _close_notifications(page, wait_s=0)
    time.sleep(0.5)
    page.screenshot(path=str(path))


def _close_notifications(page, wait_s: float = 5.0) -> None:
    """Dismiss the "software WebGL" toast so it does not cover the scene (it can come at any time:
    called again just before each screenshot, without the wait)."""
    buttons = page.locator(".mantine-Notification-closeButton")
    if wait_s > 0:
        try:
            buttons.first.wait_for(timeout=wait_s * 1000)
        except Exception:  # no toast (e.g. a real GPU)
            return
    for button in buttons.all():
        try:
            button.click(timeout=2000)
        except Exception:
            pass


if __name__ == "__main__":
    tyro.cli(main)
