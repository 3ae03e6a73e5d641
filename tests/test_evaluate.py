"""The evaluation command: Table 1 / Table 2 forms, the JSON it writes, and its errors."""

import json
import subprocess
import sys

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


def run_eval(d, *extra):
    return subprocess.run([sys.executable, "-m", "scorepa_viz.cli", "eval", "--category", "chair",
                           "--checkpoint", str(d / "chair.safetensors"), "--data", str(d / "chair.h5"),
                           "--samples", "2", "--threads", "1", *map(str, extra)],
                          capture_output=True, text=True, timeout=600)


def test_table1_form_writes_every_number_and_the_settings(setup, tmp_path):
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


def test_table2_form_sweeps_the_samplers(setup, tmp_path):
    out = tmp_path / "t2.json"
    r = run_eval(setup, "--sampler-sweep", "--shapes", "1", "--json", out)  # --json: the short spelling
    assert r.returncode == 0, r.stderr[-2000:]
    names = [m["method"] for m in json.loads(out.read_text())["results"]]
    assert names == ["pc-300", "pc-400", "pc-500", "fpc-nodecay-300", "fpc-200", "fpc-250", "fpc-300"]


def test_wrong_category_checkpoint_is_a_clear_error(setup, tmp_path):
    save_checkpoint(tmp_path / "lamp.safetensors", ScoreNet(TINY), {"category": "lamp"})
    r = subprocess.run([sys.executable, "-m", "scorepa_viz.cli", "eval", "--category", "chair", "--checkpoint",
                        str(tmp_path / "lamp.safetensors"), "--data", str(setup / "chair.h5")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "trained on 'lamp'" in r.stderr and "Traceback" not in r.stderr


def test_a_shape_with_more_parts_than_the_model_takes_is_a_clear_error(setup, tmp_path):
    small = ModelConfig(feat_len=16, pointnet_channels=(8,), encoder_points=32, instance_dim=2)
    save_checkpoint(tmp_path / "chair.safetensors", ScoreNet(small), {"category": "chair"})
    r = subprocess.run([sys.executable, "-m", "scorepa_viz.cli", "eval", "--category", "chair", "--checkpoint",
                        str(tmp_path / "chair.safetensors"), "--data", str(setup / "chair.h5")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "the model takes at most 2" in r.stderr and str(setup / "chair.h5") in r.stderr
