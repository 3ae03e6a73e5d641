"""A run you can watch: playback paced in log σ(t), metrics revealed at the end, and the viewer bugs of issue 16.

Pacing is checked on a real FPC schedule's σ(t); the session behaviour on a server-level session
with the tiny model (see test_app_server.py), so each test takes a second or two.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
import viser

from scorepa_viz.app import Session
from scorepa_viz.app.pacing import FINAL_SHARE, PACES, paced_frames, video_frames
from scorepa_viz.app.capture.captions import Caption, annotate, caption
from scorepa_viz.app.trace import PHASE_LABELS, RunScores, format_scores, narrate_rows, narration, wrapped
from scorepa_viz.samplers import SamplerConfig
from scorepa_viz.sde import VESDE

from fixtures import click, small_run, tiny_resources


def fpc_schedule(steps: int = 250, final: int = 50) -> tuple[np.ndarray, list[str]]:
    """σ(t) and phase of each recorded frame of a default FPC run (frame 0 the prior), as the sampler yields them."""
    cfg = SamplerConfig(steps=steps, final_corrector_steps=final)
    t = np.linspace(cfg.t0, cfg.eps, steps)
    sigma_k = VESDE().marginal_std(torch.tensor(t, dtype=torch.float64)).numpy()
    sigma, phase = [sigma_k[0]], ["prior"]
    for k in range(steps - 1):
        sigma += [sigma_k[k], sigma_k[k + 1]]
        phase += ["corrector", "predictor"]
    sigma += [sigma_k[-1]] * (final + 1)
    phase += ["final-corrector"] * final + ["final-predictor"]
    assert len(sigma) == cfg.num_updates() + 1
    return np.asarray(sigma), phase


@pytest.fixture
def session(server):
    s = Session(server, tiny_resources())
    yield s
    s.close()


def run_to_end(session: Session, **kw) -> None:
    small_run(session, **kw)
    click(session.panels.gui_sample)
    assert session.wait(30) and session.state == "done"


# -- pacing ----------------------------------------------------------------------------------------
def test_log_sigma_pace_spends_the_playback_where_the_shape_forms():
    sigma, phase = fpc_schedule()
    f = np.linspace(0, 1, 1001)
    by_updates = paced_frames(sigma, phase, f, "updates")
    by_log = paced_frames(sigma, phase, f, PACES[0])
    # Linear in updates, ~80 % of the time is spent at σ > 0.5; evenly in log σ, well under 60 %.
    assert (sigma[by_updates] > 0.5).mean() > 0.75
    assert (sigma[by_log] > 0.5).mean() < 0.6
    # Equal time per decade of σ before the final stage: as long for 10 > σ >= 1 as for 1 > σ >= 0.1.
    main = np.array([p not in ("final-corrector", "final-predictor") for p in phase])[by_log]
    shown = sigma[by_log][main]
    upper, lower = ((shown >= 1) & (shown < 10)).mean(), ((shown >= 0.1) & (shown < 1)).mean()
    assert upper > 0.3 and lower == pytest.approx(upper, abs=0.03)


def test_the_final_correctors_get_a_short_fixed_share_and_the_ends_are_the_run_ends():
    sigma, phase = fpc_schedule()
    f = np.linspace(0, 1, 2001)
    frames = paced_frames(sigma, phase, f)
    final = np.array([phase[i] in ("final-corrector", "final-predictor") for i in frames])
    assert final.mean() == pytest.approx(FINAL_SHARE, abs=0.01)
    assert frames[0] == 0 and frames[-1] == len(sigma) - 1
    assert np.all(np.diff(frames) >= 0)


def sampler_labelled_schedule(steps: int = 250, final: int = 50, correctors: int = 1) -> tuple[np.ndarray, list[str]]:
    """σ(t) and phase per frame as the sampler labels them: a step's correctors and its predictor all at its σ."""
    cfg = SamplerConfig(steps=steps, final_corrector_steps=final, corrector_steps=correctors)
    t = np.linspace(cfg.t0, cfg.eps, steps)
    sigma_k = VESDE().marginal_std(torch.tensor(t, dtype=torch.float64)).numpy()
    sigma, phase = [sigma_k[0]], ["prior"]
    for s in sigma_k:
        sigma += [s] * (correctors + 1)
        phase += ["corrector"] * correctors + ["predictor"]
    sigma += [sigma_k[-1]] * (final + 1)
    phase += ["final-corrector"] * final + ["final-predictor"]
    return np.asarray(sigma), phase


