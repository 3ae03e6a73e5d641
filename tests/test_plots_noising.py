"""Plots tied to the timeline, forward noising, the one-file replay and the notebook embed (issue 17, items 4, 5, 9, 10).

Server-level sessions with the tiny fake chairs (no browser) for the behaviour; Debian's chromium for
the one-file replay opened from file:// and for the two screenshots.
"""

from __future__ import annotations

import io
import json
import math
import re
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
import viser
from PIL import Image

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz import noising
from scorepa_viz.app import Session, start_viewer
from scorepa_viz.app.charts import CURSOR_LABEL, phase_spans, timeline_data
from scorepa_viz.app.capture.replay import REPLAY_HTML, export_replay
from scorepa_viz.geometry import pose6_to_pose7, pose7_to_pose6
from scorepa_viz.notebook import show
from scorepa_viz.samplers import SamplerConfig
from scorepa_viz.sde import VESDE
from fixtures import AssemblingModel, small_run, tiny_resources

REPO = Path(__file__).resolve().parents[1]
SMALL = SamplerConfig(steps=8, final_corrector_steps=4)


# -- the math: forward noising and the one-step estimate --------------------------------------------
def test_noising_is_the_sde_perturbation_kernel_draw_for_draw():
    sde = VESDE()
    x0 = torch.randn(3, 5, 6, generator=torch.Generator().manual_seed(1))
    t = torch.tensor([0.05, 0.4, 1.0])
    q_t, z, std = sde.perturb(x0, t, torch.Generator().manual_seed(7))
    z2 = noising.unit_noise(torch.ones(3, 5, dtype=torch.bool), torch.Generator().manual_seed(7))
    torch.testing.assert_close(z2, z)
    torch.testing.assert_close(noising.noise_poses(x0, sde.marginal_std(t), z2), q_t)


def test_the_estimate_of_the_exact_gaussian_score_is_the_posterior_mean():
    sde, var = VESDE(), 0.3
    m = torch.randn(2, 4, 6, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    valid = torch.ones(2, 4, dtype=torch.bool)
    z = noising.unit_noise(valid, torch.Generator().manual_seed(3), torch.float64)
    for sigma in (0.05, 0.7, 5.0):
        r = noising.one_step(lambda x, t: (m - x) / (var + sde.marginal_std(t)[:, None, None] ** 2), sde, m, valid,
                             sigma, z)
        torch.testing.assert_close(r.sigma, torch.full((2,), sigma, dtype=torch.float64))
        torch.testing.assert_close(sde.marginal_std(r.t.double()), r.sigma)  # t is the time of that σ
        expected = (var * r.x_t + sigma**2 * m) / (var + sigma**2)  # E[x_0 | x_t] for x_0 ~ N(m, var)
        torch.testing.assert_close(r.x0_hat, expected)


def test_the_training_loss_is_zero_exactly_when_the_estimate_is_the_truth_and_padding_stays_put():
    sde = VESDE()
    x0 = torch.randn(1, 4, 6, generator=torch.Generator().manual_seed(4))
    valid = torch.tensor([[True, True, True, False]])
    x0[0, 3] = 0
    z = noising.unit_noise(valid, torch.Generator().manual_seed(5))
    assert torch.all(z[0, 3] == 0)
    oracle = noising.one_step(lambda x, t: -z / sde.marginal_std(t)[:, None, None], sde, x0, valid, 0.8, z)
    torch.testing.assert_close(oracle.x0_hat, x0)
    assert float(oracle.loss[0]) < 1e-9
    wrong = noising.one_step(lambda x, t: torch.zeros_like(x), sde, x0, valid, 0.8, z)
    torch.testing.assert_close(wrong.loss, (z**2).sum(dim=(1, 2)))  # ||0 + z||^2
    assert torch.all(wrong.x_t[0, 3] == 0)


def test_noising_refuses_a_sigma_outside_the_sde_and_mismatched_shapes():
    sde, valid = VESDE(), torch.ones(1, 2, dtype=torch.bool)
    x0 = torch.zeros(1, 2, 6)
    for bad in (0.0, -1.0, sde.prior_std() * 1.1):
        with pytest.raises(ValueError):
            noising.one_step(lambda x, t: x, sde, x0, valid, bad, x0)
    with pytest.raises(ValueError):
        noising.noise_poses(x0, 1.0, torch.zeros(1, 3, 6))


# -- the chart layout: bands and cursor ---------------------------------------------------------------
def test_phase_bands_follow_the_sampler_stages_and_the_one_update_stage_stays_visible():
    phases = ["prior"] + ["corrector", "predictor"] * 10 + ["final-corrector"] * 8 + ["final-predictor"]
    spans = phase_spans(phases)
    assert [s for s, _, _ in spans] == ["PC steps", "final correctors", "final predictor"]
    (_, a0, b0), (_, a1, b1), (_, a2, b2) = spans
    assert (a0, b0) == (0, 21) and (a1, b1) == (21, 29) and b2 == 29  # shared edges; the prior joins PC
    assert b2 - a2 >= 1.0
    assert [s for s, _, _ in phase_spans(["prior"] + ["ode"] * 5)] == ["ODE steps"]


def test_the_cursor_column_rises_only_at_the_cursor_and_bands_only_over_their_span():
    x = np.arange(11, dtype=np.float64)
    y = np.exp(-x / 3)
    spans = [("PC steps", 0.0, 6.0), ("final correctors", 6.0, 10.0)]
    xs, (ys,), bands, cur = timeline_data(x, [y], spans, 4.0, 1e-3, 2.0, upto=7.0)
    assert np.all(np.diff(xs) >= 0)
    np.testing.assert_allclose(xs[cur == 2.0], [4.0])
    assert np.all(cur[cur != 2.0] < 1e-3)
    for (_, a, b), col in zip(spans, bands):
        assert xs[col == 2.0].min() == a and xs[col == 2.0].max() == b
        assert np.all((xs[col < 1e-3] <= a) | (xs[col < 1e-3] >= b))
    kept = ys >= 1e-3
    assert xs[kept].max() == 7.0 and np.all(ys[xs > 7.0] < 1e-3)  # below the range (not drawn) after `upto`
    np.testing.assert_allclose(ys[kept], np.exp(-xs[kept] / 3))  # on the lines a log chart draws


# -- a run in a server-level session ------------------------------------------------------------------
@pytest.fixture(scope="module")
def run():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources(assembling=True))
    session.panels.gui_autoplay.value = False
    small_run(session, steps=8, final=4)
    session.sample()
    assert session.wait(60) and session.state == "done"
    yield session
    session.close()
    server.stop()


