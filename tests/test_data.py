"""Processing into the DGL conventions, the HDF5 format, the DGL reader, collate, and bad input."""

import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch
import trimesh

from scorepa_viz.data.dataset import collate, instance_one_hot, stretch_shapes
from scorepa_viz.data.dgl import DGLError, iter_dgl_split
from scorepa_viz.data.generate import generate_record, generate_records
from scorepa_viz.data.h5format import DatasetError, ShapeFile, write_shapes
from scorepa_viz.data.process import CONTACT_SQ_THRESHOLD, assembled_points, process_raw_shape
from scorepa_viz.data.synthetic import CATEGORIES, families, generate_raw_shape


@pytest.fixture(scope="module")
def records():
    return {c: list(generate_records(c, 6, seed=3)) for c in CATEGORIES}


@pytest.mark.slow
def test_every_shape_reassembles_exactly_from_canonical_parts_and_poses():
    for category in CATEGORIES:
        for i, family in enumerate(families(category)):
            raw = generate_raw_shape(category, np.random.default_rng(i), family=family)
            rec = process_raw_shape(raw, "s", seed=i)
            # The canonical mesh placed by its pose must coincide with the raw part placed by its transform.
            world = [trimesh.transform_points(p.template.vertices, p.transform) for p in raw.parts]
            allv = np.concatenate(world)
            centre = (allv.min(0) + allv.max(0)) / 2
            extents = max(trimesh.bounds.oriented_bounds(p.template)[1].max() for p in raw.parts)
            for (v, _), pose, w in zip(rec.meshes, rec.part_poses, world):
                placed = assembled_points(v[None], pose[None])[0]
                assert np.allclose(placed, (w - centre) / extents, atol=1e-5), (category, family)


@pytest.mark.slow
def test_canonical_frames_are_centred_oriented_boxes_and_scale_is_unit(records):
    for recs in records.values():
        for rec in recs:
            ext_max = 0.0
            for v, _ in rec.meshes:
                lo, hi = v.min(0), v.max(0)
                assert np.allclose((lo + hi) / 2, 0, atol=1e-5)  # centred at the box centre
                ext_max = max(ext_max, float((hi - lo).max()))
            assert abs(ext_max - 1.0) < 1e-5
            q = rec.part_poses[:, 3:]
            assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-5)


def test_shapes_stand_upright_with_y_up(records):
    for recs in records.values():
        for rec in recs:
            world = assembled_points(rec.part_pcs, rec.part_poses).reshape(-1, 3)
            extent = world.max(0) - world.min(0)
            assert np.all(np.isfinite(world))
            assert extent[1] > 0.3  # furniture has height


def test_equivalent_parts_are_identical_up_to_their_pose_or_mirror_images(records):
    """Copies of one template are identical; other parts share a geo id by DGL's criterion, the same
    label and box sizes within 10 % (merged mirror sides that no rotation maps onto each other, say)."""
    n_groups = n_identical = 0
    for recs in records.values():
        for rec in recs:
            for g in np.unique(rec.geo_part_ids):
                idx = np.nonzero(rec.geo_part_ids == g)[0]
                for i in idx[1:]:
                    n_groups += 1
                    assert rec.labels[i] == rec.labels[idx[0]]
                    if np.array_equal(rec.part_pcs[i], rec.part_pcs[idx[0]]):
                        n_identical += 1
                        assert np.array_equal(rec.meshes[i][0], rec.meshes[idx[0]][0])
                        continue
                    # Otherwise DGL's criterion: the same label and box sizes within 10 %.
                    e_i, e_0 = (np.sort(np.ptp(rec.part_pcs[j], axis=0)) for j in (i, idx[0]))
                    assert np.all(np.abs(e_i - e_0) <= 0.1 * e_0 + 0.01)
    assert n_groups > 10 and n_identical > 10  # the generator really repeats parts


@pytest.mark.slow
def test_contact_flags_agree_with_a_brute_force_check(records):
    for recs in records.values():
        for rec in recs[:3]:
            world = assembled_points(rec.part_pcs.astype(np.float64), rec.part_poses.astype(np.float64))
            P = rec.num_parts
            # every pairwise distance by differences (no |a|^2 + |b|^2 - 2ab shortcut), in C++ rather than numpy
            pts = torch.from_numpy(np.ascontiguousarray(world))
            for i in range(P):
                dist = torch.cdist(pts[i].expand(P, -1, -1), pts, compute_mode="donot_use_mm_for_euclid_dist")  # (P, N, N)
                nearest = (dist.flatten(1).amin(1) ** 2).numpy()  # (P,) squared distance from part i to each part
                for j in range(P):
                    if i == j:
                        assert rec.contact_points[i, j, 0] == 0
                        continue
                    d2 = nearest[j]
                    assert rec.contact_points[i, j, 0] == float(d2 < CONTACT_SQ_THRESHOLD), (rec.shape_id, i, j)
                    if rec.contact_points[i, j, 0]:
                        # The stored points (in each part's own frame) are the closest pair.
                        pi = assembled_points(rec.contact_points[i, j, None, 1:][None], rec.part_poses[i][None])[0, 0]
                        pj = assembled_points(rec.contact_points[j, i, None, 1:][None], rec.part_poses[j][None])[0, 0]
                        assert abs(((pi - pj) ** 2).sum() - d2) < 1e-6


