"""Teaching aids (issue 17, items 1-3): the denoised estimate, one update split into its terms, and parts
coloured by the PA test or by semantic label; server-level through viser's Python API, plus a browser check
that each aid changes what chromium draws.

    python tests/test_teaching.py --screenshots   # writes docs/screenshots/{ghost,split_update,correctness}.png
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import viser

from browser_util import TIMEOUT_MS, settled_pixels, wait_for_pixels
from scorepa_viz.app import Resources, Session, start_viewer
from scorepa_viz.app.teaching.aids import COLOUR_OPTIONS, MISPLACED_RGB, NO_LABELS, PLACED_RGB, TERM_RGB
from scorepa_viz.app.teaching.terms import label_colors, placed_parts, split_terms, step_frames, tweedie_pose6
from scorepa_viz.geometry import pose6_to_pose7, pose7_to_pose6
from scorepa_viz.metrics import PA_THRESHOLD, correct_parts
from scorepa_viz.samplers import SamplerConfig, initial_state, sample_steps
from scorepa_viz.sde import VESDE
from fixtures import AssemblingModel, make_records, tiny_model, tiny_resources

SMALL = dict(steps=6, corrector_steps=2, final_corrector_steps=3)


# -- the sampler's Step stream -------------------------------------------------------------------------
def gaussian_run(config: SamplerConfig, seed: int = 0):
    """Steps of a run on the analytic Gaussian N(mu, 0.2 I) (exact score), 2 shapes of 3 parts, one padded slot."""
    sde = VESDE()
    mu = torch.linspace(-1.0, 1.0, 6).expand(2, 3, 6)
    valid = torch.tensor([[True, True, True], [True, True, False]])
    calls = []

    def score_fn(x, t):
        s = (mu - x) / (0.2 + sde.marginal_std(t)[:, None, None] ** 2)
        calls.append((x, t, s))
        return s

    gen = torch.Generator().manual_seed(seed)
    x = initial_state(sde, valid, gen)
    return x, list(sample_steps(score_fn, sde, x, valid, config, gen)), calls, valid


@pytest.mark.parametrize("sampler", ["fpc", "pc", "ode"])
def test_each_step_carries_its_score_and_terms_that_add_up_to_the_update_exactly(sampler):
    x_T, steps, calls, valid = gaussian_run(SamplerConfig(sampler=sampler, **SMALL))
    assert len(steps) == len(calls)  # one score per update
    prev = x_T
    for step, (x_in, _, s) in zip(steps, calls):
        assert torch.equal(x_in, prev) and step.score is s  # the score of the state the update started from
        corrector = step.phase in ("corrector", "final-corrector")
        move = step.langevin if corrector else step.drift
        assert (step.drift is None) == corrector and (step.langevin is None) != corrector
        assert torch.equal(step.x_mean, prev + move)  # the same float sums the sampler made
        noise = step.noise if step.noise is not None else torch.zeros_like(prev)
        assert torch.equal(step.x, step.x_mean + noise)
        assert step.noise is None or step.phase not in ("final-predictor", "ode")
        assert not move[1, 2].any() and not noise[1, 2].any()  # padding never moves
        prev = step.x


def test_a_langevin_step_is_eps_times_the_score_with_eps_set_by_r():
    """eps = 2 (r ||z|| / ||s||)^2 per shape ("official" ||z|| = sqrt(6 x real parts)): doubling r quadruples it."""
    eps = {}
    for r in (0.1, 0.2):
        _, steps, _, valid = gaussian_run(SamplerConfig(sampler="pc", snr=r, **SMALL))
        step = steps[0]
        assert step.phase == "corrector"
        for b in range(2):
            s, v = step.score[b][valid[b]], step.langevin[b][valid[b]]
            e = float((v * s).sum() / (s * s).sum())
            torch.testing.assert_close(v, e * s)
            expected = 2 * (r * (6 * int(valid[b].sum())) ** 0.5 / float(s.norm())) ** 2
            assert e == pytest.approx(expected, rel=1e-5)
            eps[r, b] = e
    assert eps[0.2, 0] == pytest.approx(4 * eps[0.1, 0], rel=1e-5)


# -- a session ---------------------------------------------------------------------------------------
def new_server() -> viser.ViserServer:
    return viser.ViserServer(host="127.0.0.1", port=0, verbose=False)


@pytest.fixture
def server():
    """A server of its own for each session: sessions on one server share (and clash on) node names."""
    srv = new_server()
    yield srv
    srv.stop()


def run_session(server, res: Resources, config: SamplerConfig, k: int = 2, seed: int = 0, shape: int = 0) -> Session:
    s = Session(server, res)
    s.panels.gui_autoplay.value = False
    s.sample(config, shape=shape, k=k, seed=seed)
    assert s.wait(60) and s.state == "done"
    return s


@pytest.fixture(scope="module")
def assembled():
    srv = new_server()
    s = run_session(srv, tiny_resources(assembling=True), SamplerConfig(**SMALL))
    yield s
    s.close()
    srv.stop()


def test_the_recording_keeps_the_whole_score_and_the_score_arrows_still_read_its_translation(server):
    res = tiny_resources()
    s = run_session(server, res, SamplerConfig(**SMALL))
    try:
        rec = s.recordings[0]
        cond = s.shape.cond.repeat(2)
        for i in (1, 5, rec.n_frames - 1):
            with torch.inference_mode():
                expected = res.model.score(rec.x[i - 1], torch.full((2,), float(rec.t[i])), cond)
            torch.testing.assert_close(rec.score[i], expected, rtol=1e-5, atol=1e-5)
        assert rec.score[1, ..., 3:].abs().sum() > 0  # rotation included
        assert torch.equal(rec.score_t, rec.score[..., :3])
    finally:
        s.close()


def test_the_ghost_is_x_plus_sigma_squared_score_converted_to_a_pose(assembled):
    s, t = assembled, assembled.teaching
    rec = s.recordings[0]
    t.gui_ghost.value = True  # runs its callback: the frame is redrawn with ghosts
    try:
        for frame in (1, 7, rec.n_frames - 1):
            s.show_frame(frame)
            expected = pose6_to_pose7(rec.x[frame - 1] + float(rec.sigma[frame]) ** 2 * rec.score[frame]).numpy()
            for k, nodes in enumerate(s.stage.lanes[0]):
                ghosts = t._ghosts[id(nodes)][1]
                assert len(ghosts) == s.shape.num_parts and all(g.visible for g in ghosts)
                np.testing.assert_allclose([g.position for g in ghosts], expected[k, :, :3], atol=1e-5)
                q = np.array([g.wxyz for g in ghosts])
                assert np.allclose(q, expected[k, :, 3:], atol=1e-5) or np.allclose(q, -expected[k, :, 3:], atol=1e-5)
        s.show_frame(0)  # the prior draw has no score yet: no ghost
        assert not any(g.visible for g in t._ghosts[id(s.stage.lanes[0][0])][1])
    finally:
        t.gui_ghost.value = False
    assert not any(g.visible for g in t._ghosts[id(s.stage.lanes[0][0])][1])


def test_the_ghost_settles_on_the_truth_long_before_the_sample_does(assembled):
    """With the exact score of a narrow Gaussian at the truth, the first update's estimate is already near it."""
    rec = assembled.recordings[0]
    gt6 = pose7_to_pose6(torch.from_numpy(assembled.shape.gt_pose7))
    ghost_error = (tweedie_pose6(rec, 1)[..., :3] - gt6[..., :3]).norm(dim=-1).max()
    sample_error = (rec.x[1, ..., :3] - gt6[..., :3]).norm(dim=-1).max()
    assert ghost_error < 0.1 * sample_error


