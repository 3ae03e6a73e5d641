"""The layout by shape size, the camera that frames it, fading parts, N's log slider, and number boxes
that never run with a value the user cannot see (issue 16).

The layout is checked numerically (scene.plan_layout, fit_camera, screen_overlaps); the browser
tests drive Debian's chromium headless against an in-process viewer with the tiny model.
"""

from __future__ import annotations

import io
import itertools
import time

import numpy as np
import pytest
from PIL import Image

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz.app.scene import nodes as sc
from scorepa_viz.app.scene.stage import FRAME_FOV, PANEL_PX
from test_app_browser import number_box, open_viewer, shown_n, slider_row

WIDE_TABLE = (np.array([-1.1, -0.35, -0.5]), np.array([1.1, 0.35, 0.5]))  # wider than the old 1.5 spacing
TALL_CHAIR = (np.array([-0.48, -0.91, -0.53]), np.array([0.48, 0.91, 0.53]))
FOV, ASPECT = FRAME_FOV, 1.6  # the framing the viewer sets, on a 1280x800 page


def boxes_overlap(a: tuple, b: tuple) -> bool:
    (_, lo1, hi1), (_, lo2, hi2) = a, b
    return bool(np.all(np.minimum(hi1, hi2) - np.maximum(lo1, lo2) > 1e-9))


@pytest.mark.parametrize("box", [WIDE_TABLE, TALL_CHAIR], ids=["wide table", "tall chair"])
@pytest.mark.parametrize("k, lanes", [(4, 1), (10, 1), (4, 2), (10, 2)])
def test_no_two_areas_of_the_layout_overlap(box, k, lanes):
    layout = sc.plan_layout(*box, k, lanes, bglobal=True, input_parts=7)
    for a, b in itertools.combinations(layout.boxes(), 2):
        assert not boxes_overlap(a, b), (a[0], b[0])


def test_columns_are_spaced_by_the_shape_width():
    layout = sc.plan_layout(*WIDE_TABLE, 4)
    pitch = np.diff(layout.samples[0, :, 0])
    assert np.allclose(pitch, pitch[0]) and pitch[0] > 2.2 > sc.SPACING  # 2.2 wide: the old 1.5 overlapped


def test_k10_is_two_rows_of_five_and_compare_rows_sit_further_apart():
    layout = sc.plan_layout(*TALL_CHAIR, 10)
    assert layout.cols == 5 and len(set(layout.samples[0, :, 2].round(6))) == 2
    assert sc.grid_columns(7) == 4 and sc.grid_columns(5) == 5
    both = sc.plan_layout(*TALL_CHAIR, 4, 2)
    one_row = sc.row_pitch(TALL_CHAIR[0], TALL_CHAIR[1], *TALL_CHAIR, sc.LABEL_H)
    assert both.samples[0, 0, 2] - both.samples[1, 0, 2] > one_row  # lanes: a row pitch and more


def test_the_input_grid_sits_behind_every_sample_row():
    layout = sc.plan_layout(*TALL_CHAIR, 10, 2, input_parts=12)
    assert layout.inputs_hi[2] < (layout.samples[..., 2] + TALL_CHAIR[0][2]).min()


@pytest.mark.parametrize("box", [WIDE_TABLE, TALL_CHAIR], ids=["wide table", "tall chair"])
@pytest.mark.parametrize("k", [1, 4, 10])
def test_the_camera_fits_everything_and_nothing_overlaps_on_screen(box, k):
    layout = sc.plan_layout(*box, k, 1, bglobal=True, input_parts=5)
    window = (-0.95, 0.45)  # the right quarter of the canvas is under the GUI panel
    position, look_at = sc.fit_camera(layout.corners(), ASPECT, FOV, ndc_x=window)
    xy = sc.project(layout.corners(), position, look_at, ASPECT, FOV)
    assert xy[:, 0].min() >= window[0] - 1e-6 and xy[:, 0].max() <= window[1] + 1e-6
    assert np.abs(xy[:, 1]).max() <= 0.92 + 1e-6
    assert max(np.ptp(xy[:, 0]) / (window[1] - window[0]), np.ptp(xy[:, 1]) / 1.82) > 0.98  # as close as fits
    assert sc.screen_overlaps(layout, position, look_at, ASPECT, FOV) == []