def test_generation_is_deterministic():
    a, b = generate_record("lamp", 5, 2), generate_record("lamp", 5, 2)
    assert np.array_equal(a.part_pcs, b.part_pcs) and np.array_equal(a.part_poses, b.part_poses)
    c = generate_record("lamp", 5, 3)
    assert a.part_pcs.shape != c.part_pcs.shape or not np.array_equal(a.part_pcs, c.part_pcs)


def test_hdf5_round_trip(tmp_path, records):
    path = tmp_path / "chair.h5"
    write_shapes(path, records["chair"], category="chair", split="test")
    f = ShapeFile(path, category="chair")
    assert len(f) == len(records["chair"])
    by_id = {r.shape_id: r for r in records["chair"]}
    for rec in f:
        orig = by_id[rec.shape_id]
        for name in ("part_pcs", "part_poses", "geo_part_ids", "contact_points"):
            assert np.array_equal(getattr(rec, name), getattr(orig, name)), name
        assert rec.labels == orig.labels
        for (v, fa), (v0, f0) in zip(rec.meshes, orig.meshes):
            assert np.array_equal(v, v0) and np.array_equal(fa, f0)
    with h5py.File(path) as h:
        g = h[records["chair"][0].shape_id]
        assert g["part_pcs"].dtype == np.float32 and g["part_pcs"].shape[1:] == (1000, 3)
        assert g["part_poses"].shape[1] == 7 and g["geo_part_ids"].dtype == np.int32
        assert g.attrs["category"] == "chair"


def test_missing_contact_points_are_computed_on_read(tmp_path, records):
    path = tmp_path / "c.h5"
    write_shapes(path, records["table"][:2], category="table", split="test")
    with h5py.File(path, "a") as h:
        for k in h.keys():
            del h[k]["contact_points"]
    for rec, orig in zip(ShapeFile(path), sorted(records["table"][:2], key=lambda r: r.shape_id)):
        assert np.array_equal(rec.contact_points, orig.contact_points)


def write_dgl_fixture(root, records):
    """The real DGL layout: pickled .npy files, same keys and dtypes as the prepared PartNet data."""
    (root / "shape_data").mkdir(parents=True)
    (root / "contact_points").mkdir()
    ids = np.array([1000 + i for i in range(len(records))])
    np.save(root / "Chair.val.npy", ids)
    for sid, rec in zip(ids, records):
        data = {"part_pcs": rec.part_pcs.astype(np.float32), "part_poses": rec.part_poses.astype(np.float32),
                "geo_part_ids": rec.geo_part_ids.astype(np.int64), "part_ids": np.arange(rec.num_parts),
                "sym": np.zeros((rec.num_parts, 3), dtype=np.float32)}
        np.save(root / "shape_data" / f"{sid}_level3.npy", np.array(data, dtype=object), allow_pickle=True)
        np.save(root / "contact_points" / f"pairs_with_contact_points_{sid}_level3.npy", rec.contact_points)
    return ids


