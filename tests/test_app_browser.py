"""The viewer in a real browser: Debian's chromium driven by Playwright, headless, software WebGL.

Never runs `playwright install`: it needs /usr/bin/chromium and fails (not skips) without it.
The server runs in this process on 127.0.0.1, so the tests can look at the session the page drives.
"""

from __future__ import annotations

import pytest
import io
import re
import time
from pathlib import Path

import numpy as np
from PIL import Image

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz.samplers import SamplerConfig


def number_box(page, label: str):
    """The number box of a control: a number input's own, or the one beside a slider (the label names the slider)."""
    row = page.locator(".mantine-Flex-root", has=page.get_by_text(label, exact=True)).last
    return row.locator("input:not([type=hidden])").first


def type_number(page, label: str, value: str) -> None:
    field = number_box(page, label)
    field.fill(value)
    field.press("Enter")


def slider_row(page, label_start: str):
    """The row of a slider whose label starts with `label_start` (N's label carries its value)."""
    return page.locator(".mantine-Flex-root", has=page.get_by_text(re.compile("^" + re.escape(label_start)))).last


def click_track(page, label_start: str, fraction: float) -> None:
    """Click a slider's track at `fraction` of its width, as a hand does."""
    box = slider_row(page, label_start).locator(".mantine-Slider-root").bounding_box()
    page.mouse.click(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)


def shown_n(page) -> int:
    """N as the browser shows it, in the slider's label ("N: time steps = 250")."""
    text = page.get_by_text(re.compile(r"^N: time steps = \d+$")).first.inner_text()
    return int(text.rsplit("=", 1)[1])


def screenshot_at(page, session, frame: int, path: Path) -> np.ndarray:
    """Show a recorded frame, wait until the browser has it (the read-out arrives in the same atomic
    batch as the poses), and return the page as an (H, W, 3) array; also saved to `path`."""
    session.show_frame(frame)
    page.get_by_text(f"update {frame} of", exact=False).first.wait_for(timeout=TIMEOUT_MS)
    time.sleep(0.5)  # a few animation frames for the renderer
    png = page.screenshot(path=str(path))
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.float32)


def open_viewer(browser, viewer):
    page = browser.new_page()
    page.goto(viewer.url)
    page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)  # connected, GUI built
    return page


@pytest.mark.slow
def test_sample_in_the_browser_animates_and_typed_knobs_reach_the_server(browser, viewer, tmp_path):
    page = open_viewer(browser, viewer)
    try:
        session = viewer.wait_for_session()
        session.panels.gui_autoplay.value = False  # this test scrubs the timeline itself
        click_track(page, "N: time steps", 0.25)  # about 2 x 1000^0.25 = 11 on the log track
        type_number(page, "C_F: final correctors", "4")
        wait_until(lambda: session.panels.gui_final_corrector_steps.value == 4 and 5 <= shown_n(page) <= 25)
        n = shown_n(page)
        wait_until(lambda: session.panels.gui_steps.value == n)

        page.get_by_role("button", name="Sample").click()
        page.get_by_text("done —", exact=False).wait_for(timeout=TIMEOUT_MS)
        assert session.recordings[0].n_updates == SamplerConfig(steps=n, final_corrector_steps=4).num_updates()

        early = screenshot_at(page, session, 1, tmp_path / "early.png")
        final = screenshot_at(page, session, session.frames - 1, tmp_path / "final.png")
        assert early.std() > 10 and final.std() > 10, "a blank page"
        assert np.abs(early - final).mean() > 0.5, "the scene did not change between the first and last update"
    finally:
        page.close()


@pytest.mark.slow
def test_each_tab_gets_its_own_session(browser, viewer):
    pages = [open_viewer(browser, viewer), open_viewer(browser, viewer)]
    try:
        wait_until(lambda: len(viewer.sessions) == 2)
        click_track(pages[1], "N: time steps", 0.2)
        wait_until(lambda: shown_n(pages[1]) != 250)
        steps = lambda: sorted(s.panels.gui_steps.value for s in viewer.sessions.values())  # noqa: E731
        wait_until(lambda: steps() == sorted([shown_n(pages[1]), 250]))  # one tab changed, the other kept its own
        assert shown_n(pages[0]) == 250
    finally:
        for page in pages:
            page.close()


@pytest.mark.slow
def test_wait_for_session_returns_once_the_link_is_applied_so_knobs_set_then_stay(browser, viewer):
    """The tab's Links thread reads the page's address and writes the state it opens with into the
    knobs; a session handed out before that could have a knob the caller sets overwritten."""
    page = browser.new_page()
    try:
        page.goto(f"{viewer.url}/?samples=2&sampler.steps=7")
        session = viewer.wait_for_session(timeout=TIMEOUT_MS / 1000)
        p = session.panels
        assert (p.gui_k.value, p.gui_steps.value) == (2, 7)  # the link is in: nothing left to overwrite
        p.gui_k.value, p.gui_steps.value = 3, 9
        time.sleep(1.0)
        assert (p.gui_k.value, p.gui_steps.value) == (3, 9)
        wait_until(lambda: shown_n(page) == 9)
    finally:
        page.close()


@pytest.mark.slow
def test_the_category_selector_loads_another_model_in_the_same_tab(browser):
    from scorepa_viz.app import start_viewer
    from fixtures import tiny_resources

    asked = []

    def load(category):
        asked.append(category)
        if category == "lamp":
            raise ValueError("lamp.safetensors: no such checkpoint")
        return tiny_resources(assembling=True, category=category)

    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0, load=load)
    page = open_viewer(browser, viewer)
    try:
        chair = viewer.wait_for_session()
        assert chair.panels.gui_category.options == ("chair", "table", "lamp")
        chair.panels.gui_category.value = "lamp"  # as a pick in the browser does: the load fails
        assert chair.notices[-1][0] == "Can't load lamp" and chair.panels.gui_category.value == "chair"
        assert not chair.closed
        chair.panels.gui_category.value = "table"
        wait_until(lambda: chair.closed and any(s.res.category == "table" for s in viewer.sessions.values()))
        table = viewer.wait_for_session()
        assert table.res.category == "table" and table.panels.gui_category.value == "table"
        page.get_by_text("· table ·", exact=False).first.wait_for(timeout=TIMEOUT_MS)  # the new panel, same tab
        assert page.get_by_role("button", name="Sample").count() == 1  # the old panel is gone
        page.get_by_role("button", name="Sample").click()
        page.get_by_text("done —", exact=False).wait_for(timeout=TIMEOUT_MS)
        table.panels.gui_category.value = "chair"  # back: the first model is kept, not loaded again
        wait_until(lambda: table.closed and viewer.wait_for_session().res.category == "chair")
        assert asked == ["lamp", "table"]
    finally:
        page.close()
        viewer.stop()
