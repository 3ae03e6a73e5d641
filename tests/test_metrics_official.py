"""The official Score-PA test protocol: one test per quirk, each on a hand-made case worked out by hand."""

import math

import pytest
import torch

from scorepa_viz.metrics_official import (
    REFLECTIONS,
    OfficialTotals,
    contact_correct,
    official_batch_metrics,
    official_match_ids,
    padded_shape_chamfer,
)

IDENTITY = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


def pose(tx=0.0, ty=0.0, tz=0.0):
    return [tx, ty, tz, 1.0, 0.0, 0.0, 0.0]


def contacts(p, pairs):
    """(P, P, 4) with flag 1 and the given contact points: pairs {(i, j): (point on i, point on j)}."""
    c = torch.zeros(p, p, 4, dtype=torch.float64)
    for (i, j), (on_i, on_j) in pairs.items():
        c[i, j] = torch.tensor([1.0, *on_i])
        c[j, i] = torch.tensor([1.0, *on_j])
    return c


def test_scd_divides_by_20_parts_of_n_points_and_padding_sits_at_the_origin():
    # One real part of two points (0.5, 0, 0) and (1, 0, 0); gt at rest, prediction moved by -0.5 in x:
    # predicted points (0, 0, 0) and (0.5, 0, 0). With the padding's origin as a candidate:
    # pred -> gt+origin: 0 (origin), 0 (gt 0.5); gt -> pred+origin: 0, (1 - 0.5)^2 = 0.25.
    # Sum 0.25 over 20 parts x 2 points = 0.00625 (ours, masked: 0.25/2 + 0.25/2 = 0.25).
    pcs = torch.tensor([[[0.5, 0, 0], [1.0, 0, 0]]], dtype=torch.float64)
    scd = padded_shape_chamfer(pcs, torch.tensor([pose(-0.5)]), torch.tensor([IDENTITY]), torch.tensor([True]))
    assert scd == pytest.approx(0.25 / 40)


def test_scd_of_a_shape_with_20_parts_has_no_origin_candidate():
    # 20 one-point parts on the x axis at 1..20; part 0 predicted at 0.1 instead of 1. No padding, so
    # no origin point: pred 0.1 -> gt 1: 0.81; gt 1 -> nearest pred (0.1 or 2): 0.81. Sum 1.62 / 20.
    pcs = torch.zeros(20, 1, 3, dtype=torch.float64)
    gt = torch.tensor([pose(i + 1.0) for i in range(20)])
    pred = gt.clone()
    pred[0, 0] = 0.1
    assert padded_shape_chamfer(pcs, pred, gt, torch.ones(20, dtype=torch.bool)) == pytest.approx(1.62 / 20)


def test_contact_reflections_are_the_five_patterns_the_in_place_flips_leave():
    # Replaying get_sym_point's flips on (a, b, c): +++ , x: -++ , y: --+ , z: --- , xy: ++- ,
    # xz: -++ , yz: --- , xyz: +++ -> 5 distinct; (+-+), (+--), (-+-) never appear.
    got = {tuple(int(v) for v in row) for row in REFLECTIONS.tolist()}
    assert got == {(1, 1, 1), (-1, 1, 1), (-1, -1, 1), (-1, -1, -1), (1, 1, -1)}


@pytest.mark.parametrize("target,expected", [
    ((-0.3, 0.4, 0.5), 1),   # -++ is in the set: part 0's point (0.3, 0.4, 0.5) reflected lands on part 1's
    ((0.3, -0.4, -0.5), 0),  # +-- is one of the 3 missing patterns
    ((0.3, -0.4, 0.5), 0),   # +-+ missing: best is --+ -> (-0.3, -0.4, 0.5), 0.36 away
])
def test_ca_forgives_only_the_five_traced_reflections_and_ignores_sym(target, expected):
    # Part 0 at the origin with contact point (0.3, 0.4, 0.5); part 1 at `target` with contact point
    # at its own origin (all its reflections are the origin). Only (0, 1) is flagged.
    c = torch.zeros(2, 2, 4, dtype=torch.float64)
    c[0, 1] = torch.tensor([1.0, 0.3, 0.4, 0.5])
    c[1, 0, 1:] = 0.0
    pred = torch.tensor([[IDENTITY, pose(*target)]])
    correct, n = contact_correct(c, pred)
    assert n == 1 and correct.tolist() == [expected]


def equivalent_pair_case():
    """Parts 0 and 1 equivalent (geo id 1), part 2 alone (geo id 2); gt: 0 at x=-1, 1 at x=+1, 2 at
    (-1, 0.1, 0) touching part 0. The prediction swaps parts 0 and 1."""
    cloud = [[0.0, 0.05, 0.0], [0.0, -0.05, 0.0], [0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]]
    pcs = torch.tensor([[cloud] * 3], dtype=torch.float64)  # (1, 3, 4, 3)
    gt = torch.tensor([[pose(-1.0), pose(1.0), pose(-1.0, 0.1)]])
    c = contacts(3, {(0, 2): ((0.0, 0.05, 0.0), (0.0, -0.05, 0.0))})[None]
    pred = gt[:, [1, 0, 2]][None]  # (K=1, B=1, 3, 7)
    return pcs, gt, torch.ones(1, 3, dtype=torch.bool), c, pred


def test_matching_permutes_only_the_ground_truth_so_ca_reads_unmatched_predictions():
    pcs, gt, valid, c, pred = equivalent_pair_case()
    m = official_batch_metrics(pcs, gt, valid, torch.tensor([[1, 1, 2]]), c, pred, torch.Generator().manual_seed(0))
    assert m.correct_parts.tolist() == [[3]]  # matched: every part in place
    assert m.scd.tolist() == [[0.0]]
    # CA reads part 0's predicted pose (x = +1): its contact point is 2 away from part 2's, both ways.
    assert m.n_contacts.tolist() == [2] and m.correct_contacts.tolist() == [[0]]