def test_parts_far_from_their_area_fade():
    lo, hi = TALL_CHAIR
    centres = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 9.0, 0.0]])
    levels = sc.fade_level(centres, lo, hi)
    assert levels[0] == 0 and levels[1] == 0  # inside, or just outside the margin
    assert levels[3] == len(sc.FADE_LEVELS) - 1 and 0 < levels[2] <= levels[3]


# -- in the browser -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_typing_letters_into_a_number_box_shows_and_runs_the_last_valid_value(browser, viewer):
    page = open_viewer(browser, viewer)
    try:
        session = viewer.wait_for_session()
        p = session.panels
        p.gui_autoplay.value = False
        p.gui_steps.value, p.gui_final_corrector_steps.value = 6, 2
        r = number_box(page, p.gui_snr.label)
        wait_until(lambda: r.input_value() == f"{p.gui_snr.value:g}")
        valid = p.gui_snr.value
        r.fill("abc")  # the browser accepts no letters: the box goes blank and sends nothing
        r.press("Tab")
        assert r.input_value() == ""
        page.get_by_role("button", name="Sample").click()
        page.get_by_text("done —", exact=False).wait_for(timeout=TIMEOUT_MS)
        assert session.recordings[0].config.snr == valid
        wait_until(lambda: r.input_value() == f"{valid:g}", timeout=5)  # the box shows what ran
    finally:
        page.close()


@pytest.mark.slow
def test_the_caption_counts_css_pixels_on_a_high_dpi_screen(browser, viewer):
    """Labels are sized in CSS pixels, the canvas reports device pixels: at a device pixel ratio of 2
    the caption's scale (pixels per unit) is the CSS one, else it would sit half as high over the labels."""
    page = browser.new_page()  # a persistent context fixes its scale: emulate a DPR-2 screen through CDP
    try:
        size = page.viewport_size
        page.context.new_cdp_session(page).send("Emulation.setDeviceMetricsOverride", {
            "width": size["width"], "height": size["height"], "deviceScaleFactor": 2, "mobile": False})
        page.goto(viewer.url)
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        session = viewer.wait_for_session()
        stage = session.stage
        assert stage.device_pixel_ratio == 2  # read by the link's probe before the session is handed out
        wait_until(lambda: session.target.camera.image_height > 1.2 * page.evaluate("innerHeight"))
        stage.frame_camera(force=True)
        aspect, fov, panel, _ = stage._viewport()
        position, look_at = stage.fit_camera(aspect, fov, panel)
        css = page.evaluate("innerHeight") / (2 * np.linalg.norm(position - look_at) * np.tan(fov / 2))
        assert stage._px_per_unit == pytest.approx(css, rel=0.3)  # viser may lower its canvas ratio to 75 %
        assert panel == pytest.approx(PANEL_PX / page.evaluate("innerWidth"), rel=0.3)  # room for the panel too
    finally:
        page.close()


@pytest.mark.slow
def test_the_n_slider_is_even_in_log_n_shows_n_and_its_ticks_do_not_overlap(browser, viewer):
    page = open_viewer(browser, viewer)
    try:
        session = viewer.wait_for_session()
        p = session.panels
        wait_until(lambda: shown_n(page) == 250)
        row = slider_row(page, "N: time steps")
        assert not row.locator(".mantine-NumberInput-root").is_visible()  # its box would show the track position
        track, thumb = row.locator(".mantine-Slider-root").bounding_box(), row.locator(".mantine-Slider-thumb")
        at = thumb.bounding_box()
        fraction = (at["x"] + at["width"] / 2 - track["x"]) / track["width"]
        assert fraction == pytest.approx(np.log10(125) / 3, abs=0.05)  # 250 of 2..2000, in log: 0.70 (linear: 0.12)
        labels = [row.locator(".mantine-Slider-markLabel").nth(i) for i in range(5)]
        assert [m.inner_text() for m in labels] == ["2", "10", "50", "250", "2000"]
        boxes = [m.bounding_box() for m in labels]
        assert all(a["x"] + a["width"] <= b["x"] for a, b in zip(boxes, boxes[1:])), boxes
        thumb.focus()
        n = p.gui_steps
        presses = n.position(251) - n.position(250)  # the keys step the track finely: N 251, skipping none
        for _ in range(presses):
            page.keyboard.press("ArrowRight")
        wait_until(lambda: n.value == 251 and shown_n(page) == 251)
        p.gui_steps.value = 741  # as a link does: any N, shown as itself
        wait_until(lambda: shown_n(page) == 741)
        assert p.gui_steps.value == 741
    finally:
        page.close()