def cursor_x(handle: viser.GuiUplotHandle) -> float:
    col = [s["label"] for s in handle.series].index(CURSOR_LABEL)
    data = handle.data
    return float(data[0][int(np.argmax(data[col]))])


def test_the_plot_cursor_follows_scrubbing_in_both_charts(run):
    p = run.panels
    for f in (3, 11, 0):
        p.gui_timeline.value = f  # a scrub, as the browser sends it
        assert run.frame == f
        assert cursor_x(p.gui_sigma_plot) == f and cursor_x(p.gui_scd_plot) == f
    labels = [s["label"] for s in p.gui_sigma_plot.series]
    assert {"PC steps", "final correctors", "final predictor"} <= set(labels)


def test_before_the_end_the_scd_curve_stops_at_the_cursor_and_at_the_end_it_is_whole(run):
    p = run.panels
    run.show_frame(6)
    lo = p.gui_scd_plot.scales["y"]["range"][0]
    x, scd = p.gui_scd_plot.data[0], p.gui_scd_plot.data[1]
    assert np.all(scd[x > 6] < lo) and np.all(scd[x < 6] >= lo)  # below the y-range is not drawn
    assert "so far" in p.gui_scd_plot.title
    run.show_frame(run.frames - 1)
    assert np.all(p.gui_scd_plot.data[1] >= lo) and "so far" not in p.gui_scd_plot.title
    assert "QDS" in p.gui_metrics.content


@pytest.mark.slow
def test_the_plot_cursor_follows_playback(run):
    run.panels.gui_speed.value = 1.0
    run.panels.gui_loop.value = False
    run.show_frame(0)
    seen = set()
    run.toggle_play()
    deadline = time.monotonic() + 20
    while run.playing and time.monotonic() < deadline:
        seen.add(cursor_x(run.panels.gui_sigma_plot))
        time.sleep(0.02)
    assert len(seen) >= 4 and max(seen) == run.frames - 1


