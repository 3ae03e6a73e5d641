"""Merging touching parts into compound parts: symmetry kept, equivalents kept, conventions kept."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scorepa_viz.data.granularity import merge_parts, rigid_copy
from scorepa_viz.data.granularity import RULES
from scorepa_viz.data.process import compute_contact_points, process_raw_shape
from scorepa_viz.data.synthetic import CATEGORIES, generate_raw_shape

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
