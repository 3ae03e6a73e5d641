"""Screenshots of the viewer mid-run and at the end, and how fast the server streams a run.

Serves the viewer (`run_viewer`, default checkpoint and test split of the category), drives Debian's
chromium headless (software WebGL), clicks "Sample" with K samples on one test shape, and saves
  viewer_early.png    the assemblies at a fraction `early` of the run,
  viewer_final.png    the final assemblies, with per-sample metrics,
  viewer_metrics.png  the same with the GUI scrolled to the metrics and SCD / sigma charts,
to `out`. Prints the sampler's updates/s and the frames/s the server pushed to the browser
(every update is recorded; streaming is capped at `max_fps` and drops frames beyond it).

    python benchmarks/viewer_screenshots.py --category chair --samples 4
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import tyro

from scorepa_viz.app import run_viewer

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
) -> None:
    """Save early / final / metrics screenshots of one run to `out` and print streaming rates."""
    from playwright.sync_api import sync_playwright

    if not os.path.exists(CHROMIUM):
        raise SystemExit(f"Debian chromium is required at {CHROMIUM} (apt-get install chromium)")
    out.mkdir(parents=True, exist_ok=True)
    viewer = run_viewer(category, checkpoint=checkpoint, data=data, host="127.0.0.1", port=0,
                        samples=samples, max_fps=max_fps, block=False)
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

            last = session.num_frames - 1
            _shot(page, session, round(early * last), out / "viewer_early.png")
            _shot(page, session, last, out / "viewer_final.png")
            page.get_by_text("QDS =", exact=False).first.scroll_into_view_if_needed()
            time.sleep(1.0)
            page.screenshot(path=str(out / "viewer_metrics.png"))
            print(f"saved viewer_early.png (update {round(early * last)} of {last}), viewer_final.png, "
                  f"viewer_metrics.png to {out}")
            ctx.close()
    finally:
        viewer.stop()


def _shot(page, session, frame: int, path: Path) -> None:
    session.show_frame(frame)
    page.get_by_text(f"update {frame} of", exact=False).first.wait_for(timeout=60_000)
    time.sleep(1.0)  # let software WebGL draw a few frames
    page.screenshot(path=str(path))


def _close_notifications(page) -> None:
    """Dismiss the "software WebGL" toast so it does not cover the scene."""
    buttons = page.locator(".mantine-Notification-closeButton")
    try:
        buttons.first.wait_for(timeout=5000)
    except Exception:  # no toast (e.g. a real GPU)
        return
    for button in buttons.all():
        try:
            button.click(timeout=2000)
        except Exception:
            pass


if __name__ == "__main__":
    tyro.cli(main)
