"""The compositional generator: every slot option builds furniture that holds together, and a split
can hold any option out. The families of splits v1-v3 still generate exactly as they did."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from scorepa_viz.cli import main
from scorepa_viz.data import generate
from scorepa_viz.data.generate import generate_record
from scorepa_viz.data.h5format import ShapeFile
from scorepa_viz.data.process import assembled_points
from scorepa_viz.data.synthetic import CATEGORIES, GRAMMARS, compose_raw_shape, grammar_tags
from scorepa_viz.data.synthetic.compose import Plan
from scorepa_viz import paths

from test_synthetic import _assembled, _contact_components

TAGS = [(c, t) for c in CATEGORIES for t in grammar_tags(c)]
SHAPES_PER_TAG = 3


def shapes_with(category: str, tag: str, n: int = SHAPES_PER_TAG):
    return [compose_raw_shape(category, np.random.default_rng(1000 + i), required=(tag,)) for i in range(n)]


@pytest.mark.parametrize("category,tag", TAGS)
def test_every_option_builds_closed_touching_parts_standing_on_the_floor(category, tag):
    for shape in shapes_with(category, tag):
        assert tag in shape.family.split() or tag.replace("extra=", "+") in shape.family.split(), shape.family
        assert 2 <= len(shape.parts) <= 20, (shape.family, len(shape.parts))
        for part in shape.parts:
            mesh = part.template
            assert np.isfinite(part.transform).all() and np.isfinite(mesh.vertices).all()
            assert mesh.is_watertight and mesh.volume > 0, (shape.family, part.label)
            assert np.allclose(part.transform[:3, :3] @ part.transform[:3, :3].T, np.eye(3), atol=1e-9)
        assert abs(min(_assembled(p)[:, 1].min() for p in shape.parts)) < 1e-9
        assert _contact_components(shape) == 1, f"{shape.family}: parts that touch nothing"


@pytest.mark.parametrize("category", CATEGORIES)
def test_a_held_out_option_is_never_drawn_and_a_required_one_always(category):
    grammar = GRAMMARS[category]
    slot, options = next(iter(grammar.slots.items()))
    first = f"{slot}={next(iter(options))}"
    rng = np.random.default_rng(5)
    assert all(first not in grammar.draw(rng, held_out=(first,)).tags for _ in range(200))
    assert all(first in grammar.draw(rng, required=(first,)).tags for _ in range(50))


def test_the_options_are_drawn_freely_not_as_fixed_templates():
    plans = [GRAMMARS["chair"].draw(np.random.default_rng(i)) for i in range(400)]
    combos = {(p["support"], p["back"]) for p in plans}
    # 7 supports x 8 backs; a template generator would show a handful of pairs.
    assert len(combos) >= 35, len(combos)
    assert all(isinstance(p, Plan) for p in plans)


def test_plan_errors_are_one_line_value_errors():
    grammar = GRAMMARS["table"]
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown table option"):
        grammar.draw(rng, held_out=("support=hovercraft",))
    with pytest.raises(ValueError, match="both held out and required"):
        grammar.draw(rng, held_out=("top=round",), required=("top=round",))
    every = tuple(f"use={u}" for u in grammar.slots["use"])
    with pytest.raises(ValueError, match="every table use option is held out"):
        grammar.draw(rng, held_out=every)
    with pytest.raises(ValueError, match="no buildable"):  # a round top on trestles does not exist
        grammar.draw(rng, required=("top=round", "support=trestle"))


def test_a_shape_depends_only_on_its_seed_and_index():
    a, b = generate_record("chair", 7, 3), generate_record("chair", 7, 3)
    assert a.shape_id == b.shape_id and np.array_equal(a.part_pcs, b.part_pcs)
    assert not np.array_equal(a.part_pcs, generate_record("chair", 7, 4).part_pcs)


@pytest.mark.parametrize("category", CATEGORIES)
def test_the_families_generator_still_makes_the_committed_v3_test_split(category):
    committed = ShapeFile(paths.test_split(category), category=category, load_meshes=False)
    for i in range(3):
        made = generate_record(category, paths.TEST_SPLIT_SEED, i, generator="families")
        kept = committed[i]
        assert made.shape_id == kept.shape_id
        # The points are bit for bit the same. The poses too but for float noise: one near-zero quaternion
        # component of lamp 1 is -1.1e-16 here and 1.4e-17 off in the file, which another machine wrote.
        assert np.array_equal(made.part_pcs, kept.part_pcs)
        assert np.allclose(made.part_poses, kept.part_poses, rtol=0, atol=1e-12)


@pytest.mark.parametrize("category", CATEGORIES)
def test_merge_v4_still_makes_the_committed_v4_test_split(category):
    committed = ShapeFile(paths.test_split(category, "v4"), category=category, load_meshes=False)
    for i in range(3):
        made = generate_record(category, paths.TEST_SPLIT_SEED, i, merge="v4")
        kept = committed[i]
        assert made.shape_id == kept.shape_id
        assert made.labels == kept.labels
        # The assembled points are the same, point for point. The canonical frame of a merged part (its
        # oriented box) is not: on a machine with other SIMD, a lamp's merged head came out in another
        # of its near-equal boxes, so the part's points and pose both differ while the part does not.
        placed = [assembled_points(r.part_pcs.astype(np.float64), r.part_poses.astype(np.float64))
                  for r in (made, kept)]
        assert np.allclose(*placed, rtol=0, atol=1e-6)


def _counts(category, merge, num=60):
    return generate.grammar_part_counts(category, num, paths.TEST_SPLIT_SEED, merge)


@pytest.mark.parametrize("category", CATEGORIES)
def test_merging_to_the_drawn_count_only_moves_towards_it_and_lands_near_it(category):
    counts = _counts(category, "to-count")
    drawn, before, after = counts.T
    assert (after <= before).all() and (after >= 2).all()
    assert (after[before <= drawn] == before[before <= drawn]).all()  # at or below its count: left whole
    cut = before > drawn
    assert cut.sum() >= 10
    # A merge is taken only when it brings the count nearer: it may step past the count, never away from it.
    assert (np.abs(after - drawn)[cut] <= np.abs(before - drawn)[cut]).all()
    assert np.median(np.abs(after - drawn)[cut]) <= 1


# Part counts of shapes 0-11 of seed 1 in the two modes that made training data (to-count: the
# releases of 2026-12-24; two-way: the lamp after them, seed 2): a change to either mode shows here,
# not only later as training data that its recorded command no longer reproduces.
PINNED_COUNTS = {
    ("chair", "to-count"): [9, 15, 10, 3, 15, 3, 15, 13, 11, 15, 15, 12],
    ("chair", "two-way"): [9, 15, 10, 3, 18, 3, 18, 14, 12, 15, 17, 12],
    ("table", "to-count"): [5, 15, 8, 5, 18, 3, 17, 16, 13, 13, 14, 10],
    ("table", "two-way"): [5, 15, 8, 5, 18, 3, 17, 16, 13, 16, 15, 12],
    ("lamp", "to-count"): [2, 16, 8, 3, 15, 3, 15, 14, 12, 11, 14, 10],
    ("lamp", "two-way"): [2, 16, 8, 3, 15, 3, 15, 14, 12, 15, 16, 12],
}


@pytest.mark.parametrize("category, merge", sorted(PINNED_COUNTS))
def test_the_merge_modes_still_give_the_part_counts_their_training_data_was_made_with(category, merge):
    counts = generate.grammar_part_counts(category, 12, 1, merge)[:, 2]
    assert counts.tolist() == PINNED_COUNTS[category, merge]


def test_merging_to_the_count_balances_coarse_and_fine_chairs_where_v4_did_not():
    made = {m: _counts("chair", m)[:, 2] for m in ("to-count", "v4")}
    coarse = {m: (n <= 7).mean() for m, n in made.items()}
    fine = {m: (n >= 14).mean() for m, n in made.items()}
    assert coarse["v4"] > 2 * fine["v4"]  # the overshoot this fixes
    assert abs(coarse["to-count"] - fine["to-count"]) < 0.15  # 2-7 and 14-20: 6 and 7 of the 19 counts


def test_data_generate_holds_out_and_requires_grammar_options(tmp_path, capsys):
    out = tmp_path / "held.h5"
    assert main(["data", "generate", "--category", "lamp", "--num", "3", "--hold-out", "stem=straight",
                 "--require", "head=cone", "--out", str(out)]) == 0
    f = ShapeFile(out, category="lamp")
    assert len(f) == 3
    assert main(["data", "generate", "--category", "lamp", "--num", "2", "--hold-out", "stem=wobbly",
                 "--out", str(tmp_path / "x.h5")]) == 2
    assert "unknown lamp option(s) stem=wobbly" in capsys.readouterr().err
    assert main(["data", "generate", "--category", "chair", "--num", "2", "--exclude-families", "shell",
                 "--out", str(tmp_path / "y.h5")]) == 2
    assert "--generator families" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "y.h5").exists()


def test_data_generate_records_its_merge_and_refuses_it_for_the_families(tmp_path, capsys):
    out = tmp_path / "v4.h5"
    assert main(["data", "generate", "--category", "chair", "--num", "2", "--merge", "v4", "--out", str(out)]) == 0
    with h5py.File(out) as f:
        assert f.attrs["merge"] == "v4"
    for merge in ("v4", "two-way"):  # the default too, when named: the families generator never merges to a count
        assert main(["data", "generate", "--category", "chair", "--num", "2", "--generator", "families",
                     "--merge", merge, "--out", str(tmp_path / "f.h5")]) == 2
        assert "--merge" in capsys.readouterr().err
        assert not (tmp_path / "f.h5").exists()
    default = tmp_path / "default.h5"
    assert main(["data", "generate", "--category", "chair", "--num", "2", "--out", str(default)]) == 0
    with h5py.File(default) as f:
        assert f.attrs["merge"] == "two-way"


@pytest.mark.parametrize("category", CATEGORIES)
def test_two_way_merges_shapes_above_their_count_and_cuts_those_below(category):
    two, one = _counts(category, "two-way"), _counts(category, "to-count")
    drawn, before, after = two.T
    above, below = before > drawn, before < drawn
    assert (after[above] <= before[above]).all() and (after[above] >= 2).all()
    assert (after[below] >= before[below]).all() and (after[below] <= drawn[below]).all()
    assert (after[below] > before[below]).sum() >= (3 if category == "chair" else 5)
    # Nearer the drawn count than merging alone, and the fine end fills.
    assert np.abs(after - drawn).mean() < 0.6 * np.abs(one[:, 2] - one[:, 0]).mean()
    assert (after >= 15).sum() > (one[:, 2] >= 15).sum()


@pytest.mark.parametrize("category", CATEGORIES)
def test_a_draft_rounds_no_edge_until_finished_and_finishes_into_the_shape_compose_makes(category):
    from scorepa_viz.data.synthetic import compose_draft
    from scorepa_viz.data.synthetic.common import _is_box
    softened = 0
    for seed in range(12):  # lamps have few boxes: seeds 10 and 11 soften some
        draft = compose_draft(category, np.random.default_rng(seed))
        shape = compose_raw_shape(category, np.random.default_rng(seed))
        assert draft.count == len(shape.parts)
        finished = draft.finish()
        assert [p.label for p in finished.parts] == [p.label for p in shape.parts]
        assert [p.template_key for p in finished.parts] == [p.template_key for p in shape.parts]
        for a, b in zip(finished.parts, shape.parts):
            assert np.array_equal(a.template.vertices, b.template.vertices) and np.array_equal(a.transform, b.transform)
        boxes = [tpl for tpl, _, _ in draft._parts if _is_box(tpl)]
        if draft.soft > 0 and boxes:  # the draft holds sharp boxes; the finished shape has them rounded
            softened += 1
            assert not any(_is_box(p.template) for p in finished.parts)
    assert softened >= 1


def test_contacts_are_those_of_every_pair_of_points_compared():
    rec = generate_record("chair", 5, 0)
    world = assembled_points(rec.part_pcs.astype(np.float64), rec.part_poses.astype(np.float64))
    P = rec.num_parts
    for i in range(P):
        for j in range(P):
            if i != j:
                d2 = ((world[i][:, None, :] - world[j][None, :, :]) ** 2).sum(-1)
                assert bool(rec.contact_points[i, j, 0]) == bool(d2.min() < 1e-3), (i, j)
    assert rec.contact_points[..., 0].sum() >= P - 1  # a chair's parts hold together


def _surface_distance(mesh, points):
    """(N,) distance of each point to the nearest of the mesh's triangles, every pair compared."""
    import trimesh
    tri, F, N = mesh.triangles, len(mesh.faces), len(points)
    tiled = np.tile(points, (F, 1))
    closest = trimesh.triangles.closest_point(np.repeat(tri, N, axis=0), tiled)
    return np.linalg.norm(closest - tiled, axis=1).reshape(F, N).min(axis=0)


