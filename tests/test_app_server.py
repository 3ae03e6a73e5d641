"""The viewer through viser's Python API (no browser): controls, sampling, stopping, knobs, recording.

A session is attached to the server itself (a client session behaves the same, scoped to one tab);
clicking a button from Python (`button.value = True`) runs its callbacks, as a browser click would.
Tiny model and hand-made four-part chairs, so every test takes well under a second or two.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
import torch
import viser

from scorepa_viz.app import Resources, Session, run_viewer, start_viewer
from scorepa_viz.app.server import ViewConfig
from scorepa_viz.configs import Source
from scorepa_viz.palette import part_colors
from scorepa_viz.samplers import SamplerConfig

from fixtures import click, make_records, small_run, tiny_model, tiny_resources


def sampling_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("scorepa-sample-") and t.is_alive()]


@pytest.fixture
def session(server):
    s = Session(server, tiny_resources())
    s.panels.gui_autoplay.value = False  # tests drive the timeline themselves (autoplay has its own tests)
    yield s
    s.close()


# -- controls ---------------------------------------------------------------------------------------
def test_controls_exist_with_the_paper_defaults(session):
    p = session.panels
    assert p.gui_sample.label == "Sample"
    for handle in (p.gui_shape, p.gui_random, p.gui_reference, p.gui_sampler, p.gui_steps, p.gui_corrector_steps,
                   p.gui_final_corrector_steps, p.gui_decay, p.gui_snr, p.gui_k, p.gui_seed, p.gui_speed, p.gui_stop,
                   p.gui_regenerate, p.gui_timeline, p.gui_play, p.gui_loop, p.gui_compare, p.gui_traces, p.gui_arrows):
        assert handle is not None
    assert set(p.gui_sampler.options) == {"fpc", "pc", "fpc-nodecay", "ode"}
    paper = SamplerConfig()
    assert p.sampler_config() == SamplerConfig.for_category("chair")
    assert (p.gui_steps.value, p.gui_corrector_steps.value, p.gui_final_corrector_steps.value, p.gui_decay.value) == (
        paper.steps, paper.corrector_steps, paper.final_corrector_steps, paper.decay)


def test_untrained_label_is_shown_in_the_header(server):
    s = Session(server, Resources("chair", make_records(1), tiny_model(), "⚠ **UNTRAINED model**"))
    try:
        assert "UNTRAINED" in s.panels.gui_header.content
    finally:
        s.close()


# -- sampling ---------------------------------------------------------------------------------------
def test_sample_runs_to_completion_and_moves_the_parts(session):
    small_run(session)
    click(session.panels.gui_sample)
    assert session.wait(30) and session.state == "done"
    part = session.stage.lanes[0][0].parts[1]
    end = part.position.copy()
    session.show_frame(0)  # the initial noise x_T
    start = part.position.copy()
    assert np.abs(end - start).max() > 1e-3
    assert "done" in session.panels.gui_status.content


def test_metrics_are_read_out_with_their_names(session):
    small_run(session, k=3)
    click(session.panels.gui_sample)
    assert session.wait(30) and session.state == "done"
    text = session.panels.gui_metrics.content
    for name in ("SCD", "PA", "CA", "QDS", "WQDS", "★"):
        assert name in text
    scores = session.scores[0]
    assert scores.scd.shape == (3,) and scores.best == int(np.argmin(scores.scd))
    assert "★ best" in session.stage.lanes[0][scores.best].label.text
    assert session.panels.gui_scd_plot is not None and session.panels.gui_sigma_plot is not None


def test_knobs_reach_the_sampler(session):
    p = session.panels
    small_run(session, steps=7, final=3)
    click(p.gui_sample)
    assert session.wait(30)
    assert session.recordings[0].n_updates == SamplerConfig(steps=7, final_corrector_steps=3).num_updates()
    p.gui_sampler.value, p.gui_corrector_steps.value = "pc", 2
    click(p.gui_sample)
    assert session.wait(30)
    rec = session.recordings[0]
    assert rec.config.sampler == "pc" and rec.n_updates == SamplerConfig("pc", steps=7, corrector_steps=2).num_updates()


def test_every_update_is_recorded_even_when_frames_are_dropped(server):
    s = Session(server, tiny_resources(max_fps=2.0))
    try:
        small_run(s, steps=40, final=10)
        click(s.panels.gui_sample)
        assert s.wait(30)
        rec = s.recordings[0]
        assert rec.complete and rec.n_updates == SamplerConfig(steps=40, final_corrector_steps=10).num_updates()
        assert s.stats["frames_sent"] < rec.n_updates  # throttled to the socket, not to the recording
    finally:
        s.close()


def test_stop_cancels_within_a_fraction_of_a_second(session):
    p = session.panels
    p.gui_steps.value = 2000
    click(p.gui_sample)
    time.sleep(0.2)
    assert session.sampling
    t0 = time.perf_counter()
    click(p.gui_stop)
    assert time.perf_counter() - t0 < 0.5
    assert not session.sampling and not sampling_threads()
    assert session.state == "stopped" and not session.recordings[0].complete


def test_changing_a_knob_mid_run_restarts_with_one_sampling_thread(session):
    p = session.panels
    p.gui_steps.value = 2000
    click(p.gui_sample)
    time.sleep(0.1)
    p.gui_steps.value = 1500  # mid-run: cancel + join, then restart with the new N
    assert len(sampling_threads()) == 1
    time.sleep(0.1)
    session.stop()
    assert session.recordings[0].config.steps == 1500
    assert not sampling_threads()


def test_the_same_seed_reproduces_a_run_and_regenerate_changes_it(session):
    small_run(session)
    session.panels.gui_seed.value = 5
    click(session.panels.gui_sample)
    session.wait(30)
    first = session.recordings[0].x_mean[-1].clone()
    click(session.panels.gui_sample)
    session.wait(30)
    assert torch.equal(session.recordings[0].x_mean[-1], first)
    click(session.panels.gui_regenerate)
    session.wait(30)
    assert session.panels.gui_seed.value != 5
    assert not torch.equal(session.recordings[0].x_mean[-1], first)


def test_compare_runs_pc_and_fpc_from_the_same_noise(session):
    p = session.panels
    small_run(session, steps=6, final=2)
    p.gui_compare.value = True
    click(p.gui_sample)
    assert session.wait(30) and session.state == "done"
    pc, fpc = session.recordings
    assert (pc.config.sampler, fpc.config.sampler) == ("pc", "fpc")
    assert torch.equal(pc.x[0], fpc.x[0])
    assert len(session.stage.lanes) == 2 and len(session.scores) == 2


def test_bglobal_answer_is_drawn_beside_the_samples_with_its_metrics(server):
    from scorepa_viz.baselines import BGlobal, BGlobalConfig

    with torch.random.fork_rng():
        torch.manual_seed(0)
        bglobal = BGlobal(BGlobalConfig(feat_len=16, pointnet_channels=(16, 32), encoder_points=32)).eval()
    s = Session(server, tiny_resources(bglobal=bglobal))
    try:
        nodes = s.stage.refs["bglobal"]
        assert "B-Global" in nodes.label.text and "SCD" in nodes.label.text
        assert s.panels.gui_bglobal.visible
        small_run(s, k=3)
        click(s.panels.gui_sample)
        s.wait(30)
        assert nodes.frame.position[0] > s.stage.lanes[0][-1].frame.position[0]  # right of the last sample
    finally:
        s.close()


# -- timeline and display ---------------------------------------------------------------------------
def test_switching_to_point_clouds_redraws_the_run(session):
    small_run(session)
    click(session.panels.gui_sample)
    session.wait(30)
    session.panels.gui_draw_as.value = "point clouds"
    part = session.stage.lanes[0][0].parts[0]
    assert isinstance(part, viser.PointCloudHandle) and isinstance(session.stage.refs["gt"].parts[0], viser.PointCloudHandle)
    np.testing.assert_allclose(part.position, session.recordings[0].pose7(session.frame)[0, 0, :3], atol=1e-5)


def test_score_arrows_and_traces_follow_the_frame(session):
    small_run(session, steps=30)  # enough steps to reach small σ before the final stage
    session.panels.gui_arrows.value = True
    session.panels.gui_traces.value = True  # off by default
    click(session.panels.gui_sample)
    session.wait(30)
    nodes = session.stage.lanes[0][0]
    session.show_frame(4)  # σ ≈ 1.9: arrows, but no trail yet (the parts still fly across the view)
    assert nodes.arrows.visible and not nodes.trace.visible
    np.testing.assert_allclose(nodes.arrows.points[:, 0], session.recordings[0].pose7(4)[0, :, :3], atol=1e-5)
    phases = session.recordings[0].phase
    last = max(i for i, ph in enumerate(phases) if ph == "predictor")  # σ small, before the final stage: a trail
    session.show_frame(last)
    assert nodes.trace.visible and session.recordings[0].sigma[last] < 0.5
    session.show_frame(session.frames - 1)  # the final stage and the result: no scribble over it
    assert not nodes.trace.visible
    session.show_frame(0)  # the prior draw has no score and no past
    assert not nodes.arrows.visible and not nodes.trace.visible


def test_timeline_scrubbing_shows_the_recorded_frame(session):
    small_run(session)
    click(session.panels.gui_sample)
    session.wait(30)
    session.panels.gui_timeline.value = 3
    pose7 = session.recordings[0].pose7(3)
    part = session.stage.lanes[0][1].parts[2]
    np.testing.assert_allclose(part.position, pose7[1, 2, :3], atol=1e-5)
    np.testing.assert_allclose(np.abs(part.wxyz), np.abs(pose7[1, 2, 3:]), atol=1e-5)
    assert "step" in session.panels.gui_readout.content and "σ(t)" in session.panels.gui_readout.content


def test_play_advances_and_pause_stops(session):
    small_run(session, steps=30, final=5)
    session.panels.gui_speed.value = 1.0  # seconds for the whole run
    click(session.panels.gui_sample)
    session.wait(30)
    session.show_frame(0)
    click(session.panels.gui_play)
    time.sleep(0.3)
    click(session.panels.gui_play)
    assert session.frame > 0 and not session.playing
    assert session.panels.gui_play.label == "Play"


def test_scene_nodes_are_reused_between_runs(session):
    small_run(session)
    click(session.panels.gui_sample)
    session.wait(30)
    nodes = session.stage.lanes[0][0].parts[0]
    click(session.panels.gui_regenerate)
    session.wait(30)
    assert session.stage.lanes[0][0].parts[0] is nodes


def test_a_new_shape_cancels_the_run_and_clears_the_samples(session):
    session.panels.gui_steps.value = 2000
    click(session.panels.gui_sample)
    time.sleep(0.1)
    session.panels.gui_shape.value = 2
    assert not sampling_threads()
    assert session.shape.index == 2 and session.recordings == [] and session.stage.lanes == []


def test_the_preset_sets_the_knobs_and_follows_them_when_a_knob_moves(session):
    p = session.panels
    assert p.gui_preset.value == "default" and set(p.gui_preset.options) == {"default", "quality", "custom"}
    p.gui_preset.value = "quality"
    assert p.sampler_config() == SamplerConfig.for_category("chair", steps=500)
    assert any(title == "Preset: quality" for title, _ in session.notices)
    p.gui_snr.value = 0.3  # a knob moved off the preset: the dropdown says so
    assert p.gui_preset.value == "custom"
    p.gui_preset.value = "custom"  # picking custom leaves the knobs as they are
    assert p.sampler_config().snr == pytest.approx(0.3) and p.sampler_config().steps == 500
    p.gui_snr.value = SamplerConfig.for_category("chair").snr  # back on the quality preset's knobs
    assert p.gui_preset.value == "quality"
    click(p.gui_reset)
    assert p.gui_preset.value == "default" and p.sampler_config() == SamplerConfig.for_category("chair")


def test_out_of_range_typed_numbers_are_clamped_and_notified(session):
    session.panels.gui_steps.value = 100000
    assert session.panels.gui_steps.value == 2000
    session.panels.gui_snr.value = -1.0
    assert session.panels.gui_snr.value == pytest.approx(0.01)
    assert any("N: time steps" in title for title, _ in session.notices)
    assert any("r: Langevin step-size ratio" in title for title, _ in session.notices)


def test_viewer_metrics_wrap_assembly_metrics_on_hand_checked_samples():
    from scorepa_viz.app.trace import Cancelled, ShapeTruth, viewer_metrics
    from scorepa_viz.geometry import pose6_to_pose7, pose7_to_pose6
    from scorepa_viz.metrics import assembly_metrics, qds_wqds

    rec = make_records(1)[0]
    truth = ShapeTruth(torch.from_numpy(rec.part_pcs), torch.from_numpy(rec.part_poses),
                       torch.from_numpy(rec.geo_part_ids).long(), torch.from_numpy(rec.contact_points),
                       torch.ones(4, dtype=torch.bool))
    gt = truth.gt_pose7
    pred = gt[None].repeat(4, 1, 1)
    pred[0, [2, 3]] = gt[[3, 2]]  # perfect, with its two identical legs swapped
    pred[1, 1, :3] += torch.tensor([0.0, 0.0, 3.0])  # the back thrown far away
    pred[2, :, :3] += torch.tensor([0.5, 0.0, 0.0])  # the whole chair shifted: every contact intact
    noise = torch.randn(4, 6, generator=torch.Generator().manual_seed(1)) * torch.tensor([0.05] * 3 + [0.1] * 3)
    pred[3] = pose6_to_pose7(pose7_to_pose6(gt) + noise)
    scd, pa, ca, qds, wqds, failed = viewer_metrics(truth, pred)

    flags = truth.contact_points[..., 0] > 0.5
    n_contacts = int(flags.sum())
    with_back = int(flags[1].sum() + flags[:, 1].sum())
    assert with_back > 0  # (the fixture's only contact is seat-back)
    assert all(x.dtype == np.float64 and x.shape == (4,) for x in (scd, pa, ca))
    assert isinstance(qds, float) and isinstance(wqds, float)
    assert scd[0] == pytest.approx(0.0, abs=1e-9) and pa[0] == 1.0 and ca[0] == 1.0
    assert scd[1] > 1.0 and pa[1] == 0.75 and ca[1] == pytest.approx(1 - with_back / n_contacts)
    assert scd[2] > 0.01 and pa[2] == 0.0 and ca[2] == 1.0
    # The failed contacts, each pair once: none where CA is 1; the thrown back's, with one end 3 up z.
    assert len(failed[0]) == len(failed[2]) == 0
    assert len(failed[1]) == with_back // 2 and failed[1].shape[1:] == (2, 3)
    ends_z = np.sort(failed[1][:, :, 2], axis=1)
    np.testing.assert_allclose(ends_z[:, 1] - ends_z[:, 0], 3.0, atol=0.2)
    # The conversion from AssemblyMetrics, on all samples including the noisy one.
    ref = assembly_metrics(truth.part_pcs, pred, gt, truth.geo_part_ids, truth.contact_points, truth.valid)
    np.testing.assert_allclose(scd, ref.scd.numpy())
    np.testing.assert_allclose(pa, ref.part_correct.sum(-1).numpy() / 4)
    np.testing.assert_allclose(ca, ref.ca.numpy())
    ref_qds, ref_wqds = qds_wqds(ref.scd_between, ref.ca)
    assert (qds, wqds) == pytest.approx((float(ref_qds), float(ref_wqds)))
    # Sample 0 is the ground truth as a cloud, so D_0j = SCD_j; with sample 1 (CA < tau) out of QDS:
    d = ref.scd_between.double().numpy()
    np.testing.assert_allclose(d[0], scd, rtol=1e-6, atol=1e-9)
    good = [0, 2] + ([3] if ca[3] > 0.5 else [])
    assert ca[1] <= 0.5 and qds == pytest.approx(d[np.ix_(good, good)].sum() / 16, rel=1e-6)

    with pytest.raises(Cancelled):
        viewer_metrics(truth, pred, cancelled=lambda: True)
    calls = []

    def cancel_later() -> bool:  # false at first: cancelled part-way, between two chamfers
        calls.append(1)
        return len(calls) > 4

    with pytest.raises(Cancelled):
        viewer_metrics(truth, pred, cancelled=cancel_later)


def test_equivalent_parts_share_a_hue_in_different_shades():
    import colorsys

    colors = part_colors(np.array([0, 1, 2, 2]))
    hue = [colorsys.rgb_to_hls(*(c / 255.0))[0] for c in colors]
    assert abs(hue[2] - hue[3]) < 0.02 and not np.array_equal(colors[2], colors[3])
    assert abs(hue[0] - hue[1]) > 0.1


# -- serving --------------------------------------------------------------------------------------
def test_a_port_in_use_moves_to_the_next_free_port(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        viewer = start_viewer(tiny_resources(), host="127.0.0.1", port=port)
        try:
            assert viewer.server.get_port() != port
            assert f"port {port} is in use" in capsys.readouterr().out
        finally:
            viewer.stop()


def test_a_missing_data_file_is_a_clear_error(tmp_path):
    from scorepa_viz.data.h5format import DatasetError

    with pytest.raises(DatasetError, match="no such dataset file"):
        run_viewer(ViewConfig(Source(data=tmp_path / "nope.h5")), block=False)


def test_a_missing_explicit_checkpoint_is_a_clear_error(tmp_path):
    from scorepa_viz.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="no such checkpoint"):
        run_viewer(ViewConfig(Source(checkpoint=tmp_path / "nope.safetensors")), shapes=make_records(1), block=False)


def test_a_checkpoint_of_another_category_is_a_clear_error(tmp_path):
    from scorepa_viz.checkpoint import CheckpointError, save_checkpoint

    save_checkpoint(tmp_path / "table.safetensors", tiny_model(), {"category": "table"})
    with pytest.raises(CheckpointError, match="trained on 'table'"):
        run_viewer(ViewConfig(Source(checkpoint=tmp_path / "table.safetensors")), shapes=make_records(1), block=False)


def test_a_missing_default_checkpoint_serves_a_labelled_untrained_model(tmp_path, monkeypatch, capsys):
    import scorepa_viz.paths as paths

    monkeypatch.setattr(paths, "default_checkpoint", lambda category, kind="score": tmp_path / f"{category}_{kind}.st")
    viewer = run_viewer(ViewConfig(port=0), shapes=make_records(1), block=False)
    try:
        assert "UNTRAINED" in viewer.res.model_label
        out = capsys.readouterr().out
        assert "UNTRAINED" in out and viewer.url in out
    finally:
        viewer.stop()


# -- a long session without a browser (issue 18) ---------------------------------------------------------
def test_a_browserless_session_keeps_no_growing_replay_buffer():
    # viser keeps a server's messages to replay to a browser that connects later; removals piled up there.
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    buffer = srv._websock_server.get_message_buffer()
    s = Session(srv, tiny_resources())
    try:
        s.panels.gui_autoplay.value = False
        cfg = SamplerConfig(steps=4, final_corrector_steps=2)
        sizes = []
        for run in range(12):
            s.sample(cfg, shape=run % 3, k=2, seed=run)
            assert s.wait(30) and s.state == "done"
            sizes.append(len(buffer.message_from_id))
        # After the first shape cycle nothing accumulates (it grew by 2 messages a run: +16 here).
        assert sizes[-1] - sizes[3] <= 4, sizes
    finally:
        s.close()
        srv.stop()


def test_a_long_session_keeps_only_the_latest_notices(session):
    from scorepa_viz.app.session import NOTICES_KEPT

    for i in range(NOTICES_KEPT + 20):
        session.notify("note", str(i))
    assert len(session.notices) == NOTICES_KEPT and session.notices[-1] == ("note", str(NOTICES_KEPT + 19))


def test_presentation_modes_resize_refit_waits_for_the_drawing_lock(session):
    # The refit runs on viser's thread when a browser window is resized; drawing while a run draws
    # would interleave two frames' scene updates.
    session.present(True)
    done = threading.Event()
    with session.drawing:
        t = threading.Thread(target=lambda: (session.stage._refit(), done.set()))
        t.start()
        assert not done.wait(0.3), "re-fitted while another thread held the drawing lock"
    assert done.wait(10)
    t.join(10)