def test_geo_id_0_is_never_matched():
    pcs, gt, valid, c, pred = equivalent_pair_case()
    m = official_batch_metrics(pcs, gt, valid, torch.tensor([[0, 0, 2]]), c, pred, torch.Generator().manual_seed(0))
    assert m.correct_parts.tolist() == [[1]]  # the swapped pair stays swapped: 2 units off


def test_match_ids_follow_data_dynamic():
    # ids 1..57 in increasing order: 2, 3 singletons -> 0; 5 -> group 1; 7 -> group 2; 0 and 60 raw.
    geo = torch.tensor([[0, 0, 3, 5, 5, 7, 7, 7, 2, 60, 60, -1]])
    valid = torch.tensor([[True] * 11 + [False]])
    assert official_match_ids(geo, valid).tolist() == [[0, 0, 0, 1, 1, 2, 2, 2, 0, 60, 60, 0]]


def diversity_case(with_contacts):
    # Two one-point parts (canonical point at the origin) touching at their origins. Sample A: both at
    # x = 1; sample B: part 0 at x = 1, part 1 at x = 1.05 (contact 0.0025 apart: correct).
    pcs = torch.zeros(1, 2, 1, 3, dtype=torch.float64)
    gt = torch.tensor([[pose(1.0), pose(1.0)]])
    pred = torch.tensor([[[pose(1.0), pose(1.0)]], [[pose(1.0), pose(1.05)]]], dtype=torch.float64)
    c = contacts(2, {(0, 1): ((0, 0, 0), (0, 0, 0))} if with_contacts else {})[None]
    return official_batch_metrics(pcs, gt, torch.ones(1, 2, dtype=torch.bool), torch.tensor([[1, 2]]), c, pred)


def test_qds_and_wqds_use_padded_scd_between_samples():
    # D_AB: A -> B: 0, 0; B -> A: 0, 0.05^2 = 0.0025; over 20 parts x 1 point: 1.25e-4. Both CA = 1:
    # QDS = WQDS = (D_AB + D_BA) / K^2 = 2.5e-4 / 4.
    m = diversity_case(with_contacts=True)
    assert m.qds.tolist() == pytest.approx([2.5e-4 / 4]) and m.wqds.tolist() == pytest.approx([2.5e-4 / 4])


def test_a_shape_without_contacts_scores_zero_in_qds_and_wqds():
    m = diversity_case(with_contacts=False)
    assert m.n_contacts.tolist() == [0]
    assert m.qds.tolist() == [0.0] and m.wqds.tolist() == [0.0]


def two_shapes_correct_in_different_samples():
    """Two shapes of two one-point parts touching at their origins: shape 0's contact holds in sample 0
    only, shape 1's in sample 1 only (else the parts are 1 apart)."""
    pcs = torch.zeros(2, 2, 1, 3, dtype=torch.float64)
    gt = torch.tensor([[pose(), pose()]] * 2)
    good, bad = [pose(), pose()], [pose(), pose(1.0)]
    pred = torch.tensor([[good, bad], [bad, good]])  # (K=2, B=2, 2, 7)
    c = torch.stack([contacts(2, {(0, 1): ((0, 0, 0), (0, 0, 0))})] * 2)
    return official_batch_metrics(pcs, gt, torch.ones(2, 2, dtype=torch.bool), torch.tensor([[1, 2]] * 2), c, pred,
                                  with_diversity=False)


def test_ca_best_of_k_is_the_best_repeat_of_the_whole_batch():
    m = two_shapes_correct_in_different_samples()
    assert m.correct_contacts.tolist() == [[2, 0], [0, 2]]
    batched = OfficialTotals()  # default: batches of 4, as the official scripts
    batched.add(m)
    # Each repeat gets 2 of the batch's 4 contacts right: 50 %, not the per-shape best 100 %.
    assert batched.batch_size == 4 and batched.summary()["ca"] == pytest.approx(50.0)
    per_shape = OfficialTotals(batch_size=1)
    per_shape.add(m)
    assert per_shape.summary()["ca"] == pytest.approx(100.0)


def test_totals_take_min_scd_and_max_parts_per_shape():
    m = two_shapes_correct_in_different_samples()
    t = OfficialTotals()
    t.add(m)
    s = t.summary()
    # Both shapes have a perfect sample: SCD 0, PA 4/4; no diversity computed -> nan.
    assert s["scd"] == 0.0 and s["pa"] == 100.0 and s["n_shapes"] == 2 and math.isnan(s["qds"])


def test_matching_subsample_is_reproducible_from_the_generator():
    torch.manual_seed(0)
    pcs = torch.rand(1, 3, 200, 3, dtype=torch.float64) * 0.1
    pcs[0, 1] = pcs[0, 0]
    gt = torch.tensor([[pose(-1.0), pose(1.0), pose(0.0, 1.0)]])
    pred = (gt + 0.02 * torch.randn(3, 1, 3, 7, dtype=torch.float64))
    args = (pcs, gt, torch.ones(1, 3, dtype=torch.bool), torch.tensor([[1, 1, 2]]), torch.zeros(1, 3, 3, 4), pred)
    a = official_batch_metrics(*args, generator=torch.Generator().manual_seed(5))
    b = official_batch_metrics(*args, generator=torch.Generator().manual_seed(5))
    assert torch.equal(a.scd, b.scd) and torch.equal(a.correct_parts, b.correct_parts)