@pytest.mark.parametrize("pace", PACES)
@pytest.mark.parametrize("correctors", [1, 2])
def test_a_playback_shows_predictor_and_corrector_steps_alike_at_every_pace(pace, correctors):
    sigma, phase = sampler_labelled_schedule(correctors=correctors)
    shown = [phase[i] for i in paced_frames(sigma, phase, np.linspace(0, 1, 300), pace)]  # 10 s at 30 fps
    n_pred, n_corr = shown.count("predictor"), shown.count("corrector")
    assert n_pred > 50 and n_corr > 50, (n_pred, n_corr)
    assert 0.5 < n_corr / (correctors * n_pred) < 2.0, (n_pred, n_corr)  # about as the run has them


def test_video_frames_follow_the_pace_and_refuse_fewer_than_two():
    sigma, phase = fpc_schedule(40, 10)
    frames = video_frames(sigma, phase, 300)
    assert len(frames) == 300 and frames[0] == 0 and frames[-1] == len(sigma) - 1
    with pytest.raises(ValueError):
        video_frames(sigma, phase, 1)
    with pytest.raises(ValueError):
        paced_frames(sigma, phase, np.array([0.5]), "seconds")


# -- playback in the session -----------------------------------------------------------------------
@pytest.mark.slow
def test_a_finished_run_plays_back_by_itself_for_the_chosen_length(session):
    p = session.panels
    assert p.gui_autoplay.value and p.gui_speed.value == 10.0 and "(s)" in p.gui_speed.label
    p.gui_speed.value = 1.0
    p.gui_loop.value = False
    run_to_end(session, steps=30, final=5)
    time.sleep(0.05)
    assert session.playing
    seen = set()
    start = time.perf_counter()
    while session.playing and time.perf_counter() - start < 8:
        seen.add(session.frame)
        time.sleep(0.02)
    took = time.perf_counter() - start
    assert 0.8 < took < 4.0  # 1 s of playback, then the hold on the result
    assert min(seen) < session.frames // 3 and len(seen) > 5  # from the start, through the run
    assert session.frame == session.frames - 1


def test_a_run_that_ends_before_its_sample_call_returns_still_plays_back(session, monkeypatch):
    """The Sample callback holds the session's control lock until it returns; a tiny run can finish
    sooner (seen under load in the browser). Its playback must wait for the lock, not be skipped."""
    worker = session._worker
    start = worker.start

    def start_and_finish(*args, **kw):  # the run ends while `sample` still holds _control
        start(*args, **kw)
        worker.thread.join(timeout=1.0)

    monkeypatch.setattr(worker, "start", start_and_finish)
    session.panels.gui_loop.value = False
    run_to_end(session, steps=5, final=2)
    deadline = time.monotonic() + 5
    while not session.playing and time.monotonic() < deadline:
        time.sleep(0.01)
    assert session.playing  # the default playback lasts 10 s


def hold_the_playback_start(session, monkeypatch) -> tuple:
    """Make the finished run's playback wait, at its start, until the test says go (at most 5 s).
    Returns (in_window, go): the first is set once the run has ended and its player is about to start."""
    import threading

    in_window, go = threading.Event(), threading.Event()
    player = session._player
    start = player.start

    def delayed_start(*args, **kw):
        in_window.set()
        go.wait(timeout=5.0)
        start(*args, **kw)

    monkeypatch.setattr(player, "start", delayed_start)
    return in_window, go


