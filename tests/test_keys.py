"""Keyboard and stepping: phase jumps, Prev / Next, and hotkeys pressed in a real browser."""

from __future__ import annotations


import pytest

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz.app import start_viewer
from scorepa_viz.app.keys import phase_start
from scorepa_viz.samplers import SamplerConfig
from fixtures import tiny_resources

PHASES = ["prior", "predictor", "corrector", "predictor", "corrector",
          "final-corrector", "final-corrector", "final-corrector", "final-predictor"]


def test_next_phase_goes_to_the_start_of_the_next_stage():
    assert phase_start(PHASES, 0, 1) == 1
    assert phase_start(PHASES, 2, 1) == 5  # predictor and corrector updates are one stage: the PC steps
    assert phase_start(PHASES, 6, 1) == 8
    assert phase_start(PHASES, 8, 1) == 8  # stays at the end


def test_previous_phase_goes_to_this_stage_start_then_the_one_before():
    assert phase_start(PHASES, 7, -1) == 5
    assert phase_start(PHASES, 5, -1) == 1
    assert phase_start(PHASES, 0, -1) == 0


@pytest.mark.slow
def test_arrow_home_end_and_phase_keys_move_the_timeline_and_the_buttons_step(browser):
    viewer = start_viewer(tiny_resources(), host="127.0.0.1", port=0)
    try:
        page = browser.new_page()
        page.goto(viewer.url)
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        session = viewer.wait_for_session()
        session.panels.gui_autoplay.value = False  # the test steps by hand
        config = SamplerConfig(steps=4, final_corrector_steps=3)
        session.sample(config=config, k=1)
        assert session.wait(60) and session.state == "done"
        wait_until(lambda: not session.playing)
        session.show_frame(3)
        page.mouse.click(300, 400)  # focus the canvas, not a text field

        page.keyboard.press("ArrowRight")
        wait_until(lambda: session.frame == 4)
        page.keyboard.press("ArrowLeft")
        wait_until(lambda: session.frame == 3)
        page.keyboard.press("ArrowLeft")
        wait_until(lambda: session.frame == 2)
        page.keyboard.press("End")
        wait_until(lambda: session.frame == session.frames - 1)
        page.keyboard.press("Home")
        wait_until(lambda: session.frame == 0)
        phases = session.recordings[0].phase
        page.keyboard.press("n")
        wait_until(lambda: session.frame == 1)  # the PC steps begin
        page.keyboard.press("n")
        wait_until(lambda: phases[session.frame] == "final-corrector"
                   and phases[session.frame - 1] in ("predictor", "corrector"))

        page.get_by_role("button", name="◀ Prev", exact=True).click()
        wait_until(lambda: phases[session.frame] in ("predictor", "corrector"))
        page.get_by_role("button", name="Last", exact=True).click()
        wait_until(lambda: session.frame == session.frames - 1)
    finally:
        viewer.stop()
