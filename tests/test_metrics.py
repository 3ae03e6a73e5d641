"""Metrics on a small synthetic chair whose answers are known: seat, four identical legs, back."""

from __future__ import annotations

from dataclasses import dataclass, replace

import math
import pytest
import torch

from scorepa_viz.geometry import apply_pose7, quaternion_to_matrix
from scorepa_viz.metrics import (
    failure_modes,
    AssemblyMetrics,
    MetricsCancelled,
    MetricTotals,
    assembly_metrics,
    chamfer,
    pairwise_shape_chamfer,
    qds_wqds,
)

SEAT, LEGS, BACK = 0, (1, 2, 3, 4), 5
N_POINTS = 64
N_ORDERED_CONTACTS = 10  # seat-leg x 4 and seat-back, each counted in both directions


@dataclass
class Chair:
    part_pcs: torch.Tensor  # (P, N, 3) canonical points
    gt_pose7: torch.Tensor  # (P, 7)
    geo_part_ids: torch.Tensor  # (P,)
    contact_points: torch.Tensor  # (P, P, 4)
    valid: torch.Tensor  # (P,) bool


def _box(gen: torch.Generator, size: tuple[float, float, float]) -> torch.Tensor:
    """N_POINTS uniform points in an origin-centred box of the given extent -> (N, 3)."""
    return (torch.rand(N_POINTS, 3, generator=gen) - 0.5) * torch.tensor(size)


def _random_quaternion(gen: torch.Generator, n: int) -> torch.Tensor:
    q = torch.randn(n, 4, generator=gen)
    return q / q.norm(dim=-1, keepdim=True)


def make_chair(seed: int = 0) -> Chair:
    """A chair whose canonical part frames are randomly rotated away from the world frame."""
    gen = torch.Generator().manual_seed(seed)
    leg = _box(gen, (0.05, 0.4, 0.05))
    part_pcs = torch.stack([_box(gen, (0.5, 0.05, 0.5)), leg, leg, leg, leg, _box(gen, (0.5, 0.5, 0.05))])
    centres = torch.tensor(
        [[0.0, 0.425, 0.0], [0.2, 0.2, 0.2], [-0.2, 0.2, 0.2], [0.2, 0.2, -0.2], [-0.2, 0.2, -0.2], [0.0, 0.7, -0.225]]
    )
    gt_pose7 = torch.cat([centres, _random_quaternion(gen, 6)], -1)
    # World contact points: the top of each leg, and the seat's back edge.
    touching = {(SEAT, leg_i): centres[leg_i] + torch.tensor([0.0, 0.2, 0.0]) for leg_i in LEGS}
    touching[(SEAT, BACK)] = torch.tensor([0.0, 0.45, -0.225])
    rot = quaternion_to_matrix(gt_pose7[:, 3:])
    contact_points = torch.zeros(6, 6, 4)
    for (i, j), world in touching.items():
        for a, b in ((i, j), (j, i)):
            contact_points[a, b, 0] = 1.0
            contact_points[a, b, 1:] = rot[a].T @ (world - gt_pose7[a, :3])  # into part a's frame
    return Chair(part_pcs, gt_pose7, torch.tensor([0, 1, 1, 1, 1, 2]), contact_points, torch.ones(6, dtype=torch.bool))


def score(chair: Chair, pred_pose7: torch.Tensor, **kwargs) -> AssemblyMetrics:
    return assembly_metrics(
        chair.part_pcs, pred_pose7, chair.gt_pose7, chair.geo_part_ids, chair.contact_points, chair.valid, **kwargs
    )


def totals_of(*metrics: AssemblyMetrics) -> dict[str, float]:
    totals = MetricTotals()
    for m in metrics:
        totals.add(m)
    return totals.summary()


def shifted(pose7: torch.Tensor, shift: tuple[float, float, float]) -> torch.Tensor:
    """The whole assembly (P, 7) translated as one: every contact stays intact.

    A pure translation also keeps the equivalent-part matching to the ground truth the identity; a
    large rotation of the whole shape could re-pair the legs and break their contacts after matching.
    """
    return torch.cat([pose7[:, :3] + torch.tensor(shift), pose7[:, 3:]], -1)