@pytest.mark.slow
def test_a_run_whose_player_starts_late_still_plays_to_the_end(session, monkeypatch):
    """The race of issue 23 driven on purpose: a run that finishes at once, its player held back."""
    in_window, go = hold_the_playback_start(session, monkeypatch)
    p = session.panels
    p.gui_speed.value, p.gui_loop.value = 1.0, False
    small_run(session, steps=5, final=2)
    click(p.gui_sample)
    assert in_window.wait(10) and session.state == "done" and not session.sampling
    time.sleep(0.3)  # the run is long over; the playback has not begun
    go.set()
    deadline = time.monotonic() + 5
    while not session.playing and time.monotonic() < deadline:
        time.sleep(0.01)
    assert session.playing
    deadline = time.monotonic() + 10
    while session.playing and time.monotonic() < deadline:
        time.sleep(0.02)
    assert session.frame == session.frames - 1 and session.revealed


def test_a_knob_changed_between_the_runs_end_and_its_playback_neither_restarts_nor_skips_it(session, monkeypatch):
    """A knob set once the run is over must not sample again (the run has ended), nor cost the playback.
    The first version waited for the control lock in the finished run's thread, so the knob's restart
    queued behind it and then replaced the run."""
    in_window, go = hold_the_playback_start(session, monkeypatch)
    p = session.panels
    p.gui_loop.value = False
    small_run(session, steps=5, final=2)
    click(p.gui_sample)
    assert in_window.wait(10)
    recordings = session.recordings
    threading_timer = __import__("threading").Timer(0.5, go.set)
    threading_timer.start()  # a knob callback that blocked would otherwise wait for the 5 s timeout
    p.gui_corrector_steps.value = 2  # runs its callback in this thread, as a script's change does
    go.set()
    deadline = time.monotonic() + 5
    while not session.playing and time.monotonic() < deadline:
        time.sleep(0.01)
    assert session.playing and session.recordings is recordings and session.state == "done"
    assert session.recordings[0].config.corrector_steps == 1  # the run that plays is the one that finished


def test_final_metrics_show_only_at_the_end_of_the_run(session):
    p = session.panels
    p.gui_autoplay.value = False
    run_to_end(session, k=3)
    best = session.scores[0].best
    assert "★ best" in session.stage.lanes[0][best].label.text and "SCD" in p.gui_metrics.content
    session.show_frame(2)
    assert all("SCD" not in n.label.text for n in session.stage.lanes[0])
    assert "SCD 0" not in p.gui_metrics.content and "|" not in p.gui_metrics.content
    assert not session.stage._best[0].visible  # (the SCD chart may follow the playback: charts.py)
    session.show_frame(session.frames - 1)
    assert "★ best" in session.stage.lanes[0][best].label.text and session.stage._best[0].visible
    assert "QDS" in p.gui_metrics.content and p.gui_scd_plot.visible


def test_switching_draw_as_keeps_the_labels_and_the_best_marker(session):
    session.panels.gui_autoplay.value = False
    run_to_end(session, k=3)
    session.panels.gui_draw_as.value = "point clouds"
    best = session.scores[0].best
    assert "★ best" in session.stage.lanes[0][best].label.text
    assert session.stage._best[0].visible


def test_stop_clears_the_previous_runs_metrics(session):
    p = session.panels
    p.gui_autoplay.value = False
    run_to_end(session, k=2)
    assert "QDS" in p.gui_metrics.content
    p.gui_steps.value = 2000
    click(p.gui_sample)
    time.sleep(0.2)
    click(p.gui_stop)
    assert session.state == "stopped"
    assert "QDS =" not in p.gui_metrics.content and "| sample |" not in p.gui_metrics.content
    assert not p.gui_scd_plot.visible


