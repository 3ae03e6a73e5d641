"""Sampling videos and standalone replays: frame-exact mp4s rendered by headless chromium, and a
replay folder that viser's own client plays with no Python behind it.

One small recorded run (the exact-score stand-in model, N = 12, C_F = 4, K = 2, a 3 s video at
10 fps, 320 x 240) feeds the video and replay tests; chromium is Debian's, never downloaded. The
faults (a full disk, Ctrl-C mid-record) follow issue 18: one line, no partial file, the old file kept.
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import imageio.v2 as iio
import imageio_ffmpeg
import numpy as np
import pytest
import viser
from PIL import Image

from browser_util import TIMEOUT_MS, launch, page_pixels, wait_until
from scorepa_viz.app import Session, start_viewer
from scorepa_viz.app.capture.headless import RecordConfig, record
from scorepa_viz.app.capture.record_panel import Recorder
from scorepa_viz.app.capture.replay import REPLAY_FILE, serve_replay
from scorepa_viz.app.capture.plan import HOLD_S, TITLE_S, frame_indices, parse_size, plan_video
from scorepa_viz.app.capture.captions import Caption, annotate, run_stem
from scorepa_viz.app.capture.encode import VideoWriter, count_frames, write_video
from scorepa_viz.atomic import OutputError
from scorepa_viz.samplers import SamplerConfig
from fixtures import click, small_run, tiny_resources
from tmpfs_util import tmpfs

STEPS, FINAL, SIZE, FPS, DURATION = 12, 4, (320, 240), 10, 3.0
TQDM = re.compile(r"\[\d+:\d+(<[\d:?]+)?, [^\]]*\]\s*$")  # a progress bar's "[00:01<00:02, 3.1frame/s]"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """record(): a viewer, headless chromium at 320 x 240, the run, its mp4 and its replay folder.

    Its own Playwright runs inside record(), so tests list it before `browser` (one per thread at a time).
    """
    out = tmp_path_factory.mktemp("record")
    config = RecordConfig(out=out / "chair.mp4", samples=2, seed=0, duration=DURATION, fps=FPS,
                          size=f"{SIZE[0]}x{SIZE[1]}", replay_out=out / "replay",
                          sampler=SamplerConfig.for_category("chair", steps=STEPS, final_corrector_steps=FINAL))
    written = record(config, resources=tiny_resources(assembling=True), progress=False)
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
def test_frame_indices_take_one_update_in_every_n_and_always_the_last():
    assert frame_indices(12, 2).tolist() == [0, 3, 4, 7, 8, 11]
    assert frame_indices(11, 2).tolist() == [0, 3, 4, 7, 8, 10]
    assert frame_indices(5, 1).tolist() == [0, 1, 2, 3, 4]
    assert frame_indices(10, 3).tolist() == [0, 4, 8, 9]
    for n, every in ((28, 2), (550, 4), (37, 5)):
        idx = frame_indices(n, every)
        assert idx[0] == 0 and idx[-1] == n - 1 and (np.diff(idx) > 0).all()
        assert len(idx) in (-(-n // every), -(-n // every) + 1)  # one per window, and the last


def test_every_second_update_of_a_one_corrector_run_shows_both_phases():
    phases = ["prior"] + ["corrector", "predictor"] * 20
    shown = [phases[i] for i in frame_indices(len(phases), 2)[1:]]
    assert shown.count("corrector") >= 9 and shown.count("predictor") >= 9
    with pytest.raises(ValueError):
        frame_indices(5, 0)


def log_sigma_run(n_main: int = 500, n_final: int = 50) -> tuple[np.ndarray, list[str]]:
    """σ(t) and phases of an FPC-like run: the prior, a geometric descent, constant-σ final correctors."""
    sigma = np.concatenate([[25.0], np.geomspace(25.0, 0.01, n_main), np.full(n_final, 0.01)])
    return sigma, ["prior"] + ["predictor"] * n_main + ["final-corrector"] * n_final


def test_a_duration_gives_that_many_seconds_with_a_title_card_and_a_hold():
    sigma, phase = log_sigma_run()
    plan = plan_video(sigma, phase, 30, duration=10)
    assert plan.n_frames == 300 and plan.seconds == 10.0
    assert plan.title == round(TITLE_S * 30)
    hold = round(HOLD_S * 30)
    assert (plan.shown[-hold:] == len(sigma) - 1).all()  # the final assembly holds
    assert plan.shown[0] == 0 and (np.diff(plan.shown) >= 0).all()
    assert plan_video(sigma, phase, 30, frames=120).n_frames == 120


def test_video_frames_spread_evenly_in_log_sigma_not_in_updates():
    sigma, phase = log_sigma_run()
    plan = plan_video(sigma, phase, 30, duration=10, render_fps=None)
    run = plan.shown[: -round(HOLD_S * 30)]
    log_s = np.log(sigma[run])
    main = run[run < 501]
    # Evenly in log σ: each decade of noise gets about the same number of frames (3.4 decades here).
    decades = np.histogram(np.log10(sigma[main]), bins=[-2, -1, 0, 1, 1.4])[0]
    assert decades[:3].min() > 0.7 * decades[:3].max(), decades
    assert log_s[0] > log_s[-1]
    # ... and the constant-σ final correctors a short share, not their 9 % of the updates pushed to the end.
    assert 0.05 < (run > 500).mean() < 0.2


def test_renders_are_budgeted_and_every_still_works():
    sigma, phase = log_sigma_run()
    plan = plan_video(sigma, phase, 30, duration=10, render_fps=10)
    assert plan.renders <= 10 * 10 * 0.8 + 2  # the run part (7.5 s) at 10 renders a second, plus the hold
    n = len(sigma)
    every = plan_video(sigma, phase, 30, every=4)
    assert every.shown[: len(frame_indices(n, 4))].tolist() == frame_indices(n, 4).tolist()
    for bad in (dict(duration=0), dict(frames=1), dict(duration=5, every=2), dict(every=0)):
        with pytest.raises(ValueError):
            plan_video(sigma, phase, 30, **bad)


def test_a_video_follows_the_noise_in_wide_at_the_start_and_on_the_layout_at_the_end():
    """capture_video's default camera (video.follow_camera): the viewer's follow-in framing per frame."""
    from scorepa_viz.app.capture.video import follow_camera, look_at_wxyz
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources(assembling=True))
    try:
        session.panels.gui_autoplay.value = False
        small_run(session, steps=STEPS, final=FINAL, k=2)
        click(session.panels.gui_sample)
        assert session.wait(30)
        stage, last = session.stage, session.frames - 1
        (w0, p0, _), (w1, p1, fov) = follow_camera(session, 0, SIZE), follow_camera(session, last, SIZE)
        position, look_at = stage.fit_camera(SIZE[0] / SIZE[1], fov)  # the layout alone, no panel
        assert np.allclose(p1, position) and np.allclose(w1, look_at_wxyz(position, look_at))
        assert np.linalg.norm(p0 - look_at) > 1.5 * np.linalg.norm(p1 - look_at)  # σ 25 at the start: wide
        assert np.allclose(w0, w1, atol=1e-6)  # the same direction: it moves in, it does not turn
    finally:
        session.close()
        server.stop()


def test_file_names_say_the_category_once():
    session = SimpleNamespace(res=SimpleNamespace(category="chair"),
                              shape=SimpleNamespace(record=SimpleNamespace(shape_id="chair_0012")),
                              recordings=[SimpleNamespace(config=SimpleNamespace(sampler="fpc"))])
    stem = run_stem(session)
    assert stem.startswith("chair_0012_fpc_") and "chair_chair" not in stem


def moving_parts(n: int, size: tuple[int, int]) -> list[np.ndarray]:
    """n captioned frames of shaded discs gathering on a white ground, like a run seen from the camera."""
    W, H = size
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    colors = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189]], np.float32)
    rng = np.random.default_rng(0)
    start, goal = rng.uniform(0, 1, (5, 2)) * (W, H), rng.uniform(0.4, 0.6, (5, 2)) * (W, H)
    frames = []
    for i in range(n):
        a = min(i / (0.8 * n), 1.0)
        img = np.full((H, W, 3), 250, np.float32)
        for c, (x, y) in zip(colors, (1 - a) * start + a * goal):
            d = np.hypot(xx - x, yy - y) / (H / 10)
            inside = d < 1
            img[inside] = (c * (1.1 - 0.5 * d[..., None]))[inside]
        frames.append(annotate(img.clip(0, 255).astype(np.uint8), Caption("title", (f"step {i}",), i / n)))
    return frames


@pytest.mark.slow
def test_a_ten_second_gif_at_960x540_stays_under_five_megabytes(tmp_path):
    frames = moving_parts(100, (960, 540))  # 10 s at the GIF default of 10 fps
    out = write_video(tmp_path / "clip.gif", iter(frames), len(frames), fps=10)
    assert count_frames(out) == 100
    assert out.stat().st_size < 5e6, out.stat().st_size
    gif = Image.open(out)
    assert gif.size == (960, 540)


def test_a_gif_has_every_frame_and_the_caption_is_drawn_into_it(tmp_path):
    blank = np.full((60, 80, 3), 255, np.uint8)
    frames = [annotate(blank, Caption("title", (f"step {i}",), i / 3)) for i in range(4)]
    assert np.abs(frames[0].astype(int) - blank).max() > 100  # text and bar are in the pixels
    with VideoWriter(tmp_path / "a.gif", fps=10, fmt="gif") as w:
        for f in frames:
            w.append(f)
    back = [np.asarray(f) for f in iio.mimread(tmp_path / "a.gif")]
    assert len(back) == 4 and back[0].shape[:2] == (60, 80)
    assert list(tmp_path.iterdir()) == [tmp_path / "a.gif"]  # the lossless intermediate is gone


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def temporaries(folder) -> list:
    return [p for p in folder.rglob("*") if ".tmp-" in p.name]


@pytest.fixture
def small_disk(tmp_path):
    """A 5 MiB tmpfs (room for the up-front check, not for the video), holding a good `keep.mp4`."""
    with tmpfs(tmp_path / "small", "5m") as d:
        write_video(d / "keep.mp4", iter(moving_parts(4, (64, 48))), 4, fps=10)
        yield d


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_a_video_that_fills_the_disk_is_one_line_and_keeps_the_old_file(small_disk, fmt):
    target = small_disk / f"keep.{fmt}"
    if fmt == "gif":
        target.write_bytes((small_disk / "keep.mp4").read_bytes())
    before = digest(target)
    noise = np.random.default_rng(0).integers(0, 256, (40, 480, 640, 3), dtype=np.uint8)  # incompressible
    with pytest.raises(OutputError) as err:
        write_video(target, iter(noise), len(noise), fps=10, fmt=fmt)
    assert "\n" not in str(err.value) and str(target) in str(err.value)
    assert digest(target) == before and temporaries(small_disk) == []


def test_a_video_that_reads_back_short_is_refused_and_the_old_file_kept(tmp_path):
    target = tmp_path / "keep.mp4"
    write_video(target, iter(moving_parts(3, (64, 48))), 3, fps=10)
    before = digest(target)
    with pytest.raises(ValueError, match="read back"):
        write_video(target, iter(moving_parts(5, (64, 48))), 6, fps=10)  # one frame short
    assert digest(target) == before and temporaries(tmp_path) == []


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "scorepa_viz", *map(str, args)], capture_output=True,
                          text=True, timeout=120, **kw)


@pytest.mark.slow
def test_record_onto_a_full_disk_is_refused_before_the_work(tmp_path):
    with tmpfs(tmp_path / "full", "64k") as d:
        t0 = time.monotonic()
        r = cli("record", "--category", "chair", "--samples", "1", "--out", d / "x.mp4")
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "free on its disk" in lines[0], r.stderr
        assert list(d.iterdir()) == [] and time.monotonic() - t0 < 30


@pytest.mark.slow
def test_ctrl_c_mid_record_exits_130_in_one_line_and_keeps_the_old_video(tmp_path):
    out = tmp_path / "chair.mp4"
    write_video(out, iter(moving_parts(5, (64, 48))), 5, fps=10)
    before = digest(out)
    # A terminal's Ctrl-C signals the whole foreground process group (Playwright's driver included):
    # the command runs in a group of its own and the group gets SIGINT.
    p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", "record", "--category", "chair", "--samples", "1",
                          "--sampler.steps", "20", "--sampler.final-corrector-steps", "5", "--size", "320x240",
                          "--duration", "20", "--render-fps", "30", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and p.poll() is None and not temporaries(tmp_path):
            time.sleep(0.1)
        assert p.poll() is None, "record ended before the signal"
        time.sleep(1.0)  # into the rendering
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    lines = [seg.strip() for line in err.splitlines() for seg in line.split("\r")
             if seg.strip() and not TQDM.search(seg)]  # progress bars aside
    assert lines == ["scorepa-viz: interrupted (SIGINT)"], err[-2000:]
    assert digest(out) == before and temporaries(tmp_path) == []


def test_sizes_are_rounded_down_to_even_and_bad_sizes_raise():
    assert parse_size("1280x720") == (1280, 720)
    assert parse_size("321x241") == (320, 240)
    for bad in ("1280", "axb", "8x8"):
        with pytest.raises(ValueError):
            parse_size(bad)


def test_missing_chromium_is_a_one_line_value_error(tmp_path):
    with pytest.raises(ValueError, match="chromium") as err:
        record(RecordConfig(out=tmp_path / "x.mp4", chromium="/nonexistent/chromium"), resources=tiny_resources(),
               progress=False)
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
@pytest.mark.slow
def test_recorded_mp4_has_the_asked_size_and_duration(recorded):
    frames = read_video(recorded["video"])
    assert len(frames) == round(DURATION * FPS)
    assert frames[0].shape == (SIZE[1], SIZE[0], 3)
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(recorded["video"]))
    assert n == len(frames) and abs(secs - DURATION) < 0.25


def test_the_video_opens_on_a_title_card_and_holds_the_result(recorded):
    frames = read_video(recorded["video"])
    title, hold = round(TITLE_S * FPS), round(HOLD_S * FPS)
    # (H.264 blurs a repeated picture's edges a little: compare means, not single pixels.)
    assert np.abs(frames[0] - frames[title - 1]).mean() < 1.0  # the card stays
    assert np.abs(frames[0] - frames[title]).mean() > 2.0  # then the run starts
    end = frames[-hold:]
    assert max(np.abs(f - end[0]).mean() for f in end) < 1.0  # the final assembly holds


def test_noise_mid_run_and_assembled_frames_all_differ(recorded):
    frames = read_video(recorded["video"])
    title, hold = round(TITLE_S * FPS), round(HOLD_S * FPS)
    run = [scene_part(f) for f in frames[title:-hold]]
    assert run[0].std() > 10 and run[-1].std() > 10, "blank renders"
    assert np.abs(run[0] - run[-1]).mean() > 2.0, "the noise and the assembly look alike"
    # Spread in log σ(t), the frames are distinct updates: the scene moves between them.
    moves = sum(np.abs(a - b).mean() > 0.2 for a, b in zip(run, run[1:]))
    assert moves >= 2, moves


# -- the replay ---------------------------------------------------------------------------------------
@pytest.mark.slow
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
        shot = page_pixels(page)
        assert shot[: int(0.85 * shot.shape[0])].std() > 10, "the replay shows a blank scene"
    finally:
        page.close()
        httpd.shutdown()


LATE_S = 60.0  # how late a replay's player may start on a loaded machine (30 s once fell short in a full CI run)


def _player_position(page) -> tuple[float, float]:
    """(now, end) of viser's playback bar, in seconds of the recording."""
    thumb = page.locator('[role="slider"][aria-valuemax]').first
    return float(thumb.get_attribute("aria-valuenow")), float(thumb.get_attribute("aria-valuemax"))


