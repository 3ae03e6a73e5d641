"""Checkpoints: the JSON config is checked against a schema, and against the weights file's header,
before anything is allocated; saving is atomic for the pair of files."""

from __future__ import annotations

import json
import math
import resource
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from scorepa_viz.baselines import BGlobal, BGlobalConfig
from scorepa_viz.checkpoint import (CheckpointError, header_shapes, load_checkpoint, read_meta, save_checkpoint,
                                    sidecar, update_checkpoint_meta)
from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.paths import CHECKPOINT_DIR

TINY = ModelConfig(feat_len=16, pointnet_channels=(8, 16), encoder_points=32)


@pytest.fixture
def ckpt(tmp_path) -> Path:
    path = tmp_path / "chair.safetensors"
    save_checkpoint(path, ScoreNet(TINY), {"category": "chair"})
    return path


def edit_json(path: Path, edit) -> None:
    meta = json.loads(sidecar(path).read_text())
    sidecar(path).write_text(json.dumps(edit(meta)))


def put(*keys_and_value):
    *keys, value = keys_and_value

    def edit(meta):
        d = meta
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
        return meta
    return edit


def drop(*keys):
    def edit(meta):
        d = meta
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]
        return meta
    return edit


@pytest.mark.parametrize("edit,needle", [
    (lambda m: [1, 2, 3], "holds a JSON list"),
    (lambda m: "chair", "holds a JSON str"),
    (put("sde", "sigma", "x"), 'sde.sigma must be a number > 1, got "x"'),
    (put("sde", "sigma", -1), "sde.sigma must be a number > 1, got -1"),
    (put("sde", "sigma", 1), "sde.sigma must be a number > 1"),
    (put("sde", "sigma", math.nan), "sde.sigma must be a number > 1, got nan"),
    (put("sde", "T", 0), "sde.T must be a number > 0"),
    (put("sde", "beta", 2), "unknown sde field(s) beta"),
    (put("sde", [25]), "'sde' must be an object"),
    (put("model", "feat_len", "abc"), "model.feat_len must be an integer"),
    (put("model", "feat_len", 17), "model.feat_len must be even"),
    (put("model", "feat_len", 16.0), "model.feat_len must be an integer"),
    (put("model", "feat_len", 10**9), "model.feat_len must be an integer in [2, 65536]"),
    (put("model", "encoder_points", True), "model.encoder_points must be an integer"),
    (put("model", "instance_dim", 0), "model.instance_dim must be an integer in [1, "),
    (put("model", "pointnet_channels", "abc"), "model.pointnet_channels must be a list"),
    (put("model", "pointnet_channels", []), "model.pointnet_channels must be a list"),
    (put("model", "pointnet_channels", [8, -16]), "model.pointnet_channels must be a list"),
    (put("model", "pointnet_channels", [8] * 1000), "model.pointnet_channels must be a list"),
    (put("model", "fourier_scale", math.inf), "model.fourier_scale must be a number > 0"),
    (put("model", "graph", "knn"), "model.graph must be one of official, self-loops"),
    (put("model", "dropout", 0.1), "unknown score model field(s) dropout"),
    (drop("model", "feat_len"), "model config lacks feat_len"),
    (put("model", [1, 2]), "'model' must be an object"),
    (put("kind", "gan"), "unknown checkpoint kind 'gan'"),
    (put("category", 3), "category must be a string"),
])
def test_a_config_outside_the_schema_is_a_one_line_error(ckpt, edit, needle):
    edit_json(ckpt, edit)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(ckpt)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_config_larger_than_its_weights_is_refused_before_allocating(ckpt):
    # feat_len 60000 with the shipped encoder would be ~14 GB; the header says 16, so nothing is built.
    edit_json(ckpt, put("model", "feat_len", 60000))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(CheckpointError, match=r"has shape \[16, 16\], the config's architecture needs \[60000, 16\]"):
        load_checkpoint(ckpt)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 200, f"peak memory grew by {grown_mb:.0f} MB"


def test_weights_of_another_architecture_are_named_from_the_header(ckpt, tmp_path):
    other = tmp_path / "bg.safetensors"
    save_checkpoint(other, BGlobal(BGlobalConfig(feat_len=16, pointnet_channels=(8, 16), encoder_points=32)), {})
    shutil.copy(other, ckpt)  # B-Global weights under a score config
    with pytest.raises(CheckpointError, match="weights don't match the score architecture"):
        load_checkpoint(ckpt)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_weights_are_a_one_line_error(ckpt, bad):
    tensors = load_file(ckpt)
    name = sorted(k for k, v in tensors.items() if v.is_floating_point())[3]
    tensors[name].view(-1)[0] = bad
    save_file(tensors, ckpt)
    with pytest.raises(CheckpointError, match=f"weight {name} holds NaN or infinite values"):
        load_checkpoint(ckpt)


def test_a_json_that_is_not_text_is_a_one_line_error(ckpt):
    sidecar(ckpt).write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        read_meta(ckpt)


def test_a_garbage_weights_header_is_a_one_line_error(ckpt):
    ckpt.write_bytes((10**12).to_bytes(8, "little") + b"{}")  # a header length past the end of the file
    with pytest.raises(CheckpointError, match="can't read the weights"):
        load_checkpoint(ckpt)


def test_the_shipped_checkpoints_satisfy_the_schema():
    shipped = sorted(CHECKPOINT_DIR.glob("*.safetensors"))
    assert shipped
    for path in shipped:
        loaded = load_checkpoint(path)
        assert loaded.model.training is False


def test_the_header_gives_shapes_without_loading(ckpt):
    shapes = header_shapes(ckpt)
    assert shapes == {k: list(v.shape) for k, v in ScoreNet(TINY).state_dict().items()}


def test_a_failed_save_keeps_the_previous_checkpoint_pair(ckpt, monkeypatch):
    before = ckpt.read_bytes(), sidecar(ckpt).read_text()
    import scorepa_viz.checkpoint as module

    def broken_save(tensors, path):
        Path(path).write_bytes(b"half")
        raise RuntimeError("disk went away")

    monkeypatch.setattr(module, "save_file", broken_save)
    wider = ScoreNet(ModelConfig(feat_len=32, pointnet_channels=(8, 16), encoder_points=32))
    with pytest.raises(RuntimeError, match="disk went away"):
        save_checkpoint(ckpt, wider, {"category": "chair"})
    assert (ckpt.read_bytes(), sidecar(ckpt).read_text()) == before
    assert sorted(p.name for p in ckpt.parent.iterdir()) == ["chair.json", "chair.safetensors"]


def test_saving_over_a_checkpoint_replaces_both_files(ckpt):
    wider = ScoreNet(ModelConfig(feat_len=32, pointnet_channels=(8, 16), encoder_points=32))
    save_checkpoint(ckpt, wider, {"category": "chair"})
    assert load_checkpoint(ckpt).model.config.feat_len == 32
    update_checkpoint_meta(ckpt, evaluation={"pa": 50.0})
    assert read_meta(ckpt)["evaluation"] == {"pa": 50.0}
    assert sorted(p.name for p in ckpt.parent.iterdir()) == ["chair.json", "chair.safetensors"]
    assert torch.equal(load_file(ckpt)["pose_encoder.weight"], wider.state_dict()["pose_encoder.weight"])