@pytest.mark.slow
def test_paced_playback_reaches_the_end_and_reveals_the_metrics_in_the_browser(browser, viewer):
    page = open_viewer(browser, viewer)
    try:
        session = viewer.wait_for_session()
        p = session.panels
        p.gui_steps.value, p.gui_final_corrector_steps.value, p.gui_k.value = 20, 4, 3
        p.gui_speed.value, p.gui_loop.value = 2.0, False
        clicked = time.monotonic()
        page.get_by_role("button", name="Sample").click()
        # Read the playback off the session's own record, not by watching `session.playing` after the
        # click: Playwright's click returns once chromium acknowledges it, and a renderer busy drawing
        # the run can acknowledge it seconds late, after the 3.5 s playback is over (the failure of
        # issue 23: "no playback", or "revealed" at what the test took for the start).
        def ended() -> list:
            return [(t, e) for t, _, e in list(session.events) if t > clicked and e.startswith("the player ended")]

        try:
            wait_until(lambda: ended(), timeout=TIMEOUT_MS / 1000)
        except AssertionError:  # say what the session did instead
            raise AssertionError(f"no playback: state {session.state}, {p.gui_status.content!r}, events: "
                                 + " | ".join(f"{t} {who}: {what}" for t, who, what in list(session.events)[-25:])) from None
        starts = [t for t, _, e in list(session.events) if t > clicked and e.startswith("start the player at frame 0")]
        (end, last), = ended()
        assert len(starts) == 1 and 1.5 < end - starts[0] < 8, (starts, end)  # 2 s of playback, then the hold
        assert f"at frame {session.frames - 1} of {session.frames} (cancelled False)" in last
        assert session.state == "done" and not session.playing
        assert session.frame == session.frames - 1 and session.revealed
        page.get_by_text("done —", exact=False).wait_for(timeout=TIMEOUT_MS)
        assert any("★ best" in nodes.label.text for nodes in session.stage.lanes[0])
        assert "QDS" in p.gui_metrics.content
    finally:
        page.close()


@pytest.mark.slow
def test_the_default_playback_shows_both_phases_plays_once_and_rests_on_the_metrics(browser, viewer):
    """Issue 27: Sample with every default; the playback shows predictor and corrector steps, reaches the
    last update, and 12 s after its end the view is still the result with its metrics (no loop)."""
    page = open_viewer(browser, viewer)
    try:
        session = viewer.wait_for_session()
        p = session.panels
        assert not p.gui_loop.value  # play once is the default
        clicked = time.monotonic()
        page.get_by_role("button", name="Sample").click()
        shown, ended = set(), []
        deadline = time.monotonic() + TIMEOUT_MS / 1000 + 20
        while time.monotonic() < deadline and not ended:
            if session.playing:
                shown.add(p.gui_readout.content.split(" · ")[0])
            ended = [t for t, _, e in list(session.events) if t > clicked and e.startswith("the player ended")]
            time.sleep(0.03)
        assert ended, f"no playback: state {session.state}, {p.gui_status.content!r}"
        assert any("predictor step" in s for s in shown) and any("corrector step" in s for s in shown), shown
        last = session.frames - 1
        assert session.frame == last and session.revealed and "QDS" in p.gui_metrics.content
        before = page.screenshot()
        time.sleep(12)
        assert session.frame == last and not session.playing and session.revealed
        assert "QDS" in p.gui_metrics.content and "final prediction" in p.gui_readout.content
        after = page.screenshot()
        assert before == after or _same_picture(before, after), "the view changed after the playback ended"
    finally:
        page.close()


def _same_picture(a: bytes, b: bytes) -> bool:
    """Two PNG screenshots alike to within antialiasing noise."""
    x = np.asarray(Image.open(io.BytesIO(a)).convert("L"), dtype=np.float32)
    y = np.asarray(Image.open(io.BytesIO(b)).convert("L"), dtype=np.float32)
    return x.shape == y.shape and float(np.abs(x - y).mean()) < 0.5