# -- wording -----------------------------------------------------------------------------------------
def test_labels_name_the_paper_symbols_in_plain_words_and_carry_hints(session):
    p = session.panels
    assert p.gui_steps.label == "N: time steps"
    assert p.gui_snr.label == "r: Langevin step-size ratio (snr)"
    assert p.gui_decay.label == "d: noise-decay power"
    for h in (p.gui_steps, p.gui_corrector_steps, p.gui_final_corrector_steps, p.gui_decay, p.gui_snr, p.gui_k,
              p.gui_sampler):
        assert h.hint, h.label
    assert "PA**: share of parts whose chamfer to the truth is below 0.01" in p.gui_metrics_help.content
    for h in (p.gui_corrector_steps, p.gui_final_corrector_steps, p.gui_decay, p.gui_snr):
        assert isinstance(h, viser.GuiSliderHandle), h.label
        marks = h._marks  # viser keeps a slider's ticks here; a tick without a label draws bare
        assert marks and all(m.label == f"{m.value:g}" for m in marks), h.label
    # N: one slider, even in log N, its ticks labelled with N at their log positions, its label showing N
    n = p.gui_steps
    assert [(m.label, n.n_at(m.value)) for m in n._slider._marks] == [(f"{v}", v) for v in (2, 10, 50, 250, 2000)]
    assert n.value == 250 and n.max == 2000 and n._slider.label == "N: time steps = 250"
    assert n.position(250) / n.position(2000) == pytest.approx(np.log10(125) / 3, abs=1e-3)
    assert p.gui_traces.value is False  # trajectories off by default


def test_every_n_has_a_position_of_its_own_on_the_log_slider_and_reads_back_as_itself(session):
    n = session.panels.gui_steps
    assert all(n.n_at(n.position(v)) == v for v in range(2, 2001))
    assert n.position(1) == 0 and n.position(10 ** 6) == n.position(2000)  # clamped to the track
    n.value = 741
    assert n.value == 741 and n._slider.label == "N: time steps = 741"
    seen = []
    n.on_update(lambda _: seen.append(n.value))
    n._slider.value = n.position(2) + 5  # the track moves within N 2 (a key press at small N): no callback
    n.value = 2
    n._slider.value = n.position(2) + 5
    assert seen == [2] and n.value == 2


def test_compare_readout_does_not_repeat_the_sampler_name():
    assert not any("PC" in label for label in PHASE_LABELS.values())


def test_one_sample_gets_no_best_star_and_no_plural():
    s = RunScores(np.array([0.01]), np.array([1.0]), np.array([1.0]), float("nan"), float("nan"), 0)
    text = format_scores("FPC", s)
    assert "★" not in text and "1 samples" not in text
    assert "Fully assembled" in text


def test_the_read_out_says_how_many_samples_are_fully_assembled():
    s = RunScores(np.array([0.01, 0.02, 0.03, 0.5]), np.array([1.0, 1.0, 1.0, 0.75]), np.ones(4),
                  1e-4, 1e-4, 0)
    assert "3 of 4 samples fully assembled" in format_scores("FPC", s)


def test_a_zero_qds_says_why_on_screen():
    low = RunScores(np.array([0.01, 0.02, 0.03]), np.ones(3), np.array([0.9, 0.2, 0.4]), 0.0, 1e-5, 0)
    assert "only one has it" in format_scores("FPC", low) and "CA above 0.5" in format_scores("FPC", low)
    good = RunScores(np.array([0.01, 0.02, 0.03]), np.ones(3), np.array([0.9, 0.8, 0.4]), 1e-4, 1e-5, 0)
    assert "QDS is 0" not in format_scores("FPC", good)


def test_record_status_no_longer_says_sample_first_after_a_run(session):
    session.panels.gui_autoplay.value = False
    assert session.panels.gui_record_status.content.startswith("Sample first")
    run_to_end(session)
    assert not session.panels.gui_record_status.content.startswith("Sample first")