def test_a_replay_plays_once_and_rests_on_the_result_unless_asked_to_loop(recorded, browser):
    # The player starts once its scene has loaded, which on a busy machine is seconds after its bar
    # appears: each check waits for the moment it is about (up to LATE_S), not a fixed time after load.
    page = browser.new_page()
    url = (recorded["replay"] / "replay.html").as_uri()
    try:
        page.goto(url)
        page.locator('[role="slider"][aria-valuemax]').first.wait_for(state="attached", timeout=TIMEOUT_MS)
        _, end = _player_position(page)
        last = []

        def resting() -> bool:  # into the final hold and no longer moving
            last.append(_player_position(page)[0])
            time.sleep(0.5)
            return len(last) >= 2 and last[-1] == last[-2] >= end - 1.5

        wait_until(resting, timeout=end + LATE_S)
        first, _ = _player_position(page)
        time.sleep(2.0)
        second, _ = _player_position(page)
        assert first == second >= end - 1.5, (first, second, end)  # paused in the final hold, on the result
        page.goto(url + "?loop=1")
        page.locator('[role="slider"][aria-valuemax]').first.wait_for(state="attached", timeout=TIMEOUT_MS)
        seen = []

        def went_back() -> bool:
            seen.append(_player_position(page)[0])
            return any(b < a for a, b in zip(seen, seen[1:]))

        wait_until(went_back, timeout=2 * end + LATE_S)  # with ?loop=1 it starts over
    finally:
        page.close()


@pytest.mark.slow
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
        session.panels.gui_record_length.value = 0.0  # one frame per n-th update
        session.panels.gui_record_every.value = 4
        session.panels.gui_record_size.value = "1280x800"  # larger than the page: the asked size all the same
        with page.expect_download(timeout=TIMEOUT_MS) as download:
            page.get_by_text("Record", exact=True).click()  # open the folder
            page.get_by_role("button", name="Record video").click()
        assert download.value.suggested_filename.endswith(".mp4")
        recorder = viewer.recorder_of(session)
        wait_until(lambda: recorder.last_path is not None, timeout=60)
        path = recorder.last_path
        assert path.parent == tmp_path / "recordings" and "chair_chair" not in path.name
        fps = int(session.panels.gui_record_fps.value)
        n = round(TITLE_S * fps) + len(frame_indices(session.frames, 4)) + round(HOLD_S * fps)
        frames = read_video(path)
        assert len(frames) == n and frames[0].shape == (800, 1280, 3)
        assert temporaries(tmp_path) == []
    finally:
        page.close()
        viewer.stop()
