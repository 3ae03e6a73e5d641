"""Merging touching parts into compound parts: symmetry kept, equivalents kept, conventions kept."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scorepa_viz.data.granularity import CUTS, RULES, cut_template, merge_parts, rigid_copy, split_parts
from scorepa_viz.data.process import compute_contact_points, process_raw_shape
from scorepa_viz.data.synthetic import CATEGORIES, compose_raw_shape, generate_raw_shape
from scorepa_viz.data.synthetic.common import _rounded_box
from scorepa_viz.data.synthetic.primitives import _box, _cylinder

SEEDS = range(12)
MERGED_LABELS = {r.name for rules in RULES.values() for r in rules} - {"seat", "back", "top", "frame", "base", "arm"}


def _world(part) -> np.ndarray:
    return trimesh.transform_points(part.template.vertices, part.transform)


def _merged(category, seed, coarse_p=1.0, rule_p=1.0):
    raw = generate_raw_shape(category, np.random.default_rng(seed))
    return raw, merge_parts(raw, np.random.default_rng(seed), coarse_p, rule_p)


@pytest.mark.parametrize("category", CATEGORIES)
def test_merging_keeps_the_geometry_and_only_lowers_the_part_count(category):
    for seed in SEEDS:
        raw, out = _merged(category, seed)
        assert 2 <= len(out.parts) <= len(raw.parts)
        before = np.vstack([_world(p) for p in raw.parts])
        after = np.vstack([_world(p) for p in out.parts])
        assert len(before) == len(after)
        assert cKDTree(after).query(before)[0].max() < 1e-6  # the same surfaces, regrouped


def test_coarse_p_zero_leaves_every_shape_as_generated():
    for seed in SEEDS:
        raw, out = _merged("chair", seed, coarse_p=0.0)
        assert out is raw


def test_some_shapes_become_coarse_and_labels_name_the_compounds():
    labels = set()
    counts = []
    for seed in range(30):
        raw, out = _merged("chair", seed)
        labels |= {p.label for p in out.parts}
        counts.append((len(raw.parts), len(out.parts)))
    assert any(after < before for before, after in counts)
    assert labels & {"side_frame", "leg_pair", "leg_base", "back", "shell", "base", "frame"}


@pytest.mark.parametrize("category", CATEGORIES)
def test_copies_of_a_template_are_always_rigid_copies_after_merging(category):
    for seed in SEEDS:
        _, out = _merged(category, seed)
        by_key = {}
        for p in out.parts:
            by_key.setdefault(p.template_key, []).append(p)
        for copies in by_key.values():
            assert all(c.template is copies[0].template for c in copies)
            for c in copies:
                r = c.transform[:3, :3]
                assert np.allclose(r @ r.T, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0


def test_mirror_sides_that_are_rigid_copies_share_one_template():
    shared = 0
    for seed in range(40):
        _, out = _merged("chair", seed)
        for label in ("side_frame", "leg_pair", "arm"):
            sides = [p for p in out.parts if p.label == label]
            if len(sides) == 2 and sides[0].template_key == sides[1].template_key:
                shared += 1
    assert shared > 0


def test_rigid_copy_finds_a_mirror_pair_and_refuses_a_chiral_one():
    l_shape = trimesh.util.concatenate([
        trimesh.creation.box(extents=(0.1, 0.6, 0.1)),
        trimesh.creation.box(extents=(0.1, 0.1, 0.4), transform=trimesh.transformations.translation_matrix((0, -0.25, 0.15))),
    ])
    left = l_shape.copy()
    left.apply_translation((-0.3, 0, 0))
    right = left.copy()
    right.apply_transform(np.diag([-1.0, 1.0, 1.0, 1.0]))  # the mirror image: here also a rigid copy
    m = rigid_copy(left, right, axis=0)
    assert m is not None and np.linalg.det(m[:3, :3]) > 0
    assert cKDTree(right.vertices).query(trimesh.transform_points(left.vertices, m))[0].max() < 1e-6
    # A chiral piece (an L bent in two directions) has a mirror image that no rotation reaches.
    chiral = trimesh.util.concatenate([
        l_shape, trimesh.creation.box(extents=(0.3, 0.1, 0.1), transform=trimesh.transformations.translation_matrix((0.15, 0.25, 0)))])
    chiral.apply_translation((-0.3, 0.0, 0.1))
    mirror = chiral.copy()
    mirror.apply_transform(np.diag([-1.0, 1.0, 1.0, 1.0]))
    assert rigid_copy(chiral, mirror, axis=0) is None


@pytest.mark.parametrize("category", CATEGORIES)
def test_processed_merged_shapes_follow_the_dgl_conventions(category):
    for seed in range(4):
        _, out = _merged(category, seed)
        rec = process_raw_shape(out, f"{category}_{seed}", seed)
        assert rec.sym.shape == (rec.num_parts, 3) and rec.contact_points.shape == (rec.num_parts,) * 2 + (4,)
        # Contacts are recomputed on the merged parts, and the compounds are in contact.
        assert np.array_equal(rec.contact_points, compute_contact_points(rec.part_pcs, rec.part_poses))
        flags = rec.contact_points[..., 0] > 0.5
        compounds = [i for i, p in enumerate(out.parts) if p.label in MERGED_LABELS]
        assert all(flags[i].any() for i in compounds)
        # Parts sharing a template share a geo id and identical canonical clouds.
        keys = [p.template_key for p in out.parts]
        for i in range(rec.num_parts):
            for j in range(rec.num_parts):
                if keys[i] == keys[j]:
                    assert rec.geo_part_ids[i] == rec.geo_part_ids[j]
                    assert np.array_equal(rec.part_pcs[i], rec.part_pcs[j])


# --------------------------------------------------------------------------- splitting

CUT_LABELS = {c.into for cuts in CUTS.values() for c in cuts}


@pytest.mark.parametrize("mesh,axis,pieces,shapes", [
    (_box(1.2, 0.03, 0.8), 2, 4, 1),  # a top into four equal boards: one board shape
    (_rounded_box(np.array([1.2, 0.04, 0.8]), 0.015), 2, 4, 2),  # rounded ends: end boards (a half turn apart) and middles
    (_cylinder(0.015, 1.2, 12), 1, 3, 1),  # a pole in three sections
])
def test_cutting_a_convex_part_fills_it_with_closed_pieces_that_meet_face_to_face(mesh, axis, pieces, shapes):
    cut = cut_template(mesh, axis, pieces)
    assert len(cut) == pieces and len({k for k, _, _ in cut}) == shapes
    placed = [trimesh.Trimesh(trimesh.transform_points(m.vertices, t), m.faces) for _, m, t in cut]
    assert all(p.is_watertight and p.volume > 0 for p in placed)
    assert sum(p.volume for p in placed) == pytest.approx(mesh.volume, rel=1e-9)
    bounds = sorted((p.bounds[:, axis] for p in placed), key=lambda b: b[0])
    for (_, hi), (lo, _) in zip(bounds[:-1], bounds[1:]):
        assert hi == pytest.approx(lo, abs=1e-9)  # neighbours share their cut face
    assert bounds[0][0] == pytest.approx(mesh.bounds[0, axis]) and bounds[-1][1] == pytest.approx(mesh.bounds[1, axis])
    # Each piece lies inside the part (with the volumes summing to the part's and neighbours meeting
    # only at their cut faces, the pieces fill it). A shared piece placed without its turn fails this.
    assert all(_inside(p.vertices, mesh) for p in placed)


def _inside(points: np.ndarray, convex: trimesh.Trimesh, tol: float = 1e-9) -> bool:
    """Whether every point lies in or on convex mesh `convex` (behind each face's plane)."""
    normals, origins = convex.face_normals, convex.triangles[:, 0]
    return bool((np.einsum("fk,pfk->pf", normals, points[:, None, :] - origins[None]) <= tol).all())


def _split(category, seed, target=20):
    raw = compose_raw_shape(category, np.random.default_rng(seed))
    return raw, split_parts(raw, np.random.default_rng(seed), target)


@pytest.mark.parametrize("category", CATEGORIES)
def test_splitting_raises_the_count_towards_the_target_and_keeps_the_volume(category):
    grew = 0
    for seed in range(16):
        raw, out = _split(category, seed)
        assert len(raw.parts) <= len(out.parts) <= max(20, len(raw.parts))
        grew += len(out.parts) > len(raw.parts)
        volume = lambda parts: sum(p.template.volume for p in parts if p.template.is_watertight)  # noqa: E731
        assert volume(out.parts) == pytest.approx(volume(raw.parts), rel=1e-6)
        lo, hi = (np.vstack([_world(p) for p in raw.parts]).min(0), np.vstack([_world(p) for p in raw.parts]).max(0))
        for p in out.parts:
            assert (_world(p) >= lo - 1e-9).all() and (_world(p) <= hi + 1e-9).all()
        # Every piece lies inside the part it was cut from (placement and turn included).
        sources = [trimesh.Trimesh(_world(q), q.template.faces) for q in raw.parts if q.template.is_convex]
        for p in out.parts:
            if p.label in CUT_LABELS and not any(p is q for q in raw.parts):
                assert any(_inside(_world(p), s, 1e-7) for s in sources)
        # A template key means one template object: copies stay exact copies.
        by_key = {}
        for p in out.parts:
            assert by_key.setdefault(p.template_key, p.template) is p.template
    assert grew >= 4


def test_a_shape_at_or_above_its_target_is_left_as_it_is():
    raw = compose_raw_shape("table", np.random.default_rng(0))
    assert split_parts(raw, np.random.default_rng(0), len(raw.parts)) is raw
    assert split_parts(raw, np.random.default_rng(0), 2) is raw


@pytest.mark.parametrize("category", CATEGORIES)
def test_processed_split_shapes_keep_pieces_in_contact_and_equivalents_equivalent(category):
    seen = 0
    for seed in range(8):
        raw, out = _split(category, seed)
        pieces = [i for i, p in enumerate(out.parts) if p.label in CUT_LABELS]
        if not pieces:
            continue
        seen += 1
        rec = process_raw_shape(out, f"{category}_{seed}", seed)
        flags = rec.contact_points[..., 0] > 0.5
        assert all(flags[i].any() for i in pieces)
        keys = [p.template_key for p in out.parts]
        for i in pieces:
            for j in range(rec.num_parts):
                if keys[i] == keys[j]:
                    assert rec.geo_part_ids[i] == rec.geo_part_ids[j]
                    assert np.array_equal(rec.part_pcs[i], rec.part_pcs[j])
    assert seen >= 2