def test_vertex_mirror_planes_are_true_mirror_planes_and_only_add_flags_the_sampled_test_missed():
    import trimesh
    from scorepa_viz.data.process import SYM_POINTS, mesh_mirror_planes, part_symmetry
    box = trimesh.creation.box((0.4, 0.1, 0.3))
    assert mesh_mirror_planes(box.vertices).all()
    wedge = trimesh.convex.convex_hull([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, 0.1, 0.3]])
    wedge.apply_translation(-wedge.bounds.mean(0))
    assert not mesh_mirror_planes(wedge.vertices).any()
    rng = np.random.default_rng(0)
    added = 0
    for category in ("chair", "lamp"):  # lamp 0 of seed 11 has shades the sampled test called asymmetric
        gen_seed, _, merge_seed = generate.shape_seed(11, 0).spawn(3)
        raw = generate.grammar_shape(category, np.random.default_rng(gen_seed), np.random.default_rng(merge_seed))[2]
        for part in raw.parts:
            to_box, _ = trimesh.bounds.oriented_bounds(part.template)
            canon = part.template.copy()
            canon.apply_transform(to_box)
            planes = mesh_mirror_planes(canon.vertices)
            dense = trimesh.sample.sample_surface(canon, SYM_POINTS, seed=rng)[0]
            sampled = part_symmetry(dense[None])[0].astype(bool)
            fast = part_symmetry(dense[None], known=planes[None])[0].astype(bool)
            assert (fast >= sampled).all() and (fast == (sampled | planes)).all()
            added += int((fast & ~sampled).sum())
            for k in np.flatnonzero(planes):  # the mirrored surface lies on the surface
                mirrored = dense[:100].copy()
                mirrored[:, k] *= -1
                assert _surface_distance(canon, mirrored).max() < 1e-9 * np.ptp(dense, 0).max()
    assert added >= 1
