"""Stills for slides: the σ levels' frames, the camera, and real filmstrip / snapshot PNGs rendered by chromium."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz.app import start_viewer
from scorepa_viz.app.capture.headless import StillConfig, write_filmstrip
from scorepa_viz.app.capture.stills import LABEL_H, look_at_wxyz, nearest_frames, parse_sigmas, png_bytes
from scorepa_viz.geometry import quaternion_to_matrix
from scorepa_viz.samplers import SamplerConfig
from fixtures import tiny_resources
import torch


def test_each_level_gets_the_frame_nearest_it_on_a_log_scale_the_latest_of_ties():
    sigma = np.array([25.0, 10.0, 10.0, 3.0, 1.1, 0.95, 0.3, 0.01, 0.01])
    assert nearest_frames(sigma, [25, 10, 1, 0.2, 0.001]) == [0, 2, 5, 6, 8]
    assert nearest_frames(sigma, [0.001], n_frames=5) == [4]  # only the frames recorded so far


def test_sigma_levels_parse_and_bad_ones_are_refused():
    assert parse_sigmas("5, 1,0.3") == (5.0, 1.0, 0.3)
    for bad in ("", "5,-1", "a,b", ",".join(["1"] * 13)):
        with pytest.raises(ValueError):
            parse_sigmas(bad)


def test_the_still_camera_looks_at_its_target_with_y_up():
    position, target = np.array([2.0, 1.5, 3.0]), np.array([0.5, 0.0, -0.2])
    R = quaternion_to_matrix(torch.tensor(look_at_wxyz(position, target), dtype=torch.float64)).numpy()
    forward = (target - position) / np.linalg.norm(target - position)
    np.testing.assert_allclose(R[:, 2], forward, atol=1e-9)  # OpenCV: +z forward
    assert R[1, 1] < 0  # +y down in the image is world -y: the world's up is up


def test_a_noisier_panel_is_seen_from_farther_away():
    from scorepa_viz.app.capture.stills import assembly_camera

    origin = np.array([1.0, 0.0, -2.0])
    reach = [np.linalg.norm(assembly_camera(origin, spread=s)[1] - origin) for s in (0.0, 1.0, 3.0)]
    assert reach[0] < reach[1] < reach[2] and reach[2] > 2.5 * reach[0]
    np.testing.assert_allclose(assembly_camera(origin, spread=-1.0)[1], assembly_camera(origin)[1])


def panels_of(img: np.ndarray, n: int, width: int) -> list[np.ndarray]:
    return [img[:-LABEL_H, i * width:(i + 1) * width].astype(np.float32) for i in range(n)]


@pytest.mark.slow
def test_the_filmstrip_command_writes_a_real_png_whose_panels_differ(tmp_path):
    out = tmp_path / "strip.png"
    res = tiny_resources(assembling=True)
    written = write_filmstrip(StillConfig(out, sigmas="5,0.5,0.03", sampler=SamplerConfig(steps=20, final_corrector_steps=4),
                                          panel="240x200", shape=1), resources=res)
    assert written == out
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (200 + LABEL_H, 3 * 240, 3)
    coarse, mid, fine = panels_of(img, 3, 240)
    assert fine.std() > 5, "a blank panel"
    assert np.abs(coarse - fine).mean() > 1.0 and np.abs(mid - fine).mean() > 0.2, "the panels do not change with σ"
    assert img[-LABEL_H:].min() < 100, "no label under the panels"


@pytest.mark.slow
def test_snapshot_and_filmstrip_buttons_of_a_tab_make_images(browser):
    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0)
    try:
        page = browser.new_page()
        page.goto(viewer.url)
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        session = viewer.wait_for_session()
        stills = viewer.stills[session.target.client_id]
        assert stills.take_snapshot()
        snap = np.asarray(Image.open(io.BytesIO(png_bytes(stills.last))).convert("RGB"))
        assert snap.shape[0] > 100 and snap.shape[1] > 100 and snap.std() > 5

        session.sample(config=SamplerConfig(steps=10, final_corrector_steps=3), k=2)
        assert session.wait(60) and session.state == "done"
        stills.gui_sigmas.value = "10,0.05"
        assert stills.make_filmstrip()
        wait_until(lambda: not session.busy, timeout=60)
        assert "sent to your browser" in stills.gui_status.content
        strip = np.asarray(stills.last)
        assert strip.shape == (360 + LABEL_H, 2 * 360, 3)
        a, b = panels_of(strip, 2, 360)
        assert np.abs(a - b).mean() > 1.0
    finally:
        viewer.stop()