def test_split_arrows_chain_the_pc_steps_terms_to_where_the_part_now_is(assembled):
    s, t = assembled, assembled.teaching
    rec = s.recordings[0]
    t.gui_split_part.value = t.gui_split_part.options[2]  # a leg
    t.gui_split.value = True
    try:
        predictor = next(i for i in range(1, rec.n_frames) if rec.phase[i] == "predictor" and rec.step[i] == 1)
        assert step_frames(rec, predictor) == [predictor - 2, predictor - 1, predictor]  # C = 2 correctors first
        terms = split_terms(rec, predictor)
        assert [term.kind for term in terms] == ["langevin", "noise"] * 2 + ["drift", "noise"]
        start = rec.x[predictor - 3]
        torch.testing.assert_close(start + sum(term.vector for term in terms), rec.x[predictor], rtol=0, atol=1e-5)

        s.show_frame(predictor)
        for k, nodes in enumerate(s.stage.lanes[0]):
            arrows = t._split[id(nodes)][1]
            pts = arrows.points  # (6, 2, 3) tail, head
            assert arrows.visible and pts.shape == (6, 2, 3)
            np.testing.assert_allclose(pts[0, 0], start[k, 2, :3], atol=1e-5)
            np.testing.assert_allclose(pts[1:, 0], pts[:-1, 1], atol=1e-5)  # tip to tail
            np.testing.assert_allclose(pts[-1, 1], rec.x[predictor, k, 2, :3], atol=1e-4)
            kinds = ["langevin", "noise"] * 2 + ["drift", "noise"]
            assert [tuple(c) for c in arrows.colors] == [TERM_RGB[kind] for kind in kinds]
        assert "residual" in t.gui_split_readout.content and "ε =" in t.gui_split_readout.content

        last = rec.n_frames - 1  # the final predictor: one noise-free drift
        assert [term.kind for term in split_terms(rec, last)] == ["drift"]
        s.show_frame(last)
        assert t._split[id(s.stage.lanes[0][0])][1].points.shape == (1, 2, 3)
    finally:
        t.gui_split.value = False
    assert not t._split[id(s.stage.lanes[0][0])][1].visible and t.gui_split_readout.content == ""