def scattered(chair: Chair, seed: int) -> torch.Tensor:
    """Every part thrown somewhere else (P, 7): nothing correct, no contact kept."""
    gen = torch.Generator().manual_seed(seed)
    pose = chair.gt_pose7.clone()
    pose[:, :3] += 3.0 * torch.randn(6, 3, generator=gen)
    return pose


# ---------------------------------------------------------------- chamfer


def test_chamfer_of_two_single_points_is_twice_their_squared_distance():
    a = torch.tensor([[0.0, 0.0, 0.0]])
    b = torch.tensor([[0.3, 0.0, 0.4]])  # distance 0.5
    assert chamfer(a, b).item() == pytest.approx(2 * 0.25, rel=1e-6)


def test_chamfer_stays_exact_far_from_the_origin_in_float32():
    a = torch.tensor([[1000.0, 1000.0, 1000.0], [1000.1, 1000.0, 1000.0]])
    b = a + torch.tensor([0.0, 0.01, 0.0])
    assert chamfer(a, b).item() == pytest.approx(2 * 1e-4, rel=1e-2)


def test_chamfer_matches_brute_force_and_is_symmetric():
    gen = torch.Generator().manual_seed(1)
    a, b = torch.randn(2, 50, 3, generator=gen), torch.randn(2, 37, 3, generator=gen)
    d = ((a[:, :, None].double() - b[:, None].double()) ** 2).sum(-1)
    expected = d.amin(-1).mean(-1) + d.amin(-2).mean(-1)
    torch.testing.assert_close(chamfer(a, b).double(), expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(chamfer(a, b), chamfer(b, a))


def test_chunked_chamfer_equals_unchunked():
    gen = torch.Generator().manual_seed(2)
    a, b = torch.randn(3, 101, 3, generator=gen), torch.randn(3, 64, 3, generator=gen)
    whole = chamfer(a, b, chunk=101, method="dense")
    for chunk in (1, 7, 50):
        torch.testing.assert_close(chamfer(a, b, chunk=chunk, method="dense"), whole)
    torch.testing.assert_close(chamfer(a, b, method="dense"), whole)
    torch.testing.assert_close(chamfer(a, b), whole)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_kdtree_chamfer_equals_dense_with_masks_and_broadcasting(dtype):
    gen = torch.Generator().manual_seed(5)
    a = (torch.randn(4, 1, 90, 3, generator=gen) + 2.0).to(dtype)  # broadcast against b's 3
    b = (torch.randn(3, 70, 3, generator=gen) + 2.0).to(dtype)
    a_mask = torch.rand(4, 1, 90, generator=gen) > 0.3
    b_mask = torch.rand(3, 70, generator=gen) > 0.5
    a_mask[0, 0, :] = False  # an empty cloud gives nan on both paths
    a = torch.where(a_mask[..., None], a, torch.full_like(a, float("nan")))  # garbage in the padding
    kd = chamfer(a, b, a_mask, b_mask, method="kdtree")
    dense = chamfer(a, b, a_mask, b_mask, method="dense")
    assert kd.shape == dense.shape == (4, 3) and kd.dtype == dense.dtype == dtype
    assert kd[0].isnan().all() and dense[0].isnan().all()
    rtol = 1e-10 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(kd[1:], dense[1:], rtol=rtol, atol=0.0)
    torch.testing.assert_close(chamfer(a, b, a_mask, b_mask), kd, equal_nan=True)  # CPU, no grad: "auto" is the KD-tree
    # Unmasked, against the brute force in float64.
    x, y = a[1:, 0].nan_to_num(), b  # (3, 90, 3), (3, 70, 3)
    d = ((x[:, None, :, None].double() - y[None, :, None].double()) ** 2).sum(-1)  # (3, 3, 90, 70)
    expected = d.amin(-1).mean(-1) + d.amin(-2).mean(-1)
    torch.testing.assert_close(chamfer(x[:, None], y[None], method="kdtree").double(), expected,
                               rtol=1e-6 if dtype == torch.float32 else 1e-12, atol=0.0)


def test_chamfer_takes_the_dense_differentiable_path_when_grad_is_needed():
    gen = torch.Generator().manual_seed(6)
    a = torch.randn(2, 30, 3, generator=gen, requires_grad=True)
    b = torch.randn(2, 20, 3, generator=gen)
    d = chamfer(a, b)
    assert d.requires_grad
    d.sum().backward()
    assert a.grad is not None and a.grad.abs().sum() > 0
    with torch.no_grad():
        torch.testing.assert_close(chamfer(a, b), d.detach())
    with pytest.raises(ValueError):
        chamfer(a, b, method="fast")


def test_masked_chamfer_equals_chamfer_of_the_real_points():
    gen = torch.Generator().manual_seed(3)
    a, b = torch.randn(40, 3, generator=gen), torch.randn(30, 3, generator=gen)
    a_mask, b_mask = torch.rand(40, generator=gen) > 0.3, torch.rand(30, generator=gen) > 0.3
    a_garbage = torch.where(a_mask[:, None], a, torch.full_like(a, float("nan")))
    b_garbage = torch.where(b_mask[:, None], b, torch.full_like(b, 1e6))
    torch.testing.assert_close(
        chamfer(a_garbage, b_garbage, a_mask, b_mask, chunk=9), chamfer(a[a_mask], b[b_mask]), rtol=1e-5, atol=1e-6
    )


# ---------------------------------------------------------------- quality of one shape


def test_ground_truth_scores_perfectly():
    chair = make_chair()
    m = score(chair, chair.gt_pose7[None])  # K = 1
    assert m.scd.shape == (1,) and m.scd.dtype == torch.float32
    assert m.scd.item() == pytest.approx(0.0, abs=1e-6)
    assert m.part_correct.all()
    assert (m.n_parts, m.n_contacts) == (6, N_ORDERED_CONTACTS)
    assert m.contact_correct.tolist() == [N_ORDERED_CONTACTS]
    summary = totals_of(m)
    assert summary["pa"] == 100.0 and summary["ca"] == 100.0


def test_swapped_identical_legs_still_score_perfectly():
    chair = make_chair()
    pred = chair.gt_pose7.clone()
    pred[[1, 2]] = pred[[2, 1]]
    pred[[3, 4]] = pred[[4, 3]]
    m = score(chair, pred[None])
    torch.testing.assert_close(m.matched_pose7[0], chair.gt_pose7)
    assert m.part_correct.all()
    assert m.contact_correct.item() == N_ORDERED_CONTACTS
    assert m.scd.item() == pytest.approx(0.0, abs=1e-6)


def test_part_moved_far_away_fails_it_and_its_contacts_only():
    chair = make_chair()
    pred = chair.gt_pose7.clone()
    pred[BACK, :3] += torch.tensor([10.0, 0.0, 0.0])
    m = score(chair, pred[None])
    assert m.part_correct[0].tolist() == [True, True, True, True, True, False]
    assert m.contact_correct.item() == N_ORDERED_CONTACTS - 2  # back-seat, both directions
    assert m.scd.item() > 1.0


def test_padded_parts_with_garbage_poses_change_nothing():
    chair = make_chair()
    gen = torch.Generator().manual_seed(4)
    pred = chair.gt_pose7 + 0.04 * torch.randn(3, 6, 7, generator=gen)  # K = 3, some parts fail
    plain = score(chair, pred)

    pad = 3
    contact_points = torch.zeros(6 + pad, 6 + pad, 4)
    contact_points[:6, :6] = chair.contact_points
    contact_points[6:, :, 0] = 1.0  # padding claims contacts with everything
    contact_points[:, 6:, 0] = 1.0
    padded = Chair(
        part_pcs=torch.cat([chair.part_pcs, 5.0 * torch.randn(pad, N_POINTS, 3, generator=gen)]),
        gt_pose7=torch.cat([chair.gt_pose7, torch.randn(pad, 7, generator=gen)]),
        geo_part_ids=torch.cat([chair.geo_part_ids, torch.ones(pad, dtype=torch.long)]),  # "legs"
        contact_points=contact_points,
        valid=torch.cat([chair.valid, torch.zeros(pad, dtype=torch.bool)]),
    )
    garbage = 100.0 * torch.randn(3, pad, 7, generator=gen)
    garbage[0, 0, 3:] = 0.0  # a zero quaternion: nan rotation
    garbage[:, 1] = padded.gt_pose7[7]  # a padded part "placed correctly" must still not count
    m = score(padded, torch.cat([pred, garbage], 1))

    torch.testing.assert_close(m.scd, plain.scd)
    torch.testing.assert_close(m.scd_between, plain.scd_between)
    assert torch.equal(m.part_correct[:, :6], plain.part_correct) and not m.part_correct[:, 6:].any()
    assert torch.equal(m.contact_correct, plain.contact_correct)
    assert (m.n_parts, m.n_contacts) == (plain.n_parts, plain.n_contacts)
    torch.testing.assert_close(m.matched_pose7[:, :6], plain.matched_pose7)
    got, want = totals_of(m), totals_of(plain)
    got_bins, want_bins = got.pop("by_parts"), want.pop("by_parts")
    assert got == pytest.approx(want, nan_ok=True)
    for name in want_bins:
        assert got_bins[name] == pytest.approx(want_bins[name], nan_ok=True)


def test_assembly_metrics_agree_between_the_kdtree_and_the_dense_path():
    chair = make_chair()
    gen = torch.Generator().manual_seed(7)
    pred = chair.gt_pose7 + 0.03 * torch.randn(4, 6, 7, generator=gen)
    fast = score(chair, pred)
    # Points that require grad send every chamfer down the dense torch path.
    dense = score(replace(chair, part_pcs=chair.part_pcs.clone().requires_grad_()), pred)
    torch.testing.assert_close(fast.scd, dense.scd.detach(), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(fast.scd_between, dense.scd_between.detach(), rtol=1e-5, atol=1e-7)
    assert torch.equal(fast.part_correct, dense.part_correct)
    assert torch.equal(fast.matched_pose7, dense.matched_pose7.detach())
    assert torch.equal(fast.contact_correct, dense.contact_correct)


def test_pairwise_shape_chamfer_matches_the_chamfer_of_each_pair():
    chair = make_chair()
    pred = chair.gt_pose7 + 0.03 * torch.randn(4, 6, 7, generator=torch.Generator().manual_seed(8))
    d = pairwise_shape_chamfer(chair.part_pcs, pred, chair.valid)
    shapes = apply_pose7(pred, chair.part_pcs).flatten(1, 2)
    expected = chamfer(shapes[:, None], shapes[None], method="dense")
    expected.fill_diagonal_(0.0)
    torch.testing.assert_close(d, expected, rtol=1e-5, atol=1e-7)


def test_assembly_metrics_stop_when_cancelled():
    chair = make_chair()
    pred = chair.gt_pose7 + 0.03 * torch.randn(3, 6, 7, generator=torch.Generator().manual_seed(9))
    with pytest.raises(MetricsCancelled):
        score(chair, pred, cancelled=lambda: True)
    calls = []

    def after_a_few() -> bool:  # cancelled inside the between-sample chamfers
        calls.append(1)
        return len(calls) > 4

    with pytest.raises(MetricsCancelled):
        score(chair, pred, cancelled=after_a_few)
    assert len(calls) == 5
    plain = score(chair, pred)
    torch.testing.assert_close(score(chair, pred, cancelled=lambda: False).scd_between, plain.scd_between)


# ---------------------------------------------------------------- minimum matching and totals


def test_minimum_matching_picks_the_best_of_k_samples():
    chair = make_chair()
    m = score(chair, torch.stack([scattered(chair, seed=5), chair.gt_pose7]))
    assert m.part_correct[0].sum() < m.n_parts and m.contact_correct[0] < m.n_contacts  # sample 0 is bad
    summary = totals_of(m)
    assert summary["scd"] == pytest.approx(0.0, abs=1e-6)
    assert summary["pa"] == 100.0 and summary["ca"] == 100.0


def test_totals_pool_parts_over_shapes_rather_than_average_ratios():
    chair = make_chair()
    perfect = score(chair, chair.gt_pose7[None])
    pred = chair.gt_pose7.clone()
    pred[SEAT, :3] += 10.0
    pred[BACK, :3] -= 10.0
    half = score(chair, pred[None])  # 4 of 6 parts, 0 of 10 contacts
    summary = totals_of(perfect, half)
    assert summary["pa"] == pytest.approx(100.0 * (6 + 4) / 12)
    assert summary["ca"] == pytest.approx(100.0 * 10 / 20)
    assert summary["n_shapes"] == 2


def test_per_sample_quality_counts_every_sample_not_only_the_best_of_k():
    chair = make_chair()
    pred = chair.gt_pose7.clone()
    pred[SEAT, :3] += 10.0
    m = score(chair, torch.stack([chair.gt_pose7, pred, chair.gt_pose7, pred]))  # 2 of 4 samples whole
    summary = totals_of(m)
    assert summary["pa"] == 100.0  # best of K: a whole sample exists
    assert summary["success"] == 50.0 and summary["shapes_success"] == 100.0
    assert summary["pa_mean"] == pytest.approx(100.0 * (6 + 5 + 6 + 5) / 24)
    assert summary["ca_mean"] < 100.0
    bins = summary["by_parts"]
    assert bins["6-9"]["shapes"] == 1 and bins["6-9"]["success"] == 50.0
    assert bins["2-5"]["shapes"] == 0 and math.isnan(bins["2-5"]["success"])


def test_a_shape_whose_every_sample_misplaces_a_part_has_no_success():
    chair = make_chair()
    pred = chair.gt_pose7.clone()
    pred[BACK, :3] -= 10.0
    summary = totals_of(score(chair, torch.stack([pred, pred])))
    assert summary["success"] == 0.0 and summary["shapes_success"] == 0.0
    assert summary["best_pa"] == pytest.approx(100.0 * 5 / 6)


# ---------------------------------------------------------------- diversity


def test_qds_and_wqds_are_zero_for_identical_samples():
    chair = make_chair()
    summary = totals_of(score(chair, chair.gt_pose7.expand(3, 6, 7)))
    assert summary["qds"] == pytest.approx(0.0, abs=1e-6)
    assert summary["wqds"] == pytest.approx(0.0, abs=1e-6)


def test_qds_and_wqds_are_positive_for_two_different_well_connected_samples():
    chair = make_chair()
    m = score(chair, torch.stack([chair.gt_pose7, shifted(chair.gt_pose7, (0.5, 0.0, 0.0))]))
    assert m.contact_correct.tolist() == [N_ORDERED_CONTACTS] * 2  # both fully connected
    d01 = m.scd_between[0, 1].item()
    assert d01 > 0.01
    summary = totals_of(m)
    assert summary["qds"] == pytest.approx(2 * d01 / 4, rel=1e-5)
    assert summary["wqds"] == pytest.approx(2 * d01 / 4, rel=1e-5)


def test_qds_ignores_a_sample_with_low_connectivity():
    chair = make_chair()
    good = [chair.gt_pose7, shifted(chair.gt_pose7, (0.0, 0.0, 0.5))]
    m = score(chair, torch.stack(good + [scattered(chair, seed=8)]))
    assert m.ca[2] <= 0.5
    d = m.scd_between
    assert d[2, :2].min() > 0  # the bad sample is far from the others, yet it adds nothing
    assert totals_of(m)["qds"] == pytest.approx(2 * d[0, 1].item() / 9, rel=1e-5)


def test_qds_wqds_on_a_hand_example():
    d = torch.tensor([[0.0, 1.0, 2.0], [1.0, 0.0, 3.0], [2.0, 3.0, 0.0]])
    ca = torch.tensor([1.0, 0.8, 0.5])  # the last one is not above tau = 0.5
    qds, wqds = qds_wqds(d, ca, tau=0.5)
    assert qds.item() == pytest.approx(2 * 1.0 / 9)
    assert wqds.item() == pytest.approx(2 * (1.0 * 0.8 + 2.0 * 0.5 + 3.0 * 0.8 * 0.5) / 9)


def test_contact_points_of_the_fixture_meet_under_ground_truth():
    # Guards the fixture itself: the two sides of every contact land on one world point.
    chair = make_chair()
    i, j = torch.nonzero(chair.contact_points[..., 0], as_tuple=True)
    on_i = apply_pose7(chair.gt_pose7[i], chair.contact_points[i, j, 1:][:, None])[:, 0]
    on_j = apply_pose7(chair.gt_pose7[j], chair.contact_points[j, i, 1:][:, None])[:, 0]
    torch.testing.assert_close(on_i, on_j, atol=1e-5, rtol=0)


# -- symmetry-aware CA ---------------------------------------------------------------------------
def _half_turn_about_own_y(pose7: torch.Tensor) -> torch.Tensor:
    """The same pose with the part turned 180 degrees about its own canonical y axis (P, 7)."""
    from scorepa_viz.geometry import matrix_to_quaternion

    flip = torch.diag(torch.tensor([-1.0, 1.0, -1.0]))
    out = pose7.clone()
    out[:, 3:] = matrix_to_quaternion(quaternion_to_matrix(pose7[:, 3:]) @ flip)
    return out


def _chair_with_off_axis_leg_contact() -> Chair:
    """The chair with leg 1's contact with the seat moved off the leg's axis, to (0.06, 0.2, 0.06) in
    its frame, so that a half turn of the leg about its own y axis moves the point (by 0.17)."""
    chair = make_chair()
    rot = quaternion_to_matrix(chair.gt_pose7[:, 3:])
    on_leg = torch.tensor([0.06, 0.2, 0.06])
    world = rot[1] @ on_leg + chair.gt_pose7[1, :3]
    chair.contact_points[1, SEAT, 1:] = on_leg
    chair.contact_points[SEAT, 1, 1:] = rot[SEAT].T @ (world - chair.gt_pose7[SEAT, :3])
    return chair


def _flipped_leg_prediction(chair: Chair) -> torch.Tensor:
    """Ground truth with leg 1 turned a half turn about its long axis: the same cloud, if symmetric."""
    pred = chair.gt_pose7.clone()
    pred[1] = _half_turn_about_own_y(pred[1:2])[0]
    return pred[None]


def test_a_symmetric_leg_turned_a_half_turn_about_its_long_axis_keeps_every_contact():
    chair = _chair_with_off_axis_leg_contact()
    sym = torch.zeros(6, 3)
    sym[1] = torch.tensor([1.0, 0.0, 1.0])  # a box leg: mirror-symmetric about x = 0 and z = 0
    assert int(score(chair, chair.gt_pose7[None], sym=sym).contact_correct[0]) == N_ORDERED_CONTACTS
    m = score(chair, _flipped_leg_prediction(chair), sym=sym)
    assert int(m.contact_correct[0]) == N_ORDERED_CONTACTS
    assert float(m.ca[0]) == 1.0


def test_a_part_that_is_not_symmetric_turned_the_same_way_loses_its_contacts():
    chair = _chair_with_off_axis_leg_contact()
    no_sym = torch.zeros(6, 3)
    assert int(score(chair, chair.gt_pose7[None], sym=no_sym).contact_correct[0]) == N_ORDERED_CONTACTS
    m = score(chair, _flipped_leg_prediction(chair), sym=no_sym)
    assert int(m.contact_correct[0]) == N_ORDERED_CONTACTS - 2  # leg-seat, both directions


def test_the_mirror_only_applies_in_the_axes_in_which_the_part_is_symmetric():
    from scorepa_viz.metrics import correct_contacts

    # Two parts; the contact point on part 0 is at (0.3, 0, 0) in its frame, and part 0 is predicted
    # turned a half turn about z, so that point lands at (-0.3, 0, 0) in the world.
    cp = torch.zeros(2, 2, 4)
    cp[0, 1] = torch.tensor([1.0, 0.3, 0.0, 0.0])
    cp[1, 0] = torch.tensor([1.0, 0.3, 0.0, 0.0])  # part 1 sits at the origin, unrotated
    half_turn_z = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    identity = torch.tensor([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    pose = torch.stack([half_turn_z, identity])[None]
    # Part 0 symmetric about x = 0: its point may be mirrored to (-0.3, 0, 0), which lands on (0.3, 0, 0).
    ok_x, n = correct_contacts(cp, pose, sym=torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    # Symmetric about y = 0 only: mirroring y cannot undo the half turn.
    ok_y, _ = correct_contacts(cp, pose, sym=torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]))
    assert n == 2 and int(ok_x[0]) == 2 and int(ok_y[0]) == 0


def test_symmetry_flags_of_a_cylinder_a_box_and_an_l_shape():
    import numpy as np
    import trimesh

    from scorepa_viz.data.process import part_symmetry

    def cloud(mesh):
        pts, _ = trimesh.sample.sample_surface(mesh, 5000, seed=0)
        return pts - (mesh.bounds[0] + mesh.bounds[1]) / 2  # centred at its box centre, as in the data

    cylinder = trimesh.creation.cylinder(radius=0.1, height=0.6, sections=32)
    box = trimesh.creation.box(extents=(0.2, 0.6, 0.1))
    foot = trimesh.creation.box(extents=(0.4, 0.1, 0.1))
    foot.apply_translation((0.15, -0.25, 0.0))
    l_shape = trimesh.util.concatenate([trimesh.creation.box(extents=(0.1, 0.6, 0.1)), foot])
    sym = part_symmetry(np.stack([cloud(cylinder), cloud(box), cloud(l_shape)]))
    assert sym[0].tolist() == [1.0, 1.0, 1.0]
    assert sym[1].tolist() == [1.0, 1.0, 1.0]
    assert sym[2].tolist() == [0.0, 0.0, 1.0]  # an L in the xy plane is symmetric only about z = 0


def test_failure_modes_tell_a_wrong_place_from_a_wrong_turn_and_a_swap():
    g = torch.Generator().manual_seed(0)
    # Three distinct parts: long boxes along x, y and z (no symmetry a quarter turn keeps).
    scale = torch.tensor([[0.5, 0.05, 0.1], [0.08, 0.4, 0.05], [0.1, 0.06, 0.8]])
    pcs = (torch.rand(3, 400, 3, generator=g) - 0.5) * scale[:, None, :]
    gt = torch.tensor([[0.0, 0.0, 0.0, 1, 0, 0, 0], [0.6, 0.0, 0.0, 1, 0, 0, 0], [0.0, 0.6, 0.0, 1, 0, 0, 0]])
    quarter = torch.tensor([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])  # 90 degrees about y
    pred = gt.clone()[None].repeat(2, 1, 1)
    pred[0, 1, :3] += torch.tensor([0.0, 0.0, 0.3])  # sample 0: part 1 in the wrong place, turned right
    pred[0, 2, 3:] = quarter  # ... part 2 in its place, turned wrong
    pred[1, 1, :3] = gt[2, :3]  # sample 1: part 1 where part 2 belongs (a swap), part 2 turned and moved
    pred[1, 2, :3] += torch.tensor([0.2, 0.0, 0.0])
    pred[1, 2, 3:] = quarter
    modes = failure_modes(pcs, pred, gt, torch.tensor([0, 1, 2]))
    assert modes["parts"] == 6 and modes["misplaced"] == 4
    assert (modes["translation"], modes["rotation"], modes["both"], modes["swapped"]) == (2, 1, 1, 1)
    assert len(modes["translation_errors"]) == 4
    assert failure_modes(pcs, gt[None], gt, torch.tensor([0, 1, 2]))["misplaced"] == 0
