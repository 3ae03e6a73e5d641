"""Training: the loop runs, resumes exactly, exports a valid checkpoint, and runs under torchrun."""

import json
import signal
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from scorepa_viz.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from scorepa_viz.data.generate import generate_records
from scorepa_viz.data.h5format import write_shapes
from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.train import read_log

TINY = ["--score-net.feat-len", "16", "--score-net.pointnet-channels", "8", "16", "--score-net.encoder-points", "32",
        "--bglobal-net.feat-len", "16", "--bglobal-net.pointnet-channels", "8", "16", "--bglobal-net.encoder-points", "32",
        "--optim.batch-size", "4", "--optim.noise-levels", "2", "--optim.warmup-steps", "2",
        "--val-shapes", "1", "--val-samples", "1", "--val-every", "1000", "--threads", "1"]


@pytest.fixture(scope="module")
def train_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "chair_train.h5"
    write_shapes(path, generate_records("chair", 12, seed=1), category="chair", split="train")
    return path


@pytest.fixture
def cli(warm_cli):
    """`scorepa-viz ARGS` as a process of its own, forked from an interpreter that has imported it."""
    return lambda *args: warm_cli.run(args, timeout=600)


@pytest.mark.slow
def test_training_logs_and_exports_a_loadable_checkpoint(cli, train_file, tmp_path):
    out = tmp_path / "run"
    r = cli("train", "--category", "chair", "--data", train_file, "--out", out, "--steps", "4", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(out / "log.jsonl")
    assert [e["step"] for e in log] == [1, 2, 3, 4]
    assert all(e["loss"] > 0 for e in log) and "val" in log[-1]
    loaded = load_checkpoint(out / "chair.safetensors", category="chair", kind="score")
    meta = loaded.meta
    assert meta["training"]["steps"] == 4 and meta["model"]["feat_len"] == 16 and meta["sde"]["sigma"] == 25.0
    assert meta["data"]["shapes"] == 12 and set(meta["validation"]) == {"scd", "pa", "ca"}


@pytest.mark.slow
def test_resume_continues_exactly_where_a_paused_run_stopped(cli, train_file, tmp_path):
    straight, paused = tmp_path / "a", tmp_path / "b"
    assert cli("train", "--data", train_file, "--out", straight, "--steps", "6", *TINY).returncode == 0
    r = cli("train", "--data", train_file, "--out", paused, "--steps", "6", "--stop-at", "3", *TINY)
    assert r.returncode == 0 and "paused at step 3" in r.stdout
    assert not (paused / "chair.safetensors").exists()
    r = cli("train", "--data", train_file, "--out", paused, "--steps", "6", "--resume", *TINY)
    assert r.returncode == 0 and "resumed" in r.stdout, r.stderr[-2000:]
    a, b = load_file(straight / "chair.safetensors"), load_file(paused / "chair.safetensors")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-6), k
    steps = [json.loads(l)["step"] for l in (paused / "log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6]


@pytest.mark.slow
def test_bglobal_trains_and_exports(cli, train_file, tmp_path):
    out = tmp_path / "bg"
    r = cli("train", "--model", "bglobal", "--data", train_file, "--out", out, "--steps", "3", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    loaded = load_checkpoint(out / "chair_bglobal.safetensors", kind="bglobal")
    batch_pred = loaded.model.predict(torch.randn(1, 3, 40, 3), torch.zeros(1, 3, 20), torch.ones(1, 3, dtype=torch.bool))
    assert batch_pred.shape == (1, 3, 7)
    assert torch.allclose(batch_pred[..., 3:].norm(dim=-1), torch.ones(1, 3), atol=1e-5)


@pytest.mark.slow
def test_torchrun_data_parallel_with_two_cpu_processes(train_file, tmp_path):
    out = tmp_path / "ddp"
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                        "-m", "scorepa_viz", "train", "--data", str(train_file), "--out", str(out), "--steps", "3",
                        *TINY], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    meta = load_checkpoint(out / "chair.safetensors").meta
    assert meta["training"]["world_size"] == 2
    assert len((out / "log.jsonl").read_text().splitlines()) == 3  # only rank 0 logs


def test_missing_training_data_is_a_clear_error(cli, tmp_path, train_file):
    r = cli("train", "--data", tmp_path / "none.h5", "--out", tmp_path / "x")
    assert r.returncode == 2 and "data generate" in r.stderr and "Traceback" not in r.stderr
    # The second of two files missing is named, before any work (no run directory written).
    r = cli("train", "--data", f"{train_file},{tmp_path / 'gone.h5'}", "--out", tmp_path / "y")
    assert r.returncode == 2 and "gone.h5" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "y" / "last.pt").exists()


@pytest.mark.slow
def test_several_training_files_are_pooled(cli, train_file, tmp_path):
    other = tmp_path / "families.h5"
    write_shapes(other, generate_records("chair", 5, seed=2, generator="families"), category="chair", split="train",
                 attrs={"generator": "families"})
    out = tmp_path / "run"
    r = cli("train", "--data", f"{train_file},{other}", "--out", out, "--steps", "2", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    data = load_checkpoint(out / "chair.safetensors", category="chair", kind="score").meta["data"]
    assert data["shapes"] == 17 and data["files"] == [str(train_file), str(other)]
    assert [p.get("generator") for p in data["provenance"]] == [None, "families"]


# -- checkpoint validation ------------------------------------------------------------------------
def tiny_checkpoint(path, category="chair"):
    model = ScoreNet(ModelConfig(feat_len=16, pointnet_channels=(8,), encoder_points=16))
    save_checkpoint(path, model, {"category": category})
    return model


def test_checkpoint_round_trip_is_exact(tmp_path):
    model = tiny_checkpoint(tmp_path / "c.safetensors")
    loaded = load_checkpoint(tmp_path / "c.safetensors")
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.model.state_dict()[k])


def test_wrong_category_checkpoint_is_rejected(tmp_path):
    tiny_checkpoint(tmp_path / "c.safetensors", category="lamp")
    with pytest.raises(CheckpointError, match="trained on 'lamp'"):
        load_checkpoint(tmp_path / "c.safetensors", category="chair")


def test_wrong_architecture_checkpoint_is_rejected(tmp_path):
    tiny_checkpoint(tmp_path / "c.safetensors")
    meta = json.loads((tmp_path / "c.json").read_text())
    meta["model"]["feat_len"] = 32
    (tmp_path / "c.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="has shape"):
        load_checkpoint(tmp_path / "c.safetensors")


def test_truncated_checkpoint_is_rejected(tmp_path):
    tiny_checkpoint(tmp_path / "c.safetensors")
    data = (tmp_path / "c.safetensors").read_bytes()
    (tmp_path / "c.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(tmp_path / "c.safetensors")


def test_checkpoint_without_its_config_is_rejected(tmp_path):
    tiny_checkpoint(tmp_path / "c.safetensors")
    (tmp_path / "c.json").unlink()
    with pytest.raises(CheckpointError, match="c.json is missing"):
        load_checkpoint(tmp_path / "c.safetensors")


@pytest.mark.slow
def test_a_second_run_without_resume_or_overwrite_is_refused_and_the_first_is_kept(cli, train_file, tmp_path):
    out = tmp_path / "run"
    assert cli("train", "--data", train_file, "--out", out, "--steps", "2", *TINY).returncode == 0
    before = (out / "last.pt").read_bytes()
    r = cli("train", "--data", train_file, "--out", out, "--steps", "3", *TINY)
    assert r.returncode == 2 and "--resume" in r.stderr and "--overwrite" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert (out / "last.pt").read_bytes() == before
    r = cli("train", "--data", train_file, "--out", out, "--steps", "3", "--overwrite", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    steps = [json.loads(l)["step"] for l in (out / "log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]


def _overwrite_until_logged(args, out, timeout=120.0):
    """Start `scorepa-viz train ... --overwrite` into `out`; return the process once it has set the earlier
    run aside and logged a step of its own."""
    p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", *map(str, args)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline, log = time.monotonic() + timeout, out / "log.jsonl"
    while not ((out / ".replaced").is_dir() and log.exists() and log.read_text().strip()):
        assert p.poll() is None, p.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "the run logged nothing in time"
        time.sleep(0.05)
    return p


@pytest.mark.slow
def test_overwrite_keeps_the_earlier_run_aside_until_the_new_one_has_saved(cli, train_file, tmp_path):
    out = tmp_path / "run"
    assert cli("train", "--data", train_file, "--out", out, "--steps", "2", *TINY).returncode == 0
    state, log, export = ((out / n).read_bytes() for n in ("last.pt", "log.jsonl", "chair.safetensors"))
    # A Ctrl-C before the new run's first save (it saves every 10000 steps) gives the earlier run back.
    p = _overwrite_until_logged(["train", "--data", train_file, "--out", out, "--steps", "20000", "--save-every",
                                 "10000", "--overwrite", *TINY], out)
    assert (out / ".replaced" / "last.pt").read_bytes() == state and not (out / "last.pt").exists()
    assert (out / "chair.safetensors").read_bytes() == export  # replaced only by the new export, atomically
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err, err[-2000:]
    assert [(out / n).read_bytes() for n in ("last.pt", "log.jsonl", "chair.safetensors")] == [state, log, export]
    assert not (out / ".replaced").exists()
    # Once the new run has saved (step 2 of 3, --save-every 2), the earlier run is gone.
    r = cli("train", "--data", train_file, "--out", out, "--steps", "3", "--save-every", "2", "--overwrite", *TINY)
    assert r.returncode == 0 and "kept in" in r.stdout, r.stderr[-2000:]
    assert not (out / ".replaced").exists() and (out / "chair.safetensors").read_bytes() != export
    assert [json.loads(l)["step"] for l in (out / "log.jsonl").read_text().splitlines()] == [1, 2, 3]


@pytest.mark.slow
def test_an_earlier_run_set_aside_by_a_killed_overwrite_is_refused_then_resumed(cli, train_file, tmp_path):
    out = tmp_path / "run"
    assert cli("train", "--data", train_file, "--out", out, "--steps", "4", "--stop-at", "2", *TINY).returncode == 0
    state = (out / "last.pt").read_bytes()
    p = _overwrite_until_logged(["train", "--data", train_file, "--out", out, "--steps", "20000", "--save-every",
                                 "10000", "--overwrite", *TINY], out)
    p.kill()  # SIGKILL: no clean-up runs; the earlier run stays in .replaced/
    p.communicate(timeout=60)
    assert (out / ".replaced" / "last.pt").read_bytes() == state
    r = cli("train", "--data", train_file, "--out", out, "--steps", "4", *TINY)
    assert r.returncode == 2 and ".replaced" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = cli("train", "--data", train_file, "--out", out, "--steps", "4", "--resume", *TINY)
    assert r.returncode == 0 and "back in place" in r.stdout and "at step 2" in r.stdout, r.stderr[-2000:]
    assert not (out / ".replaced").exists()
    assert [json.loads(l)["step"] for l in (out / "log.jsonl").read_text().splitlines()] == [1, 2, 3, 4]


@pytest.mark.slow
def test_resume_cuts_the_log_back_to_the_resumed_step(cli, train_file, tmp_path):
    out = tmp_path / "run"
    r = cli("train", "--data", train_file, "--out", out, "--steps", "6", "--stop-at", "3", *TINY)
    assert r.returncode == 0
    with open(out / "log.jsonl", "a") as f:  # a run killed after its last save had logged steps 4, 5
        f.write(json.dumps({"step": 4, "loss": 1.0}) + "\n" + json.dumps({"step": 5, "loss": 1.0}) + "\n")
    r = cli("train", "--data", train_file, "--out", out, "--steps", "6", "--resume", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    steps = [json.loads(l)["step"] for l in (out / "log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize("flag,value", [("--steps", "0"), ("--save-every", "0"), ("--val-every", "0"),
                                        ("--optim.graph-chunk", "0"), ("--log-std-frac", "1.5")])
def test_bad_training_numbers_are_one_line_errors(cli, train_file, tmp_path, flag, value):
    r = cli("train", "--data", train_file, "--out", tmp_path / "run", *TINY, flag, value)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and flag in r.stderr, r.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_resuming_from_a_corrupt_state_is_a_one_line_error(cli, train_file, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "last.pt").write_bytes(b"not a torch file")
    r = cli("train", "--data", train_file, "--out", out, "--steps", "2", "--resume", *TINY)
    assert r.returncode == 2 and "can't resume" in r.stderr and "Traceback" not in r.stderr, r.stderr[-1500:]


@pytest.mark.slow
def test_init_starts_from_a_checkpoints_weights(cli, train_file, tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    assert cli("train", "--data", train_file, "--out", first, "--steps", "3", *TINY).returncode == 0
    # A learning rate of ~0 keeps the weights where --init put them, so the export must equal them.
    r = cli("train", "--data", train_file, "--out", second, "--steps", "2", "--init", first / "chair.safetensors",
            "--optim.lr", "1e-12", "--optim.min-lr", "1e-13", *TINY)
    assert r.returncode == 0 and "initialised from" in r.stdout, r.stderr[-2000:]
    a, b = load_file(first / "chair.safetensors"), load_file(second / "chair.safetensors")
    params = [k for k in a if "running_" not in k and "num_batches" not in k]
    assert params and all(torch.allclose(a[k], b[k], atol=1e-6) for k in params)
    # Without --init the same run starts from the seed's random weights, not from the first run's.
    assert cli("train", "--data", train_file, "--out", tmp_path / "c", "--steps", "2", "--optim.lr", "1e-12",
               "--optim.min-lr", "1e-13", "--seed", "5", *TINY).returncode == 0
    c = load_file(tmp_path / "c" / "chair.safetensors")
    assert any(not torch.allclose(a[k], c[k], atol=1e-6) for k in params)


@pytest.mark.slow
def test_init_from_another_categorys_checkpoint_is_refused(cli, train_file, tmp_path):
    first = tmp_path / "a"
    assert cli("train", "--data", train_file, "--out", first, "--steps", "1", *TINY).returncode == 0
    r = cli("train", "--category", "table", "--data", train_file, "--out", tmp_path / "b", "--steps", "1",
            "--init", first / "chair.safetensors", *TINY)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "chair" in r.stderr


def test_the_part_count_mix_draws_many_part_shapes_more_often_and_bad_mixes_are_refused():
    from scorepa_viz.train import TrainConfig, _draw_batch, draw_weights

    records = list(generate_records("chair", 12, seed=1))
    counts = torch.tensor([r.num_parts for r in records], dtype=torch.float64)
    gen = torch.Generator()

    def mean_parts(cfg):
        weights = draw_weights(records, cfg.part_count_power)
        drawn = [_draw_batch(records, weights, cfg, gen, 0, step, torch.device("cpu")).valid.sum(1) for step in range(40)]
        return float(torch.cat(drawn).double().mean())

    uniform, weighted = mean_parts(TrainConfig()), mean_parts(TrainConfig(part_count_power=2.0))
    assert abs(uniform - counts.mean()) < 1.0  # every shape alike
    expected = float((counts**3).sum() / (counts**2).sum())  # E[P] under p ∝ P^2
    assert weighted > uniform + 1.0 and abs(weighted - expected) < 1.0
    for bad in (TrainConfig(part_count_power=-1.0), TrainConfig(stretch=1.5)):
        with pytest.raises(ValueError, match="must be in"):
            bad.validate()
