"""Tests for the procedural furniture generator."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scorepa_viz.data.synthetic import (CATEGORIES, REGISTRY, Family, RawShape, choose_family, families,
                                        family_weights, generate_raw_shape)

FAMILIES = [(c, f) for c in CATEGORIES for f in families(c)]
SEEDS = (0, 1, 2)


def _assembled(part) -> np.ndarray:
    t = part.transform
    return part.template.vertices @ t[:3, :3].T + t[:3, 3]


def _shape_size(shape: RawShape) -> float:
    v = np.vstack([_assembled(p) for p in shape.parts])
    return float(np.linalg.norm(v.max(0) - v.min(0)))


def _surface_points(part, spacing: float, seed: int) -> np.ndarray:
    """Vertices plus area-proportional surface samples of one assembled part."""
    mesh = part.template.copy()
    mesh.apply_transform(part.transform)
    count = int(np.clip(mesh.area / spacing**2, 64, 20000))
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.vstack([mesh.vertices, samples])


def _contact_components(shape: RawShape, rel_threshold: float = 0.01) -> int:
    """Number of connected groups of parts, two parts touching when their surfaces come closer
    than rel_threshold * shape size."""
    threshold = rel_threshold * _shape_size(shape)
    points = [_surface_points(p, threshold / 2, seed=i) for i, p in enumerate(shape.parts)]
    lo = [p.min(0) - threshold for p in points]
    hi = [p.max(0) + threshold for p in points]
    trees = [cKDTree(p) for p in points]
    parent = list(range(len(points)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            if np.any(lo[i] > hi[j]) or np.any(lo[j] > hi[i]):
                continue
            dist, _ = trees[j].query(points[i], distance_upper_bound=threshold)
            if np.isfinite(dist).any():
                parent[root(i)] = root(j)
    return len({root(i) for i in range(len(points))})


@pytest.mark.parametrize("category,family", FAMILIES)
def test_part_counts_labels_and_sizes(category, family):
    for seed in SEEDS:
        shape = generate_raw_shape(category, np.random.default_rng(seed), family)
        assert (shape.category, shape.family) == (category, family)
        assert 2 <= len(shape.parts) <= 20
        for part in shape.parts:
            assert part.label and isinstance(part.label, str)
            assert part.transform.shape == (4, 4) and part.transform.dtype == np.float64
            # Light meshes for the viewer; lathe-turned legs, rounded boxes and curved shades need up to ~900.
            assert len(part.template.faces) < 1000


@pytest.mark.parametrize("category,family", FAMILIES)
def test_copies_share_template_and_transforms_are_rigid(category, family):
    for seed in SEEDS:
        shape = generate_raw_shape(category, np.random.default_rng(seed), family)
        by_key = {}
        for part in shape.parts:
            by_key.setdefault(part.template_key, []).append(part)
            r = part.transform[:3, :3]
            np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
            assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
            np.testing.assert_allclose(part.transform[3], [0, 0, 0, 1])
        for parts in by_key.values():
            assert all(p.template is parts[0].template for p in parts)
        # Distinct keys mean distinct template objects.
        assert len({id(ps[0].template) for ps in by_key.values()}) == len(by_key)


def test_every_family_has_repeated_parts_somewhere():
    for category, family in FAMILIES:
        shapes = [generate_raw_shape(category, np.random.default_rng(s), family) for s in range(6)]
        assert any(len({p.template_key for p in s.parts}) < len(s.parts) for s in shapes), family


@pytest.mark.parametrize("category,family", FAMILIES)
def test_deterministic(category, family):
    a = generate_raw_shape(category, np.random.default_rng(7), family)
    b = generate_raw_shape(category, np.random.default_rng(7), family)
    assert [p.label for p in a.parts] == [p.label for p in b.parts]
    assert [p.template_key for p in a.parts] == [p.template_key for p in b.parts]
    for pa, pb in zip(a.parts, b.parts):
        np.testing.assert_array_equal(pa.template.vertices, pb.template.vertices)
        np.testing.assert_array_equal(pa.template.faces, pb.template.faces)
        np.testing.assert_array_equal(pa.transform, pb.transform)


def test_random_family_is_deterministic_and_valid():
    for category in CATEGORIES:
        a = generate_raw_shape(category, np.random.default_rng(3))
        b = generate_raw_shape(category, np.random.default_rng(3))
        assert a.family == b.family and a.family in families(category)


@pytest.mark.parametrize("category", CATEGORIES)
def test_random_families_are_drawn_in_proportion_to_their_weights(category):
    rng = np.random.default_rng(0)
    n = 6000
    names = [choose_family(category, rng) for _ in range(n)]
    weights = family_weights(category)
    assert sum(weights.values()) == pytest.approx(1.0)
    for name, p in weights.items():
        assert REGISTRY[category][name].weight > 0
        share = names.count(name) / n
        assert abs(share - p) < 4 * np.sqrt(p * (1 - p) / n), (name, share, p)


def test_registry_lists_every_family_once_per_category():
    for category in CATEGORIES:
        assert families(category) == tuple(REGISTRY[category])
        assert all(isinstance(f, Family) and f.name == name for name, f in REGISTRY[category].items())
    assert {"shell", "folding", "ladder_back", "bar_stool", "club"} <= set(families("chair"))
    assert {"coffee", "side"} <= set(families("table"))
    assert {"chandelier", "gooseneck", "globe_lamp", "swing_arm"} <= set(families("lamp"))


def test_excluded_families_are_never_drawn():
    held_out = ("shell", "sled", "cantilever")
    kept = families("chair", exclude=held_out)
    assert set(kept) == set(families("chair")) - set(held_out)
    rng = np.random.default_rng(1)
    assert not {choose_family("chair", rng, exclude=held_out) for _ in range(2000)} & set(held_out)
    assert set(family_weights("chair", exclude=held_out)) == set(kept)
    for seed in range(8):
        assert generate_raw_shape("chair", np.random.default_rng(seed), exclude=held_out).family in kept


def test_excluding_an_unknown_family_or_every_family_raises():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown"):
        families("chair", exclude=("shel",))
    with pytest.raises(ValueError, match="excluded"):
        generate_raw_shape("chair", rng, family="shell", exclude=("shell",))
    with pytest.raises(ValueError, match="every"):
        choose_family("table", rng, exclude=families("table"))


def test_excluding_the_newer_families_draws_as_the_generator_did_before_them():
    """Equal weights draw one integer, the generator's original draw, so with the families added
    later excluded, random-family splits made before them come out the same."""
    newer = ("club", "shell", "folding", "ladder_back", "bar_stool")
    kept = families("chair", exclude=newer)
    assert kept == ("four_leg", "slatted_back", "spindle_back", "armchair", "swivel", "sled", "cantilever", "stool")
    for seed in range(50):
        drawn = choose_family("chair", np.random.default_rng(seed), exclude=newer)
        assert drawn == kept[int(np.random.default_rng(seed).integers(len(kept)))]


@pytest.mark.parametrize("category,family", FAMILIES)
def test_parts_are_closed_non_degenerate_meshes_with_finite_poses(category, family):
    for seed in SEEDS:
        shape = generate_raw_shape(category, np.random.default_rng(seed), family)
        for part in shape.parts:
            mesh = part.template
            assert np.all(np.isfinite(part.transform)) and np.all(np.isfinite(mesh.vertices))
            assert mesh.is_watertight and mesh.is_winding_consistent, (family, part.label)
            assert mesh.volume > 0 and np.ptp(mesh.vertices, axis=0).min() > 1e-3, (family, part.label)


@pytest.mark.parametrize("category,family", FAMILIES)
def test_stands_on_floor_and_parts_are_connected(category, family):
    for seed in SEEDS[:2]:
        shape = generate_raw_shape(category, np.random.default_rng(seed), family)
        min_y = min(_assembled(p)[:, 1].min() for p in shape.parts)
        assert abs(min_y) < 1e-9
        assert _contact_components(shape) == 1, f"{family} seed {seed} has disconnected parts"


def test_unknown_category_or_family_raises():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        generate_raw_shape("sofa", rng)
    with pytest.raises(ValueError):
        generate_raw_shape("chair", rng, family="pedestal")
    with pytest.raises(ValueError):
        families("sofa")


def test_generated_records_leave_excluded_families_out(monkeypatch):
    from scorepa_viz.data import generate

    drawn = []

    def recording(*args, **kwargs):
        raw = generate_raw_shape(*args, **kwargs)
        drawn.append(raw.family)
        return raw

    monkeypatch.setattr(generate, "generate_raw_shape", recording)
    held_out = ("four_leg", "slatted_back", "shell", "folding", "swivel", "stool")
    list(generate.generate_records("chair", 8, seed=11, coarse_p=0.0, exclude_families=held_out, generator="families"))
    assert len(drawn) == 8 and not set(drawn) & set(held_out)
    # Excluding nothing changes nothing: the default split is the same, shape for shape.
    a = generate.generate_record("chair", 11, 0, generator="families")
    b = generate.generate_record("chair", 11, 0, exclude_families=(), generator="families")
    assert np.array_equal(a.part_pcs, b.part_pcs) and np.array_equal(a.part_poses, b.part_poses)