# -- narration -----------------------------------------------------------------------------------------
def test_the_caption_says_what_each_stage_does_and_holds_still_through_a_step(session):
    session.panels.gui_autoplay.value = False
    run_to_end(session)
    rec = session.recordings[0]
    phases = rec.phase[: rec.n_frames]
    texts = {}
    for f, phase in enumerate(phases):
        texts.setdefault(phase, set()).add(narration(rec, f))
    # corrector and predictor of one step read the same, so a playing caption changes once a step
    c = phases.index("corrector")
    assert narration(rec, c) == narration(rec, c + 1) and phases[c + 1] == "predictor"
    assert narration(rec, c).startswith(f"Step 1 of {rec.config.steps}: the corrector")
    assert "Langevin" in narration(rec, c) and "predictor" in narration(rec, c)
    final = phases.index("final-corrector")
    assert "Final corrections" in narration(rec, final) and "Final prediction" in narration(rec, rec.n_frames - 1)
    assert "noise" in narration(rec, 0) and phases[0] == "prior"
    assert "ε = 2 (r ‖z‖ / ‖S‖)²" in narration(rec, c, equation=True).split("\n")[1]
    # the viewer shows it over the samples, with the equation when asked, and hides it when unticked
    p = session.panels
    session.show_frame(c)
    assert session.stage._caption.text == wrapped(narration(rec, c)) and session.stage._caption.visible
    assert max(len(line) for line in session.stage._caption.text.split("\n")) <= 72  # fits a laptop's view
    p.gui_equation.value = True
    assert session.stage._caption.text == wrapped(narration(rec, c, equation=True))
    p.gui_caption.value = False
    assert not session.stage._caption.visible


def test_pc_beside_fpc_names_the_rows_only_where_they_differ(session):
    session.panels.gui_autoplay.value = False
    session.panels.gui_compare.value = True
    run_to_end(session)
    recs = session.recordings
    assert narrate_rows(recs, 1) == narration(recs[0], 1)  # both in their first step: one text
    last = max(r.n_frames for r in recs) - 1
    both = narrate_rows(recs, last).split("\n")
    assert len(both) == 2 and all(line.startswith(f"{r.name}: ") for line, r in zip(both, recs))


def test_the_video_and_the_replay_caption_carry_the_viewers_narration(session):
    session.panels.gui_autoplay.value = False
    run_to_end(session)
    recs = session.recordings
    for f in (0, 3, recs[0].n_frames - 1):
        assert caption(recs, f, "title").narration == narrate_rows(recs, f)
        assert caption(recs, f, "title", equation=True).narration == narrate_rows(recs, f, equation=True)
    frame = np.full((360, 640, 3), 200, np.uint8)
    plain = annotate(frame, Caption("t", ("a",), 0.5))
    narrated = annotate(frame, caption(recs, 3, "t"))
    assert (plain != narrated).any(axis=-1)[200:340].mean() > 0.05  # the subtitle is drawn along the bottom


def test_presentation_mode_enlarges_the_caption_labels_and_panel_font_and_a_link_carries_it(session):
    from scorepa_viz.app.links import apply_state, current_state, from_query, to_query
    from scorepa_viz.app.scene.labels import LABEL_EM_PX
    from scorepa_viz.app.scene.stage import CAPTION_SCALE, LABEL_SCALE, LABEL_ZOOM_MIN

    session.panels.gui_autoplay.value = False
    run_to_end(session)
    stage = session.stage
    labels = lambda: {n.label.font_screen_scale for n in [*stage.refs.values(), *stage.lanes[0]]}  # noqa: E731
    assert labels() == {LABEL_SCALE[False]} and stage._caption.font_screen_scale == CAPTION_SCALE[False]
    session.panels.gui_present.value = True
    assert labels() == {LABEL_SCALE[True]} and stage._caption.font_screen_scale == CAPTION_SCALE[True]
    assert "--mantine-font-size-sm" in session.panels.gui_present_style.content
    # labels of about 24 px on the result (viser: a 12 px em per unit of scale), with shorter lines
    # (no SCD; PA and CA each on its own)
    assert LABEL_EM_PX * LABEL_SCALE[True] >= 23.5
    session.show_frame(session.frames - 1)
    texts = [n.label.text for n in stage.lanes[0]]
    assert all("SCD" not in t and t.count("\n") >= 2 for t in texts) and any(t.startswith("★ sample") for t in texts)
    assert max(len(line) for t in texts for line in t.splitlines()) <= 12, texts
    assert stage.refs["input"].label.text == "input parts"  # the references' labels shorter too
    # the camera frames the noisy start wider, then follows the parts in as they settle
    cam = session.target.initial_camera
    reach = lambda: float(np.linalg.norm(np.asarray(cam.position) - np.asarray(cam.look_at)))  # noqa: E731
    session.show_frame(1)
    early, early_labels = reach(), labels()
    session.show_frame(session.frames - 1)
    assert early > 1.3 * reach()
    # the labels shrink with the wider view (to LABEL_ZOOM_MIN at most), and are full size on the result
    assert len(early_labels) == 1 and LABEL_ZOOM_MIN * LABEL_SCALE[True] <= early_labels.pop() < LABEL_SCALE[True]
    assert labels() == {LABEL_SCALE[True]}
    assert "present=1" in to_query(current_state(session))
    state, problems = from_query("present=0")
    assert not problems and state.present is False
    apply_state(session, state)
    assert labels() == {LABEL_SCALE[False]} and session.panels.gui_present_style.content == ""
    assert all("SCD" in n.label.text for n in stage.lanes[0])  # the full labels are back
    assert stage.refs["input"].label.text == "input parts (canonical frames)"


