"""The evaluation command: Table 1 / Table 2 forms, the JSON it writes, and its errors."""

import json

import pytest

from scorepa_viz.baselines import BGlobal, BGlobalConfig
from scorepa_viz.checkpoint import save_checkpoint
from scorepa_viz.data.generate import generate_records
from scorepa_viz.data.h5format import write_shapes
from scorepa_viz.model import ModelConfig, ScoreNet

TINY = ModelConfig(feat_len=16, pointnet_channels=(8, 16), encoder_points=32)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval")
    write_shapes(d / "chair.h5", generate_records("chair", 2, seed=9), category="chair", split="test")
    save_checkpoint(d / "chair.safetensors", ScoreNet(TINY), {"category": "chair"})
    save_checkpoint(d / "chair_bglobal.safetensors", BGlobal(BGlobalConfig(feat_len=16, pointnet_channels=(8,), encoder_points=32)),
                    {"category": "chair"})
    return d


@pytest.fixture
def run_eval(warm_cli):
    """`scorepa-viz eval` of the tiny checkpoint in `d` on its two chairs, as a process of its own."""
    return lambda d, *extra: warm_cli.run(["eval", "--category", "chair", "--checkpoint", d / "chair.safetensors",
                                           "--data", d / "chair.h5", "--samples", "2", "--threads", "1", *extra],
                                          timeout=600)


@pytest.mark.slow
def test_table1_form_writes_every_number_and_the_settings(run_eval, setup, tmp_path):
    out = tmp_path / "t1.json"
    r = run_eval(setup, "--bglobal-checkpoint", setup / "chair_bglobal.safetensors", "--json-out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    assert [m["method"] for m in res["results"]] == ["fpc-300", "b-global"]
    for m in res["results"]:
        assert {"scd", "pa", "ca", "qds", "wqds", "seconds_per_shape"} <= set(m)
        assert m["scd"] > 0 and 0 <= m["pa"] <= 100 and 0 <= m["ca"] <= 100 and m["seconds_per_shape"] > 0
    assert res["results"][0]["sampler"]["steps"] == 250 and res["results"][0]["sampler"]["final_corrector_steps"] == 50
    assert res["results"][1]["qds"] == 0.0  # one deterministic answer has no diversity
    assert res["settings"]["samples"] == 2 and res["settings"]["shapes"] == 2
    assert "fpc-300" in r.stdout and "b-global" in r.stdout
    # per-sample quality beside Table 1's best of K: in the JSON and in the printed table
    for m in res["results"]:
        assert 0 <= m["pa_mean"] <= m["pa"] and 0 <= m["success"] <= 100 and 0 <= m["shapes_success"] <= 100
        assert set(m["by_parts"]) == {"2-5", "6-9", "10+"}
        assert sum(b["shapes"] for b in m["by_parts"].values()) == 2
    assert "PA/smp" in r.stdout and "success" in r.stdout and "of samples whole" in r.stdout


@pytest.mark.slow
def test_table2_form_sweeps_the_samplers(run_eval, setup, tmp_path):
    out = tmp_path / "t2.json"
    r = run_eval(setup, "--sampler-sweep", "--shapes", "1", "--json", out)  # --json: the short spelling
    assert r.returncode == 0, r.stderr[-2000:]
    names = [m["method"] for m in json.loads(out.read_text())["results"]]
    assert names == ["pc-300", "pc-400", "pc-500", "fpc-nodecay-300", "fpc-200", "fpc-250", "fpc-300"]


def test_wrong_category_checkpoint_is_a_clear_error(setup, tmp_path, warm_cli):
    save_checkpoint(tmp_path / "lamp.safetensors", ScoreNet(TINY), {"category": "lamp"})
    r = warm_cli.run(["eval", "--category", "chair", "--checkpoint", tmp_path / "lamp.safetensors",
                      "--data", setup / "chair.h5"])
    assert r.returncode == 2 and "trained on 'lamp'" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_a_shape_with_more_parts_than_the_model_takes_is_a_clear_error(setup, tmp_path, warm_cli):
    small = ModelConfig(feat_len=16, pointnet_channels=(8,), encoder_points=32, instance_dim=2)
    save_checkpoint(tmp_path / "chair.safetensors", ScoreNet(small), {"category": "chair"})
    r = warm_cli.run(["eval", "--category", "chair", "--checkpoint", tmp_path / "chair.safetensors",
                      "--data", setup / "chair.h5"])
    assert r.returncode == 2 and "the model takes at most 2" in r.stderr and str(setup / "chair.h5") in r.stderr


@pytest.mark.slow
def test_protocol_both_prints_both_tables_and_tags_every_row(run_eval, setup, tmp_path):
    out = tmp_path / "both.json"
    r = run_eval(setup, "--protocol", "both", "--methods", "fpc-300", "--shapes", "1", "--json", out,
                 "--precision", "bf16")
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    assert [(m["method"], m["protocol"]) for m in res["results"]] == [("fpc-300", "ours"), ("fpc-300", "official")]
    official = res["results"][1]
    assert official["official_batch_size"] == 4 and 0 <= official["pa"] <= 100 and official["scd"] >= 0
    assert "protocol: ours" in r.stdout and "protocol: official" in r.stdout
    settings = res["settings"]
    assert settings["protocols"] == ["ours", "official"] and "git_commit" in settings
    assert settings["precision"] == "bf16"
    assert settings["data"] == "chair.h5" and settings["checkpoint"] == "chair.safetensors"  # outside the project: names only
    assert not any(isinstance(v, str) and v.startswith("/") for v in settings.values())


@pytest.mark.slow
def test_predictions_out_holds_every_sample_in_the_dataset_order_and_rescores_to_the_table(run_eval, setup, tmp_path):
    import hashlib

    import h5py
    import torch

    from scorepa_viz.data.dataset import collate
    from scorepa_viz.data.h5format import ShapeFile
    from scorepa_viz.metrics_official import OfficialTotals, official_batch_metrics

    preds, out = tmp_path / "sub" / "preds.h5", tmp_path / "p.json"
    r = run_eval(setup, "--protocol", "official", "--methods", "fpc-300", "--seed", "3",
                 "--predictions-out", preds, "--json-out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert [p.name for p in preds.parent.iterdir()] == ["preds.h5"]  # no temp file left behind
    row = json.loads(out.read_text())["results"][0]
    data = ShapeFile(setup / "chair.h5", load_meshes=False)
    totals, gen = OfficialTotals(), torch.Generator().manual_seed(3 + 2)
    with h5py.File(preds, "r") as f:
        assert f.attrs["seed"] == 3 and f.attrs["category"] == "chair"
        assert f.attrs["checkpoint_sha256"] == hashlib.sha256((setup / "chair.safetensors").read_bytes()).hexdigest()
        g = f["fpc-300"]
        assert json.loads(g.attrs["sampler"])["steps"] == 250 and g.attrs["samples"] == 2
        assert sorted(g.keys()) == sorted(data.keys)
        for i in range(len(data)):
            rec = data[i]
            poses = torch.from_numpy(g[rec.shape_id][()])
            assert poses.shape == (2, rec.num_parts, 7)
            b = collate([rec])
            totals.add(official_batch_metrics(b.part_pcs, b.poses7, b.valid, b.geo_part_ids, b.contact_points,
                                              poses[:, None], gen))
    s = totals.summary()
    # Only poses in the dataset's part order score the same as the table.
    for key in ("scd", "pa", "ca", "qds", "wqds"):
        assert s[key] == pytest.approx(row[key], rel=1e-6, abs=1e-12)