def test_dgl_fixture_converts_to_the_same_arrays(tmp_path, records):
    root = tmp_path / "prepared"
    write_dgl_fixture(root, records["chair"][:3])
    out = tmp_path / "dgl.h5"
    r = subprocess.run([sys.executable, "-m", "scorepa_viz", "data", "convert-dgl", "--root", str(root),
                        "--category", "Chair", "--split", "val", "--out", str(out), "--trust-pickle"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = list(ShapeFile(out, category="chair"))
    assert len(got) == 3
    for rec, orig in zip(sorted(got, key=lambda x: int(x.shape_id)), records["chair"][:3]):
        for name in ("part_pcs", "part_poses", "geo_part_ids", "contact_points"):
            assert np.array_equal(getattr(rec, name), getattr(orig, name)), name


def test_dgl_reader_refuses_pickles_without_the_trust_flag(tmp_path, records):
    root = tmp_path / "prepared"
    write_dgl_fixture(root, records["chair"][:1])
    with pytest.raises(DGLError, match="pickle"):
        list(iter_dgl_split(root, "Chair", "val", trust_pickle=False))


def test_collate_pads_shuffles_and_builds_instance_labels(records):
    recs = records["chair"][:4]
    gen = torch.Generator().manual_seed(0)
    b = collate(recs, shuffle=True, generator=gen)
    P = max(r.num_parts for r in recs)
    assert b.part_pcs.shape == (4, P, 1000, 3) and b.poses6.shape == (4, P, 6) and b.instance.shape == (4, P, 20)
    for k, r in enumerate(recs):
        n = r.num_parts
        assert b.valid[k, :n].all() and not b.valid[k, n:].any()
        order = b.order[k, :n].numpy()
        assert sorted(order.tolist()) == list(range(n))
        assert np.array_equal(b.poses7[k, :n].numpy(), r.part_poses[order])
        assert np.array_equal(b.part_pcs[k, :n].numpy(), r.part_pcs[order])
        assert torch.all(b.instance[k, n:] == 0)
        geo = r.geo_part_ids[order]
        shared = np.array([np.sum(geo == g) > 1 for g in geo])
        assert torch.all(b.instance[k, :n].sum(-1) == torch.from_numpy(shared).float())
    assert any((b.order[k, : r.num_parts] != torch.arange(r.num_parts)).any() for k, r in enumerate(recs))


def test_instance_one_hot_counts_within_each_group():
    oh = instance_one_hot(np.array([3, 1, 3, 3, 1, 0]))
    assert oh.argmax(1).tolist()[:5] == [0, 0, 1, 2, 1]


def test_instance_one_hot_leaves_a_part_without_equivalents_all_zero():
    oh = instance_one_hot(np.array([3, 1, 3, 0]))
    assert oh[1].sum() == 0 and oh[3].sum() == 0 and oh[0, 0] == 1 and oh[2, 1] == 1


# -- bad input: one clear line, non-zero exit ---------------------------------------------------
@pytest.fixture
def run_cli(warm_cli):
    """`scorepa-viz ARGS` as a process of its own, forked from an interpreter that has imported it."""
    return lambda *args: warm_cli.run(args)


def assert_one_line_error(r, needle):
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_missing_file_is_a_clear_error(run_cli, tmp_path):
    assert_one_line_error(run_cli("data", "preview", "--file", tmp_path / "nope.h5", "--out", tmp_path / "g.png"), "no such dataset file")


def test_corrupt_file_is_a_clear_error(run_cli, tmp_path, records):
    path = tmp_path / "c.h5"
    write_shapes(path, records["chair"][:2], category="chair", split="test")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    assert_one_line_error(run_cli("data", "preview", "--file", path, "--out", tmp_path / "g.png"), "corrupt")


def test_wrong_category_is_a_clear_error(tmp_path, records):
    path = tmp_path / "c.h5"
    write_shapes(path, records["chair"][:1], category="chair", split="test")
    with pytest.raises(DatasetError, match="'chair' shapes, but 'lamp'"):
        ShapeFile(path, category="lamp")


@pytest.mark.parametrize("problem", ["zero_parts", "too_many_parts", "nan"])
def test_bad_shapes_are_clear_errors(run_cli, tmp_path, records, problem):
    rec = records["chair"][0]
    path = tmp_path / "bad.h5"
    write_shapes(path, [rec], category="chair", split="test")
    with h5py.File(path, "a") as h:
        g = h[rec.shape_id]
        if problem == "nan":
            pcs = g["part_pcs"][()]
            pcs[0, 0, 0] = np.nan
            g["part_pcs"][...] = pcs
        else:
            n = 0 if problem == "zero_parts" else 21
            for name in ("part_pcs", "part_poses", "geo_part_ids", "contact_points"):
                del g[name]
            g["part_pcs"] = np.zeros((n, 1000, 3), np.float32)
            g["part_poses"] = np.tile(np.array([0, 0, 0, 1, 0, 0, 0], np.float32), (n, 1))
            g["geo_part_ids"] = np.zeros(n, np.int32)
            g["contact_points"] = np.zeros((n, n, 4), np.float32)
    needle = {"zero_parts": "has 0 parts", "too_many_parts": "has 21 parts", "nan": "NaN"}[problem]
    with pytest.raises(DatasetError, match=needle):
        ShapeFile(path)[0]
    assert_one_line_error(run_cli("data", "preview", "--file", path, "--out", tmp_path / "g.png"), needle)


def test_a_stretched_training_shape_assembles_into_the_stretched_truth(records):
    """stretch_shapes keeps the labels true: the new clouds placed by the new poses are the old
    assembly scaled per axis, rotations unchanged, and padding stays zero."""
    batch = collate(records["chair"][:3] + records["lamp"][:1])
    out = stretch_shapes(batch, 0.2, torch.Generator().manual_seed(0))
    assert torch.equal(out.poses6[..., 3:], batch.poses6[..., 3:])
    for b in range(4):
        n = int(batch.valid[b].sum())
        before = assembled_points(batch.part_pcs[b, :n].double().numpy(), batch.poses7[b, :n].double().numpy())
        after = assembled_points(out.part_pcs[b, :n].double().numpy(), out.poses7[b, :n].double().numpy())
        scale = after.reshape(-1, 3).std(0) / before.reshape(-1, 3).std(0)
        assert np.allclose(after, before * scale, atol=1e-4)
        assert np.all(np.abs(np.log(scale)) <= 0.2 + 1e-4) and np.ptp(scale) > 1e-3
        assert torch.all(out.part_pcs[b, n:] == 0)