def test_jump_buttons_scrub_to_the_first_update_of_a_band(run):
    rec = run.recordings[0]
    for stage, phase in (("final correctors", "final-corrector"), ("final predictor", "final-predictor"),
                         ("PC steps", "corrector")):
        run.charts.jump(stage)
        first = rec.phase.index(phase)
        assert run.frame == (1 if stage == "PC steps" else first)  # frame 0 is the prior draw
    assert run.charts.gui_jump.visible and "final correctors" in run.charts.gui_jump.options


def test_forward_noising_draws_the_noised_truth_and_the_network_estimate_beside_it(run):
    fn = run.noising
    fn.gui_log_sigma.value = math.log10(0.5)
    run.stage.frame_camera(force=True)
    samples_view = np.array(run.target.initial_camera.position)
    fn.gui_show.value = True
    assert len(fn.nodes) == 2
    assert not np.allclose(run.target.initial_camera.position, samples_view)  # aimed at the noising row
    r = fn.result
    gt6 = pose7_to_pose6(torch.from_numpy(run.shape.gt_pose7))[None]
    sigma = float(r.sigma[0])
    assert abs(sigma - 0.5) < 1e-3
    torch.testing.assert_close(r.x_t - sigma * r.z, gt6, atol=1e-5, rtol=0)  # x_t = x_0 + σ z
    var = AssemblingModel.VAR  # the stand-in's exact score: the estimate is the posterior mean
    torch.testing.assert_close(r.x0_hat, (var * r.x_t + sigma**2 * gt6) / (var + sigma**2), atol=1e-5, rtol=0)
    noised_pose = pose6_to_pose7(r.x_t[0]).numpy()
    for part, pose in zip(fn.nodes[0].parts, noised_pose):
        np.testing.assert_allclose(part.position, pose[:3], atol=1e-5)
    estimate_pose = pose6_to_pose7(r.x0_hat[0]).numpy()
    np.testing.assert_allclose(fn.nodes[1].parts[0].position, estimate_pose[0, :3], atol=1e-5)
    assert "Training loss" in fn.gui_readout.content

    z = r.z.clone()
    fn.gui_log_sigma.value = math.log10(2.0)  # σ slides along the same noise
    torch.testing.assert_close(fn.result.z, z)
    assert abs(float(fn.result.sigma[0]) - 2.0) < 1e-2
    fn.new_noise()
    assert not torch.equal(fn.result.z, z)
    fn.gui_show.value = False
    assert fn.nodes == []
    np.testing.assert_allclose(run.target.initial_camera.position, samples_view, atol=1e-6)  # the framing is back


def test_export_replay_writes_one_self_contained_html_file(run, tmp_path):
    folder = export_replay(run, tmp_path / "replay", every=4, fps=10)
    page = (folder / REPLAY_HTML).read_text(encoding="utf-8")
    assert "__VISER_EMBED_DATA__" in page and len(page) > 100_000
    assert not re.search(r"<script[^>]*\ssrc=", page), "the page loads a script from outside itself"
    assert not re.search(r"""(src|href)=["']https?://""", page), "the page needs the network"
    assert REPLAY_HTML in (folder / "README.txt").read_text()


def test_the_replay_opens_on_the_whole_layout_not_the_tabs_panel_shifted_view(run):
    from types import SimpleNamespace

    from scorepa_viz.app.capture.replay import REPLAY_ASPECT, _copy_view
    from scorepa_viz.app.scene.nodes import project

    server = SimpleNamespace(initial_camera=SimpleNamespace())
    _copy_view(run, run, server)
    cam = server.initial_camera
    ndc = project(run.stage.layout().corners(), np.asarray(cam.position), np.asarray(cam.look_at), REPLAY_ASPECT,
                  cam.fov)
    assert (np.abs(ndc) <= 1.0).all(), ndc  # the truth, B-Global and every sample, labels included, in view
    assert np.abs(ndc[:, 0]).max() > 0.8  # and fitted to it, not from far away