def test_the_result_draws_each_samples_failed_contacts_in_red_until_unticked(session):
    session.panels.gui_autoplay.value = False
    run_to_end(session, k=3)
    session.show_frame(session.frames - 1)
    scores, lane = session.scores[0], session.stage.lanes[0]
    assert len(scores.failed_contacts) == 3
    assert any(len(f) for f in scores.failed_contacts)  # the untrained model misconnects something
    for k, nodes in enumerate(lane):
        failed = scores.failed_contacts[k]
        assert (nodes.failed is not None) == (len(failed) > 0)
        assert ("failed contact" in nodes.label.text) == (len(failed) > 0)
        if len(failed):
            np.testing.assert_allclose(nodes.failed.points, failed, atol=1e-6)
    session.panels.gui_failed.value = False
    assert all(n.failed is None and "failed" not in n.label.text for n in lane)
    session.panels.gui_failed.value = True
    session.show_frame(0)  # off the result: no metrics, no segments
    assert all(n.failed is None for n in lane)


@pytest.mark.parametrize("present", [False, True])
def test_the_caption_sits_over_the_results_three_line_labels_at_the_cameras_scale(session, present):
    """The caption's bottom clears the labels' top, in pixels at the framed camera's scale, from the
    first frame to the result (where the labels grow to three lines), and does not move between."""
    from scorepa_viz.app.scene.labels import CAPTION_SCALE, LABEL_EM_PX, LABEL_SCALE, LINE_EM
    p, stage = session.panels, session.stage
    p.gui_autoplay.value, p.gui_failed.value = False, False
    p.gui_present.value = present
    run_to_end(session, k=4)

    def clears_the_labels() -> int:
        rise_px = (stage._caption.position[1] - stage.shape.label_y) * stage._px_per_unit
        lines = max(n.label.text.count("\n") + 1 for n in stage.lanes[0])
        label_px = lines * LINE_EM * LABEL_EM_PX * LABEL_SCALE[present] * stage._label_zoom
        assert rise_px >= label_px + 0.5 * LABEL_EM_PX * CAPTION_SCALE[present], (rise_px, label_px)
        return lines

    heights = []
    for frame in (session.frames // 2, session.frames - 2, session.frames - 1):
        session.show_frame(frame)
        lines = clears_the_labels()
        heights.append(stage._caption.position[1])
    assert lines == 3  # the result's labels: name, then the metrics
    assert heights[1] == pytest.approx(heights[2])  # no jump when the scores come in (the same camera)
    p.gui_failed.value = True  # the failed contacts' line, where a sample has some, lifts the caption
    session.show_frame(session.frames - 1)
    assert clears_the_labels() >= 3
    # the scale is the camera's: pixels per unit at the layout's depth, from the canvas height and fov
    (_, fov, _, height), camera = stage._viewport(), session.target.initial_camera
    depth = np.linalg.norm(np.asarray(camera.position) - np.asarray(camera.look_at))
    assert stage._px_per_unit == pytest.approx(height / (2 * depth * np.tan(fov / 2)), rel=1e-6)