def test_placed_parts_follow_the_pa_test_swapped_equivalent_legs_still_pass_a_far_part_fails(assembled):
    truth = assembled.shape.truth
    gt = truth.gt_pose7.float()
    poses = gt.expand(3, -1, -1).clone()
    poses[1, [2, 3]] = poses[1, [3, 2]]  # the two equivalent legs swap
    poses[2, 1, 0] += 0.5  # the back moves far away
    ok = placed_parts(truth, poses)
    assert ok[0].all() and ok[1].all()
    assert ok[2].tolist() == [True, False, True, True]
    # Without the matching, the swapped legs would fail: the matching is what saves them.
    assert not correct_parts(truth.part_pcs, poses[1:2], gt, truth.valid, PA_THRESHOLD)[0, 2:].any()


class SharpModel(AssemblingModel):
    """The exact score of a Gaussian so narrow at the truth that most final parts pass the PA test."""

    VAR = 0.004  # stable final predictor for N >= ~100


def test_correctness_colours_match_the_pa_of_the_final_metrics(server):
    records = make_records()
    s = run_session(server, Resources("chair", records, SharpModel(records), "sharp"),
                    SamplerConfig(steps=120, final_corrector_steps=20), k=4)
    t, rec = s.teaching, s.recordings[0]
    t.gui_colour.value = COLOUR_OPTIONS[1]
    try:
        last = rec.n_frames - 1
        s.show_frame(last)
        ok = placed_parts(s.shape.truth, torch.from_numpy(rec.pose7(last)))
        assert ok.any() and not ok.all()  # both colours are on show (this seed)
        np.testing.assert_allclose(ok.sum(-1).numpy() / s.shape.num_parts, s.scores[0].pa)  # the viewer's own PA
        assert np.array_equal(t.placed[0], ok.numpy())
        for k, nodes in enumerate(s.stage.lanes[0]):
            for p, part in enumerate(nodes.parts):
                assert tuple(part.color) == (PLACED_RGB if ok[k, p] else MISPLACED_RGB)
        assert "placed" in t.gui_legend.content and "not placed" in t.gui_legend.content
        s.show_frame(1)  # at the first update nothing is placed yet
        assert not t.placed[0].any()
        assert all(tuple(part.color) == MISPLACED_RGB for part in s.stage.lanes[0][0].parts)
        t.gui_colour.value = COLOUR_OPTIONS[0]
        nodes = s.stage.lanes[0][0]
        assert [tuple(part.color) for part in nodes.parts] == [tuple(int(c) for c in rgb) for rgb in nodes.colors]
    finally:
        s.close()


def test_semantic_colours_follow_the_labels_and_say_so_when_the_data_has_none(assembled):
    s, t = assembled, assembled.teaching
    t.gui_colour.value = COLOUR_OPTIONS[2]
    try:
        colors = [tuple(part.color) for part in s.stage.lanes[0][0].parts]  # seat, back, leg, leg
        assert colors[2] == colors[3] and len({colors[0], colors[1], colors[2]}) == 3
        assert [tuple(part.color) for part in s.stage.refs["gt"].parts] == colors  # the references too
        assert all(label in t.gui_legend.content for label in ("seat", "back", "leg"))
        expected, legend = label_colors(["seat", "back", "leg", "leg"])
        assert colors == [tuple(c) for c in expected] and list(legend) == ["seat", "back", "leg"]
    finally:
        t.gui_colour.value = COLOUR_OPTIONS[0]

    records = [replace(r, labels=None) for r in make_records()]
    other = new_server()
    plain = Session(other, Resources("chair", records, tiny_model(), "tiny test model"))
    try:
        plain.teaching.gui_colour.value = COLOUR_OPTIONS[2]
        assert NO_LABELS in plain.teaching.gui_legend.content
        gt = plain.stage.refs["gt"]
        assert [tuple(p.color) for p in gt.parts] == [tuple(int(c) for c in rgb) for rgb in gt.colors]
    finally:
        plain.close()
        other.stop()