# -- the notebook ---------------------------------------------------------------------------------------
def test_notebook_show_serves_a_live_viewer_and_embeds_it_by_url():
    live = show(shape=1, samples=2, sampler=SMALL, autostart=False, resources=tiny_resources())
    try:
        html = live._repr_html_()
        assert re.search(r'<iframe src="http://127\.0\.0\.1:\d+/\?[^"]*shape=1', html)
        assert "samples=2" in live.url and "seed=0" in live.url
        with urllib.request.urlopen(live.url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
    finally:
        live.stop()


def test_notebook_show_replay_embeds_the_single_file_player(tmp_path):
    replay = show(shape=0, samples=2, sampler=SMALL, mode="replay", every=4, resources=tiny_resources(assembling=True))
    assert replay.frames >= 3 and "__VISER_EMBED_DATA__" in replay.html
    assert replay._repr_html_().startswith("<iframe srcdoc=")
    assert replay.save(tmp_path / "r.html").read_text(encoding="utf-8") == replay.html
    with pytest.raises(ValueError):
        show(mode="movie", resources=tiny_resources())


def test_the_example_notebook_is_small_valid_nbformat_without_outputs():
    nb = json.loads((REPO / "examples" / "notebook.ipynb").read_text(encoding="utf-8"))
    assert nb["nbformat"] == 4 and nb["nbformat_minor"] >= 5
    assert all({"cell_type", "metadata", "source", "id"} <= set(c) for c in nb["cells"])
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] and c["execution_count"] is None for c in code)
    assert any("from scorepa_viz import SamplerConfig, show" in "".join(c["source"]) for c in code)
    assert (REPO / "examples" / "notebook.ipynb").stat().st_size < 10_000


# -- in chromium -----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_one_file_replay_plays_from_file_url_with_no_network(run, browser, tmp_path):
    folder = export_replay(run, tmp_path / "replay", every=4, fps=10)
    page = browser.new_page()
    fetched = []
    page.route(re.compile(r"^https?://"), lambda route: (fetched.append(route.request.url), route.abort()))
    try:
        page.goto((folder / REPLAY_HTML).as_uri())
        page.locator("canvas").first.wait_for(timeout=TIMEOUT_MS)
        deadline, coloured = time.monotonic() + 30, 0.0
        while coloured <= 0.01 and time.monotonic() < deadline:  # viser fades the scene in after loading
            time.sleep(0.5)
            png = page.screenshot(path=str(tmp_path / "one_file_replay.png"))
            shot = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.float32)[: int(0.85 * 800)]
            coloured = (shot.max(-1) - shot.min(-1) > 60).mean()  # the parts are saturated; page and grid are grey
        assert coloured > 0.01, f"the replay shows a blank scene ({tmp_path / 'one_file_replay.png'})"
        assert fetched == [], f"the one-file replay fetched {fetched}"
    finally:
        page.close()


@pytest.mark.slow
def test_plot_cursor_and_forward_noising_in_the_browser(browser, tmp_path):
    """The charts with their cursor and bands, and the forward-noising row, as a user sees them.

    docs/screenshots/plot_cursor.png and forward_noising.png are the same views of the trained chair model."""
    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0)
    page = browser.new_page()
    page.set_viewport_size({"width": 1400, "height": 900})
    try:
        page.goto(viewer.url)
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        session = viewer.wait_for_session()
        session.panels.gui_autoplay.value = False
        session.sample(config=SamplerConfig(steps=30, final_corrector_steps=12), k=3)
        assert session.wait(60) and session.state == "done"
        session.show_frame(40)
        page.get_by_text("update 40 of", exact=False).first.wait_for(timeout=TIMEOUT_MS)
        page.get_by_text("σ(t) vs update", exact=False).first.scroll_into_view_if_needed()
        wait_until(lambda: page.locator(".uplot canvas").count() >= 2, timeout=30)
        time.sleep(1.0)
        page.screenshot(path=str(tmp_path / "plot_cursor.png"))
        assert page.get_by_role("button", name="final correctors").count() >= 1

        page.get_by_text("Forward noising", exact=True).first.click()  # the folder starts collapsed
        page.get_by_text("Noise the ground truth").first.click()  # the checkbox, as a user ticks it
        wait_until(lambda: session.noising.gui_show.value and len(session.noising.nodes) == 2)
        session.noising.gui_log_sigma.value = math.log10(0.3)
        page.get_by_text("Training loss", exact=False).first.wait_for(timeout=TIMEOUT_MS)
        time.sleep(1.5)
        png = page.screenshot(path=str(tmp_path / "forward_noising.png"))
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.float32)
        assert img.std() > 10
    finally:
        page.close()
        viewer.stop()
