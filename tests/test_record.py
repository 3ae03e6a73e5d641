"""Sampling videos and standalone replays: frame-exact mp4s rendered by headless chromium, and a
replay folder that viser's own client plays with no Python behind it.

One small recorded run (the exact-score stand-in model, N = 12, C_F = 4, K = 2, every 2nd update,
320 x 240) feeds the video and replay tests; chromium is Debian's, never downloaded.
"""

from __future__ import annotations

import io
import time

import imageio.v2 as iio
import numpy as np
import pytest
import viser
from PIL import Image

from browser_util import TIMEOUT_MS, launch, wait_until
from scorepa_viz.app import Session, start_viewer
from scorepa_viz.app.headless import record
from scorepa_viz.app.recorder import Recorder
from scorepa_viz.app.replay import REPLAY_FILE, serve_replay
from scorepa_viz.app.video import Caption, VideoWriter, annotate, frame_indices, parse_size
from scorepa_viz.samplers import SamplerConfig
from test_app_server import click, small_run, tiny_resources

STEPS, FINAL, EVERY, SIZE = 12, 4, 2, (320, 240)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """record(): a viewer, headless chromium at 320 x 240, the run, its mp4 and its replay folder.

    Its own Playwright runs inside record(), so tests list it before `browser` (one per thread at a time).
    """
    out = tmp_path_factory.mktemp("record")
    written = record(out / "chair.mp4", samples=2, seed=0, every=EVERY, fps=10, size=SIZE,
                     config=SamplerConfig.for_category("chair", steps=STEPS, final_corrector_steps=FINAL),
                     replay_out=out / "replay",
                     resources=tiny_resources(assembling=True), progress=False)
    return written


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = launch(pw, tmp_path_factory.mktemp("profile"), (800, 600))
        yield ctx
        ctx.close()


def read_video(path) -> list[np.ndarray]:
    return [frame.astype(np.float32) for frame in iio.get_reader(path, format="FFMPEG")]


def scene_part(frame: np.ndarray) -> np.ndarray:
    """The frame below the caption box and above the progress bar: what the renderer drew."""
    H = frame.shape[0]
    return frame[int(0.3 * H): int(0.95 * H)]


# -- pure helpers ------------------------------------------------------------------------------------
def test_frame_indices_take_every_nth_update_and_always_the_last():
    assert frame_indices(28, 2).tolist() == list(range(0, 28, 2)) + [27]
    assert frame_indices(27, 2).tolist() == list(range(0, 27, 2))
    assert frame_indices(5, 1).tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError):
        frame_indices(5, 0)


def test_sizes_are_rounded_down_to_even_and_bad_sizes_raise():
    assert parse_size("1280x720") == (1280, 720)
    assert parse_size("321x241") == (320, 240)
    for bad in ("1280", "axb", "8x8"):
        with pytest.raises(ValueError):
            parse_size(bad)


def test_a_gif_has_every_frame_and_the_caption_is_drawn_into_it(tmp_path):
    blank = np.full((60, 80, 3), 255, np.uint8)
    frames = [annotate(blank, Caption("title", (f"step {i}",), i / 3)) for i in range(4)]
    assert np.abs(frames[0].astype(int) - blank).max() > 100  # text and bar are in the pixels
    with VideoWriter(tmp_path / "a.gif", fps=10, fmt="gif") as w:
        for f in frames:
            w.append(f)
    back = [np.asarray(f) for f in iio.mimread(tmp_path / "a.gif")]
    assert len(back) == 4 and back[0].shape[:2] == (60, 80)


def test_missing_chromium_is_a_one_line_value_error(tmp_path):
    with pytest.raises(ValueError, match="chromium") as err:
        record(tmp_path / "x.mp4", resources=tiny_resources(), chromium="/nonexistent/chromium", progress=False)
    assert "\n" not in str(err.value)


def test_export_replay_button_writes_a_self_contained_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources())
    recorder = Recorder(session)
    try:
        small_run(session)
        click(session.panels.gui_sample)
        assert session.wait(30) and session.state == "done"
        click(session.panels.gui_export_replay)
        wait_until(lambda: not session.busy and recorder.last_path is not None, timeout=30)
        folder = recorder.last_path
        assert folder.parent == tmp_path / "recordings"
        assert {"index.html", REPLAY_FILE, "play.html"} <= {p.name for p in folder.iterdir()}
        assert f"playbackPath={REPLAY_FILE}" in (folder / "play.html").read_text()
    finally:
        session.close()
        server.stop()


# -- the recorded video -------------------------------------------------------------------------------
def test_recorded_mp4_has_one_frame_per_shown_update_at_the_asked_size(recorded):
    n_frames = SamplerConfig(steps=STEPS, final_corrector_steps=FINAL).num_updates() + 1  # + the prior x_T
    expected = len(range(0, n_frames, EVERY)) + (1 if (n_frames - 1) % EVERY else 0)
    frames = read_video(recorded["video"])
    assert len(frames) == expected
    assert frames[0].shape == (SIZE[1], SIZE[0], 3)


def test_noise_mid_run_and_assembled_frames_all_differ(recorded):
    frames = read_video(recorded["video"])
    first, mid, last = (scene_part(frames[i]) for i in (0, len(frames) // 2, -1))
    assert first.std() > 10 and last.std() > 10, "blank renders"
    for a, b in ((first, last), (first, mid), (mid, last)):
        assert np.abs(a - b).mean() > 2.0, "the scene did not change between those updates"


# -- the replay ---------------------------------------------------------------------------------------
def test_exported_replay_plays_in_chromium_without_python_behind_it(recorded, browser):
    folder = recorded["replay"]
    assert (folder / "index.html").stat().st_size > 100_000  # viser's whole client, not a stub
    httpd, url = serve_replay(folder)
    page = browser.new_page()
    try:
        page.goto(url)
        page.get_by_label("Show scene tree").first.wait_for(timeout=TIMEOUT_MS)  # viser's playback bar
        page.locator("canvas").first.wait_for(timeout=TIMEOUT_MS)
        time.sleep(2.0)  # let the player reach the assembled frames
        shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(np.float32)
        assert shot[: int(0.85 * shot.shape[0])].std() > 10, "the replay shows a blank scene"
    finally:
        page.close()
        httpd.shutdown()


def test_record_button_in_the_viewer_saves_and_downloads_a_video(browser, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0)
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        session = viewer.wait_for_session()
        small_run(session, steps=6, final=2, k=2)
        click(session.panels.gui_sample)
        assert session.wait(30) and session.state == "done"
        session.panels.gui_record_every.value = 4
        session.panels.gui_record_size.value = "640x360"
        with page.expect_download(timeout=TIMEOUT_MS) as download:
            page.get_by_text("Record", exact=True).click()  # open the folder
            page.get_by_role("button", name="Record video").click()
        assert download.value.suggested_filename.endswith(".mp4")
        recorder = viewer.recorder_of(session)
        wait_until(lambda: recorder.last_path is not None, timeout=30)
        path = recorder.last_path
        assert path.parent == tmp_path / "recordings"
        n = len(frame_indices(session.frames, 4))
        frames = read_video(path)
        assert len(frames) == n and frames[0].shape == (360, 640, 3)
    finally:
        page.close()
        viewer.stop()