# -- in chromium ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_each_aid_changes_what_the_browser_draws(browser):
    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0)
    page = browser.new_page()
    try:
        page.goto(f"{viewer.url}/?fixedDpr=1")  # viser's client would lower its resolution when rendering is slow
        page.get_by_role("button", name="Sample").wait_for(timeout=TIMEOUT_MS)
        s = viewer.wait_for_session()
        s.sample(SamplerConfig(**SMALL), k=2, compare=False)
        assert s.wait(60) and s.state == "done"
        s.stop()  # no playback under the screenshots
        # A late predictor update: the parts are near their places (in view, not faded), and the
        # update still moves them; its arrows are scaled to about one unit.
        rec = s.recordings[0]
        frame = max(f for f in range(1, rec.n_frames) if rec.phase[f] == "predictor" and rec.sigma[f] > 0.05)
        t = s.teaching
        longest = max(float(term.vector[:, t.split_part(), :3].norm(dim=-1).max()) for term in split_terms(rec, frame))
        t.gui_split_scale.value = float(np.clip(1.0 / longest, 0.1, 20.0))
        s.show_frame(frame)
        page.get_by_text(f"update {frame} of", exact=False).first.wait_for(timeout=TIMEOUT_MS)
        base = settled_pixels(page)
        for handle, on, off, word in ((t.gui_ghost, True, False, None), (t.gui_split, True, False, "residual"),
                                      (t.gui_colour, COLOUR_OPTIONS[1], COLOUR_OPTIONS[0], "not placed")):
            handle.value = on
            if word:
                page.get_by_text(word, exact=False).first.wait_for(timeout=TIMEOUT_MS)
            wait_for_pixels(page, base)  # fails when the aid draws nothing within 30 s
            handle.value = off
            wait_for_pixels(page, base, changed=False)  # the aid is gone before the next one is judged
    finally:
        page.close()
        viewer.stop()


# -- screenshots for the docs ----------------------------------------------------------------------------
def _screenshots(out: Path, category: str = "chair", shape: int = 12, seed: int = 3) -> None:
    """ghost.png, split_update.png, correctness.png of the shipped checkpoint's run, in headless chromium."""
    import tempfile

    from playwright.sync_api import sync_playwright

    from browser_util import launch
    from scorepa_viz.app import load_resources
    from scorepa_viz.configs import Source

    res = load_resources(Source(category=category), samples=4)
    viewer = start_viewer(res, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
            ctx = launch(pw, Path(profile), (1600, 900))
            page = ctx.new_page()
            page.goto(f"{viewer.url}/?fixedDpr=1")
            page.get_by_role("button", name="Sample").wait_for(timeout=120_000)
            s = viewer.wait_for_session()
            s.panels.gui_autoplay.value = False
            s.panels.gui_reference.value = "ground truth"
            s.sample(SamplerConfig.for_category(category), shape=shape, k=4, seed=seed, compare=False)
            assert s.wait(600) and s.state == "done"
            rec, t = s.recordings[0], s.teaching

            def close_notices() -> None:  # chromium's "Software WebGL" notice can come at any time
                for note in page.locator(".mantine-Notification-closeButton").all():
                    try:
                        note.click(timeout=2000)
                    except Exception:  # it closed itself meanwhile
                        pass

            def shot(frame: int, name: str, text: str) -> None:
                s.show_frame(frame)
                page.get_by_text(f"update {frame} of", exact=False).first.wait_for(timeout=60_000)
                page.get_by_text(text, exact=False).first.scroll_into_view_if_needed()
                time.sleep(1.5)
                close_notices()
                time.sleep(0.5)
                page.screenshot(path=str(out / name))
                print(f"{name}: update {frame}, σ(t) = {rec.sigma[frame]:.3g}")

            mid = int(np.argmin(np.abs(np.log(rec.sigma[1:rec.n_frames]) - np.log(0.5)))) + 1
            t.gui_ghost.value = True
            shot(mid, "ghost.png", "Denoised estimate")
            t.gui_ghost.value = False
            predictor = next(i for i in range(mid, rec.n_frames) if rec.phase[i] == "predictor")
            t.gui_split_part.value = t.gui_split_part.options[0]
            t.gui_split_scale.value = 3.0  # a seat moves ~0.1-0.4 per update at this σ: longer arrows read better
            t.gui_split.value = True
            shot(predictor, "split_update.png", "residual")
            t.gui_split.value = False
            t.gui_colour.value = COLOUR_OPTIONS[1]
            shot(rec.n_frames - 1, "correctness.png", "not placed")  # the frame PA is reported at
            ctx.close()
    finally:
        viewer.stop()


if __name__ == "__main__":
    if "--screenshots" in sys.argv:
        target = Path(__file__).resolve().parents[1] / "docs" / "screenshots"
        target.mkdir(parents=True, exist_ok=True)
        _screenshots(target)
