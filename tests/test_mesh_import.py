"""`scorepa-viz data import-mesh`: your own part meshes (GLB, GLTF, OBJ, PLY) reassemble into the source shape."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scorepa_viz.cli import main
from scorepa_viz.data.h5format import ShapeFile
from scorepa_viz.data.mesh_import import MeshImportError, import_mesh_file, part_label, unit_scale
from scorepa_viz.data.process import assembled_points

Z_UP_TO_Y_UP = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])


def _translate(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def chair_scene() -> trimesh.Scene:
    """A 7-part chair in metres, +y up: geometry at the origin placed by node transforms; the legs share one mesh."""
    s = trimesh.Scene()
    s.add_geometry(trimesh.creation.box(extents=[1.0, 0.1, 0.9]), node_name="seat", geom_name="seat",
                   transform=_translate(0, 0.5, 0))
    tilt = trimesh.transformations.rotation_matrix(np.radians(-10), [1, 0, 0])
    s.add_geometry(trimesh.creation.box(extents=[0.9, 0.8, 0.08]), node_name="back", geom_name="back",
                   transform=_translate(0, 0.97, -0.42) @ tilt)
    s.add_geometry(trimesh.creation.box(extents=[0.08, 0.45, 0.08]), node_name="leg.001", geom_name="leg",
                   transform=_translate(0.4, 0.225, 0.35))
    for i, (x, z) in enumerate([(-0.4, 0.35), (0.4, -0.35), (-0.4, -0.35)], start=2):
        s.graph.update(frame_to=f"leg.00{i}", frame_from=s.graph.base_frame, matrix=_translate(x, 0.225, z),
                       geometry="leg")
    along_x = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    s.add_geometry(trimesh.creation.cylinder(radius=0.02, height=0.72, sections=16), node_name="rail",
                   geom_name="rail", transform=_translate(0, 0.15, 0.35) @ along_x)
    return s


def world_parts(scene: trimesh.Scene) -> list[tuple[str, trimesh.Trimesh]]:
    out = []
    for node in scene.graph.nodes_geometry:
        m, g = scene.graph[node]
        out.append((node, scene.geometry[g].copy().apply_transform(m)))
    return out


def write_obj(path: Path, parts, directive: str) -> Path:
    """One `g` group or `o` object per part."""
    lines, offset = [], 1
    for name, mesh in parts:
        lines.append(f"{directive} {name}")
        lines += [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in mesh.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in mesh.faces]
        offset += len(mesh.vertices)
    path.write_text("\n".join(lines) + "\n")
    return path


def export(scene: trimesh.Scene, tmp: Path, kind: str) -> tuple[Path, list[str]]:
    """The chair in one format -> (file, extra CLI flags)."""
    if kind == "glb":
        scene.export(tmp / "chair.glb")
        return tmp / "chair.glb", []
    if kind == "gltf":  # the .gltf JSON beside its .bin buffers
        for name, data in scene.export(file_type="gltf").items():
            (tmp / name).write_bytes(data)
        return tmp / "model.gltf", []
    if kind in ("obj-groups", "obj-objects"):
        return write_obj(tmp / f"{kind}.obj", world_parts(scene), "g" if kind == "obj-groups" else "o"), []
    if kind == "ply":  # one welded mesh; the parts are its connected components
        trimesh.util.concatenate([m for _, m in world_parts(scene)]).export(tmp / "chair.ply")
        return tmp / "chair.ply", ["--split-connected"]
    if kind == "glb-z-up-cm":
        zup = scene.copy()
        zup.apply_transform(np.linalg.inv(Z_UP_TO_Y_UP))
        zup.apply_scale(100.0)
        zup.export(tmp / "chair_zup.glb")
        return tmp / "chair_zup.glb", ["--up", "z", "--units", "cm"]
    raise AssertionError(kind)


def normalised_source(scene: trimesh.Scene):
    """The source parts scaled and centred as process does: max part box extent 1, centre of the bounds at 0."""
    parts = world_parts(scene)
    allv = np.concatenate([m.vertices for _, m in parts])
    centre = (allv.min(0) + allv.max(0)) / 2
    scale = 1.0 / max(trimesh.bounds.oriented_bounds(m)[1].max() for _, m in parts)
    return [(n, m.copy().apply_translation(-centre).apply_scale(scale)) for n, m in parts]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    env.pop("SCOREPA_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "scorepa_viz", "data", "import-mesh", *args],
                          capture_output=True, text=True, timeout=120, env=env)


# -------------------------------------------------------------------------------- reassembly


@pytest.mark.parametrize("kind", ["glb", "gltf", "obj-groups", "obj-objects", "ply", "glb-z-up-cm"])
def test_imported_parts_reassemble_into_the_source_shape(tmp_path, kind):
    scene = chair_scene()
    file, flags = export(scene, tmp_path, kind)
    out = tmp_path / "mine.h5"
    assert main(["data", "import-mesh", str(file), "--category", "chair", "--out", str(out), *flags]) == 0
    (rec,) = list(ShapeFile(out, category="chair"))
    source = normalised_source(scene)
    assert rec.num_parts == len(source) == 7

    # The canonical meshes placed by their poses span exactly the normalised source bounds.
    placed = np.concatenate([assembled_points(v[None], p[None])[0] for (v, _), p in zip(rec.meshes, rec.part_poses)])
    src_v = np.concatenate([m.vertices for _, m in source])
    assert np.allclose(placed.min(0), src_v.min(0), atol=1e-4) and np.allclose(placed.max(0), src_v.max(0), atol=1e-4)

    # Chamfer between the assembled clouds and points sampled on the source.
    pts = assembled_points(rec.part_pcs, rec.part_poses).reshape(-1, 3)
    src_pts = trimesh.util.concatenate([m for _, m in source]).sample(20000, seed=0)
    d_imp, _ = cKDTree(src_pts).query(pts)
    d_src, _ = cKDTree(pts).query(src_pts)
    assert d_imp.mean() + d_src.mean() < 0.03
    assert d_imp.max() < 0.03  # every imported point lies on the source surface: no part misplaced

    # Each part sits where its source part sits (surface centroids), under its own label.
    for pc, pose, label in zip(rec.part_pcs, rec.part_poses, rec.labels):
        centroid = assembled_points(pc[None], pose[None])[0].mean(0)
        nearest = min(source, key=lambda nm: np.linalg.norm(nm[1].triangles_center.T @ nm[1].area_faces / nm[1].area - centroid))
        m = nearest[1]
        assert np.linalg.norm(m.triangles_center.T @ m.area_faces / m.area - centroid) < 0.02
        if kind != "ply":
            assert label == part_label(nearest[0], file)


def test_labels_drop_copy_numbers_so_the_four_legs_share_a_geo_id(tmp_path):
    file, _ = export(chair_scene(), tmp_path, "glb")
    rec = import_mesh_file(file, "chair", "chair", seed=0)
    assert sorted(rec.labels) == ["back", "leg", "leg", "leg", "leg", "rail", "seat"]
    legs = {int(g) for g, lab in zip(rec.geo_part_ids, rec.labels) if lab == "leg"}
    assert len(legs) == 1 and len(set(rec.geo_part_ids.tolist())) == 4


def test_split_connected_parts_of_a_nameless_mesh_are_labelled_part(tmp_path):
    file, _ = export(chair_scene(), tmp_path, "ply")
    rec = import_mesh_file(file, "chair", "chair", split_connected=True)
    assert rec.labels == ["part"] * 7


@pytest.mark.slow
def test_the_cli_writes_one_shape_per_file_that_shape_file_opens(tmp_path):
    scene = chair_scene()
    glb, _ = export(scene, tmp_path, "glb")
    obj, _ = export(scene, tmp_path, "obj-groups")
    out = tmp_path / "mine.h5"
    r = run_cli(str(glb), str(obj), "--category", "chair", "--out", str(out), "--seed", "3")
    assert r.returncode == 0, r.stderr
    f = ShapeFile(out, category="chair")
    assert len(f) == 2 and f.keys == ["chair", "obj-groups"]
    assert f.part_counts() == [7, 7]
    assert f.attrs["source"] == "mesh-import"


def test_unit_scale_reads_units_and_refuses_a_bad_scale():
    assert unit_scale("cm") == 0.01 and unit_scale("in") == 0.0254 and unit_scale("mm", scale=2.0) == 2.0
    with pytest.raises(MeshImportError):
        unit_scale(scale=0.0)


# -------------------------------------------------------------------------------- refusals


def _boxes(n: int) -> trimesh.Scene:
    s = trimesh.Scene()
    for i in range(n):
        s.add_geometry(trimesh.creation.box(extents=[0.2, 0.2, 0.2]), node_name=f"slat_{i}",
                       transform=_translate(0.3 * i, 0, 0))
    return s


def _bad_file(tmp: Path, case: str) -> Path:
    if case == "unreadable":
        (tmp / "broken.glb").write_bytes(b"glTF\x02\x00\x00\x00 this is not a binary glTF")
        return tmp / "broken.glb"
    if case == "no-parts":
        (tmp / "nothing.obj").write_text("# an OBJ with no faces at all\n")
        return tmp / "nothing.obj"
    if case == "one-part":
        _boxes(1).export(tmp / "single.glb")
        return tmp / "single.glb"
    if case == "too-many-parts":
        _boxes(21).export(tmp / "crowd.glb")
        return tmp / "crowd.glb"
    if case == "degenerate-part":
        s = _boxes(2)
        s.add_geometry(trimesh.Trimesh([[0, 1, 0], [1, 1, 0], [2, 1, 0]], [[0, 1, 2]], process=False),
                       node_name="flatline")
        s.export(tmp / "degenerate.glb")
        return tmp / "degenerate.glb"
    if case == "empty-part":  # vertices and no faces: a point cloud
        (tmp / "points.ply").write_bytes(trimesh.PointCloud(np.random.default_rng(0).random((30, 3))).export(file_type="ply"))
        return tmp / "points.ply"
    if case == "unsupported-type":
        _boxes(2).export(tmp / "chair.stl")
        return tmp / "chair.stl"
    if case == "missing":
        return tmp / "not_there.glb"
    raise AssertionError(case)


BAD_CASES = {  # case -> words the one-line error must contain besides the file name
    "unreadable": ["can't read"],
    "no-parts": ["no part"],
    "one-part": ["1 part", "slat"],
    "too-many-parts": ["21 parts"],
    "degenerate-part": ["'flatline'", "degenerate"],
    "empty-part": ["empty"],
    "unsupported-type": ["unsupported"],
    "missing": ["no such file"],
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_a_bad_file_is_refused_with_one_line_naming_it_and_exit_2(tmp_path, capsys, case):
    file = _bad_file(tmp_path, case)
    out = tmp_path / "x.h5"
    assert main(["data", "import-mesh", str(file), "--category", "chair", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert str(file) in err
    for word in BAD_CASES[case]:
        assert word in err, err
    assert not out.exists()


def test_the_installed_command_exits_2_with_one_line_on_stderr(tmp_path):
    """The same refusals through a real process (two at once: each pays the torch import)."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    env.pop("SCOREPA_DEBUG", None)
    files = [_bad_file(tmp_path, "unreadable"), _bad_file(tmp_path, "degenerate-part")]
    procs = [subprocess.Popen([sys.executable, "-m", "scorepa_viz", "data", "import-mesh", str(f),
                               "--category", "chair", "--out", str(tmp_path / "x.h5")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for f in files]
    for f, p in zip(files, procs):
        _, err = p.communicate(timeout=120)
        assert p.returncode == 2, err
        assert len(err.strip().splitlines()) == 1 and str(f) in err, err


def test_scale_and_units_together_are_refused(tmp_path, capsys):
    file, _ = export(chair_scene(), tmp_path, "glb")
    argv = ["data", "import-mesh", str(file), "--category", "chair", "--out", str(tmp_path / "x.h5")]
    assert main([*argv, "--scale", "2", "--units", "cm"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--scale" in err
