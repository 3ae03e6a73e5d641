"""Bad inputs and faults (issue 18): one line on stderr, exit 2 (130 / 143 for SIGINT / SIGTERM), no
traceback, no temporary or partial file left, an existing output left as it was.

Each case runs the CLI as a process of its own, so exit codes and stderr are what a user sees. The
refusals run in children forked from one interpreter that has imported the CLI already
(`warm_cli.WarmCli`: the imports were most of the minutes this module took); the signal cases
start a fresh interpreter each. The cases are independent, so they run a few at a time (the
module fixture `ran`); each test then checks one.
The disk-full and read-only cases mount small tmpfs file systems, which needs root: without it they
fail, loudly, rather than pass untested.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import h5py
import numpy as np
import pytest
import torch

from scorepa_viz.atomic import OutputError, atomic_path, atomic_paths, check_output_path, write_text
from scorepa_viz.baselines import BGlobal, BGlobalConfig
from scorepa_viz.checkpoint import save_checkpoint
from scorepa_viz.data.generate import generate_records
from scorepa_viz.data.h5format import ShapeFile, write_shapes
from scorepa_viz.evaluate import check_outputs
from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.official import official_config
from scorepa_viz.train import TrainConfig, _run_identity
from tmpfs_util import needs_root, tmpfs
from warm_cli import WarmCli

TINY = ["--score-net.feat-len", "16", "--score-net.pointnet-channels", "8", "16", "--score-net.encoder-points", "32",
        "--optim.batch-size", "4", "--optim.noise-levels", "2", "--optim.warmup-steps", "2",
        "--val-shapes", "1", "--val-samples", "1", "--val-every", "1000", "--threads", "1"]
TINY_NET = dict(feat_len=16, pointnet_channels=(8, 16), encoder_points=32)
# A tqdm bar as it lands in a captured stderr ("generate chair/train:  40%|####  | 2/5 [00:01<00:01, 2.0it/s]"):
# progress, not a message, so it is not counted as a line.
PROGRESS = re.compile(r"[^\r\n]*?\d+%\|[^|\r\n]*\|[^\]\r\n]*\]")


def cli(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "scorepa_viz", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, **kw)


def message_lines(stderr: str) -> list[str]:
    """What stderr shows besides progress bars: each \\r-separated segment with the bars cut out."""
    out = []
    for line in stderr.splitlines():  # also splits on \r: each redraw of a bar is its own segment
        rest = PROGRESS.sub("", line).strip()
        if rest:
            out.append(rest)
    return out


def assert_one_line_error(r, needle, code=2):
    assert r.returncode == code, (r.returncode, r.stderr[-1500:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    lines = message_lines(r.stderr)
    assert len(lines) == 1 and needle in lines[0], r.stderr[-1500:]


def temporaries(*folders: Path) -> list[Path]:
    """Every temporary or partial file an interrupted write could leave (ours, and the old `.partial`)."""
    return [p for d in folders if d.exists() for p in d.rglob("*") if ".tmp-" in p.name or p.name.endswith(".partial")]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- file systems --------------------------------------------------------------------------------------
class Disks:
    """A 64 KiB tmpfs (full for any of our outputs) and a read-only one, each holding an existing `keep.h5`."""

    def __init__(self, root: Path):
        self.full, self.ro = root / "full", root / "ro"
        self._mounts = ExitStack()
        for d, size in ((self.full, "64k"), (self.ro, "1m")):
            self._mounts.enter_context(tmpfs(d, size))
            (d / "keep.h5").write_bytes(b"an earlier output")
        subprocess.run(["mount", "-o", "remount,ro", str(self.ro)], check=True)

    def close(self):
        self._mounts.close()


@pytest.fixture(scope="module")
def disks(tmp_path_factory):
    d = Disks(tmp_path_factory.mktemp("disks"))
    yield d
    d.close()


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of 6 MiB, for writes that fill the disk part way."""
    with tmpfs(tmp_path / "small", "6m") as d:
        yield d


# -- the inputs ----------------------------------------------------------------------------------------
@dataclass
class World:
    root: Path
    disks: Disks | None
    good: Path = field(init=False)
    ckpt: Path = field(init=False)


def _bad_h5(good: Path, path: Path, edit: Callable[[h5py.File], None]) -> Path:
    shutil.copy(good, path)
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def _string_poses(f):
    g = f[sorted(f.keys())[0]]
    n = g["part_poses"].shape[0]
    del g["part_poses"]
    g.create_dataset("part_poses", data=np.array([["x"] * 7] * n, dtype=h5py.string_dtype()))


def _zero_points(f):
    g = f[sorted(f.keys())[0]]
    n = g["part_pcs"].shape[0]
    for name in ("part_pcs", "contact_points", "sym"):
        del g[name]
    g.create_dataset("part_pcs", data=np.zeros((n, 0, 3), np.float32))


def _flat_mesh(f):
    g = f[sorted(f.keys())[0]]
    v = np.asarray(g["mesh_vertices"])
    del g["mesh_vertices"]
    g.create_dataset("mesh_vertices", data=v[:, :2])


def _dgl_dir(root: Path, records, copies: int = 1) -> Path:
    """DGL's layout with `copies` shapes per record (links to one pair of files)."""
    (root / "shape_data").mkdir(parents=True)
    (root / "contact_points").mkdir()
    ids = []
    for i, rec in enumerate(records):
        data = {"part_pcs": rec.part_pcs, "part_poses": rec.part_poses, "geo_part_ids": rec.geo_part_ids}
        shape, contact = (root / "shape_data" / f"{i}_level3.npy",
                          root / "contact_points" / f"pairs_with_contact_points_{i}_level3.npy")
        np.save(shape, np.array(data, dtype=object), allow_pickle=True)
        np.save(contact, rec.contact_points)
        ids.append(str(i))
        for c in range(1, copies):
            sid = f"{i}{c:05d}"
            os.link(shape, root / "shape_data" / f"{sid}_level3.npy")
            os.link(contact, root / "contact_points" / f"pairs_with_contact_points_{sid}_level3.npy")
            ids.append(sid)
    np.save(root / "Chair.train.npy", np.array(ids))
    return root


def _resume_state(net: torch.nn.Module, run: dict | None) -> dict:
    opt = torch.optim.AdamW(net.parameters())
    state = {"net": net.state_dict(), "ema": net.state_dict(), "opt": opt.state_dict(), "step": 2, "elapsed": 1.0}
    return state if run is None else {**state, "run": run}


def _run_dir(root: Path, state) -> Path:
    root.mkdir()
    torch.save(state, root / "last.pt")
    (root / "log.jsonl").write_text('{"step": 1}\n{"step": 2}\n')
    return root


@dataclass
class Case:
    args: list
    needle: str
    code: int = 2
    keep: list[Path] = field(default_factory=list)  # existing files that must come through unchanged
    watch: list[Path] = field(default_factory=list)  # folders that must hold no temporary file afterwards
    absent: list[Path] = field(default_factory=list)  # outputs that must not appear
    signal: int | None = None  # send this once `ready()` holds
    ready: Callable[[], bool] | None = None
    port_in_use: bool = False


def build_cases(w: World) -> dict[str, Case]:
    r, good, ckpt = w.root, w.good, w.ckpt
    serve = {
        "view --port 70000": Case(["--category", "chair", "--port", "70000"], "--port"),
        "view --port -1": Case(["--category", "chair", "--port", "-1"], "--port"),
        "view --host 8.8.8.8": Case(["--category", "chair", "--host", "8.8.8.8"], "not an address of this machine"),
        "view --host bogus.invalid": Case(["--category", "chair", "--host", "bogus.invalid"], "not a known host"),
        "view --host 0.0.0.0": Case(["--category", "chair", "--host", "0.0.0.0"], "--allow-remote"),
        "view --max-fps 0": Case(["--category", "chair", "--max-fps", "0"], "--max-fps"),
        "replay --port 70000": Case(["replay", r / "replay", "--port", "70000"], "--port"),
        "replay --host bogus.invalid": Case(["replay", r / "replay", "--host", "bogus.invalid"], "not a known host"),
        "replay on a port in use": Case(["replay", r / "replay", "--port", "PORT"], "can't serve", port_in_use=True),
        "eval --shapes 0": Case(["eval", "--category", "chair", "--shapes", "0"], "--shapes"),
        "eval --shapes -1": Case(["eval", "--category", "chair", "--shapes", "-1"], "--shapes"),
        "eval --threads -1": Case(["eval", "--category", "chair", "--threads", "-1"], "--threads"),
        "record --chromium not a chromium": Case(["record", "--category", "chair", "--out", r / "c1.mp4",
                                                  "--chromium", "/bin/true"], "not a chromium", absent=[r / "c1.mp4"]),
        # issue 23's probes, and their siblings on other commands
        "eval --samples 100000": Case(["eval", "--category", "chair", "--shapes", "1", "--samples", "100000",
                                       "--sampler.steps", "5"], "--samples must be in [1, 10]"),
        "eval --seed -1": Case(["eval", "--category", "chair", "--seed", "-1"], "--seed must be >= 0"),
        "eval --shapes beyond the file": Case(["eval", "--category", "chair", "--data", good, "--shapes", "100000"],
                                              "holds 3 shapes; pass at most 3"),
        "eval --checkpoint a folder": Case(["eval", "--category", "chair", "--checkpoint", ckpt.parent, "--data", good],
                                           "is a folder; give the checkpoint's .safetensors file"),
        "export-official a folder": Case(["export-official", ckpt.parent, "--out", r / "o2.pth"], "is a folder",
                                         absent=[r / "o2.pth"]),
        "data generate --workers 0": Case(["data", "generate", "--category", "chair", "--num", "2", "--workers", "0",
                                           "--out", r / "w0.h5"], "--workers must be >= 1", absent=[r / "w0.h5"]),
        "data generate --seed -1": Case(["data", "generate", "--category", "chair", "--num", "2", "--seed", "-1",
                                         "--out", r / "s1.h5"], "--seed must be >= 0", absent=[r / "s1.h5"]),
        "data generate onto /proc": Case(["data", "generate", "--category", "chair", "--num", "2",
                                          "--out", "/proc/g.h5"], "virtual file system"),
        "data preview --num 0": Case(["data", "preview", "--file", good, "--num", "0", "--out", r / "p0.png"],
                                     "--num and --cols must be >= 1", absent=[r / "p0.png"]),
        "data preview of a folder": Case(["data", "preview", "--file", r, "--out", r / "p4.png"],
                                         "is a folder; give an HDF5 dataset file", absent=[r / "p4.png"]),
        "data preview of a text file": Case(["data", "preview", "--file", r / "notes.txt", "--out", r / "p5.png"],
                                            "not an HDF5 file", absent=[r / "p5.png"]),
        "data preview of 2-D mesh vertices": Case(["data", "preview", "--file", r / "flatmesh.h5", "--out", r / "p6.png"],
                                                  "vertices must be [V, 3]", absent=[r / "p6.png"]),
        "import-mesh a folder": Case(["data", "import-mesh", r, "--category", "chair", "--out", r / "m.h5"],
                                     "is a folder; give the mesh files", absent=[r / "m.h5"]),
        "import-official a text file": Case(["import-official", r / "notes.pt", "--category", "chair",
                                             "--out", r / "imp.safetensors"],
                                            f"{r / 'notes.pt'}: not a PyTorch model file", absent=[r / "imp.safetensors"]),
        "replay a missing path": Case(["replay", r / "no_such_replay"], "no such file or folder"),
        "view --shape 9999": Case(["--category", "chair", "--shape", "9999"], "--shape must be in [0, 99]"),
        "record --shape 9999": Case(["record", "--category", "chair", "--shape", "9999", "--out", r / "c3.mp4"],
                                    "--shape must be in [0, 99]", absent=[r / "c3.mp4"]),
        "still --shape 9999": Case(["still", "--category", "chair", "--shape", "9999", "--out", r / "s.png"],
                                   "--shape must be in [0, 99]", absent=[r / "s.png"]),
        "an unknown category": Case(["eval", "--category", "sofa"], "--category must be one of chair, table, lamp"),
        "an unknown category, = form": Case(["--category=sofa"], "--category must be one of chair, table, lamp"),
        "record --chromium not executable": Case(["record", "--category", "chair", "--out", r / "c2.mp4",
                                                  "--chromium", r], "not an executable",
                                                 absent=[r / "c2.mp4"]),
    }
    eval_tiny = ["eval", "--category", "chair", "--checkpoint", ckpt, "--data", good, "--shapes", "1", "--samples", "1"]
    feat = r / "feat" / "chair.safetensors"
    inputs = {
        "h5 string-dtype part_poses": Case(["data", "preview", "--file", r / "strings.h5", "--out", r / "p1.png"],
                                           "part_poses is", absent=[r / "p1.png"]),
        "h5 a non-group key": Case(["data", "preview", "--file", r / "nongroup.h5", "--out", r / "p2.png"],
                                   "is not a shape group", absent=[r / "p2.png"]),
        "h5 clouds of 0 points": Case(["data", "preview", "--file", r / "zero.h5", "--out", r / "p3.png"],
                                      "0 points", absent=[r / "p3.png"]),
        "convert-dgl corrupt pickle --trust-pickle": Case(
            ["data", "convert-dgl", "--root", r / "dgl_bad", "--category", "Chair", "--split", "train",
             "--out", r / "dgl_out" / "keep.h5", "--trust-pickle"], "can't read it as a DGL shape file",
            keep=[r / "dgl_out" / "keep.h5"], watch=[r / "dgl_out"]),
        "checkpoint feat_len 60000": Case(["eval", "--category", "chair", "--checkpoint", feat, "--data", good],
                                          "the config's architecture needs [60000"),
        "train --resume from a B-Global state": Case(
            ["train", "--data", good, "--out", r / "foreign", "--resume", "--steps", "4", *TINY],
            "not this run's ScoreNet", keep=[r / "foreign" / "last.pt", r / "foreign" / "log.jsonl"]),
        "train --resume from a table run": Case(
            ["train", "--data", good, "--out", r / "table_run", "--resume", "--steps", "4", *TINY],
            "run with category 'table'", keep=[r / "table_run" / "last.pt", r / "table_run" / "log.jsonl"]),
    }
    cases = {**serve, **inputs}
    if w.disks is not None:
        full, ro = w.disks.full, w.disks.ro
        cases.update({
            "train --out on a full disk": Case(["train", "--data", good, "--out", full / "run", "--steps", "2", *TINY],
                                               "free on its disk", absent=[full / "run"], watch=[full]),
            "train --out on a read-only disk": Case(["train", "--data", good, "--out", ro / "run", "--steps", "2", *TINY],
                                                    "is not writable", absent=[ro / "run"]),
            "data generate onto a full disk": Case(
                ["data", "generate", "--category", "chair", "--num", "2", "--out", full / "keep.h5"],
                "free on its disk", keep=[full / "keep.h5"], watch=[full]),
            "data generate onto a read-only disk": Case(
                ["data", "generate", "--category", "chair", "--num", "2", "--out", ro / "keep.h5"],
                "is not writable", keep=[ro / "keep.h5"]),
            "eval --json onto a read-only disk": Case([*eval_tiny, "--json", ro / "r.json"], "r.json", absent=[ro / "r.json"]),
            "export-official onto a full disk": Case(["export-official", r / "official" / "chair.safetensors",
                                                      "--out", full / "o.pth"], "free on its disk",
                                                     absent=[full / "o.pth"], watch=[full]),
        })
    gen1, gen2, run = r / "gen1", r / "gen2", r / "sigrun"
    started = lambda d: lambda: any(".tmp-" in p.name for p in d.iterdir())  # noqa: E731
    logged = lambda: (run / "log.jsonl").exists() and len((run / "log.jsonl").read_text().splitlines()) >= 3  # noqa: E731
    cases.update({
        "data generate, SIGINT": Case(["data", "generate", "--category", "chair", "--num", "400", "--out", gen1 / "keep.h5"],
                                      "interrupted (SIGINT)", 130, keep=[gen1 / "keep.h5"], watch=[gen1],
                                      signal=signal.SIGINT, ready=started(gen1)),
        "data generate --workers 2, SIGTERM": Case(
            ["data", "generate", "--category", "chair", "--num", "400", "--workers", "2", "--out", gen2 / "keep.h5"],
            "interrupted (SIGTERM)", 143, keep=[gen2 / "keep.h5"], watch=[gen2], signal=signal.SIGTERM, ready=started(gen2)),
        "convert-dgl, SIGTERM": Case(["data", "convert-dgl", "--root", r / "dgl_big", "--category", "Chair", "--split",
                                      "train", "--out", r / "dgl_sig" / "keep.h5", "--trust-pickle"],
                                     "interrupted (SIGTERM)", 143, keep=[r / "dgl_sig" / "keep.h5"], watch=[r / "dgl_sig"],
                                     signal=signal.SIGTERM, ready=started(r / "dgl_sig")),
        "train, SIGTERM": Case(["train", "--data", good, "--out", run, "--steps", "3000", "--save-every", "1", *TINY],
                               "interrupted (SIGTERM)", 143, watch=[run], signal=signal.SIGTERM, ready=logged),
        "eval, SIGINT": Case(["eval", "--category", "chair", "--checkpoint", ckpt, "--data", good, "--samples", "10",
                              "--json", r / "e.json"], "interrupted (SIGINT)", 130, absent=[r / "e.json"],
                             signal=signal.SIGINT, ready=None),
    })
    return cases


def make_world(root: Path, disks: Disks | None) -> World:
    w = World(root, disks)
    recs = list(generate_records("chair", 3, seed=1))
    w.good = root / "good.h5"
    write_shapes(w.good, recs, category="chair", split="train")
    w.ckpt = root / "ck" / "chair.safetensors"
    save_checkpoint(w.ckpt, ScoreNet(ModelConfig(**TINY_NET)), {"category": "chair"})
    (root / "replay").mkdir()
    (root / "replay" / "recording.viser").write_bytes(b"")
    _bad_h5(w.good, root / "strings.h5", _string_poses)
    _bad_h5(w.good, root / "nongroup.h5", lambda f: f.create_dataset("zz_not_a_shape", data=np.zeros(3)))
    _bad_h5(w.good, root / "zero.h5", _zero_points)
    _bad_h5(w.good, root / "flatmesh.h5", _flat_mesh)
    (root / "notes.txt").write_text("a text file, not a dataset\n")
    (root / "notes.pt").write_text("a text file named like a model\n")
    bad = root / "dgl_bad"
    _dgl_dir(bad, recs[:1])
    (bad / "shape_data" / "0_level3.npy").write_bytes(b"\x93NUMPY\x01\x00" + b"\x80\x04 not a pickle")
    (root / "dgl_out").mkdir()
    shutil.copy(w.good, root / "dgl_out" / "keep.h5")
    _dgl_dir(root / "dgl_big", recs, copies=1000)
    (root / "dgl_sig").mkdir()
    shutil.copy(w.good, root / "dgl_sig" / "keep.h5")
    for name in ("gen1", "gen2"):
        (root / name).mkdir()
        shutil.copy(w.good, root / name / "keep.h5")
    feat = root / "feat" / "chair.safetensors"
    feat.parent.mkdir()
    shutil.copy(w.ckpt, feat)
    meta = json.loads(w.ckpt.with_suffix(".json").read_text())
    meta["model"]["feat_len"] = 60000  # 14 GB of weights if it were believed
    feat.with_suffix(".json").write_text(json.dumps(meta))
    save_checkpoint(root / "official" / "chair.safetensors", ScoreNet(official_config(16)), {"category": "chair"})
    _run_dir(root / "foreign", _resume_state(BGlobal(BGlobalConfig(**TINY_NET)), None))
    run_id = _run_identity(replace(TrainConfig(category="table"), score_net=replace(TrainConfig().score_net, **TINY_NET)))
    _run_dir(root / "table_run", _resume_state(ScoreNet(replace(TrainConfig().score_net, **TINY_NET)), run_id))
    return w


def run_case(case: Case, warm: WarmCli) -> dict:
    """Run one case (a refusal in a child of `warm`); returns the process result and what was found afterwards."""
    before = {p: digest(p) for p in case.keep}
    t0 = time.time()
    if case.port_in_use:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            s.listen()
            args = [str(s.getsockname()[1]) if a == "PORT" else a for a in case.args]
            r = warm.run(args, timeout=90)
    elif case.signal is None:
        r = warm.run(case.args, timeout=120)
    else:
        p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", *map(str, case.args)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_until = time.time() + (4 if case.ready is None else 90)
        while time.time() < wait_until and p.poll() is None and not (case.ready and case.ready()):
            time.sleep(0.1)
        still_running = p.poll() is None
        time.sleep(0.3)
        p.send_signal(case.signal)
        out, err = p.communicate(timeout=90)
        r = subprocess.CompletedProcess(p.args, p.returncode, out, err)
        r.still_running = still_running
    return {"r": r, "seconds": time.time() - t0, "changed": [str(p) for p in case.keep if digest(p) != before[p]],
            "temporaries": [str(p) for p in temporaries(*case.watch)],
            "appeared": [str(p) for p in case.absent if p.exists()]}


@pytest.fixture(scope="module")
def ran(tmp_path_factory, warm_cli):
    """Every case, three at a time (they are independent; the CLI's start-up dominates each)."""
    disks = Disks(tmp_path_factory.mktemp("disks")) if os.geteuid() == 0 else None
    try:
        world = make_world(tmp_path_factory.mktemp("inputs"), disks)
        cases = build_cases(world)
        with ThreadPoolExecutor(3) as pool:
            futures = {name: pool.submit(run_case, c, warm_cli) for name, c in cases.items()}
            yield cases, {name: f.result() for name, f in futures.items()}
    finally:
        if disks is not None:
            disks.close()


CLI_CASES = ["view --port 70000", "view --port -1", "view --host 8.8.8.8", "view --host bogus.invalid",
             "view --host 0.0.0.0", "view --max-fps 0", "replay --port 70000", "replay --host bogus.invalid",
             "replay on a port in use", "eval --shapes 0", "eval --shapes -1", "eval --threads -1",
             "h5 string-dtype part_poses", "h5 a non-group key", "h5 clouds of 0 points",
             "convert-dgl corrupt pickle --trust-pickle", "checkpoint feat_len 60000",
             "train --resume from a B-Global state", "train --resume from a table run",
             "record --chromium not a chromium", "record --chromium not executable",
             "eval --samples 100000", "eval --seed -1", "eval --shapes beyond the file", "eval --checkpoint a folder",
             "export-official a folder", "data generate --workers 0", "data generate --seed -1",
             "data generate onto /proc", "data preview --num 0", "data preview of a folder",
             "data preview of a text file", "data preview of 2-D mesh vertices", "import-mesh a folder",
             "import-official a text file", "replay a missing path", "view --shape 9999", "record --shape 9999",
             "still --shape 9999", "an unknown category", "an unknown category, = form"]
DISK_CASES = ["train --out on a full disk", "train --out on a read-only disk", "data generate onto a full disk",
              "data generate onto a read-only disk", "eval --json onto a read-only disk", "export-official onto a full disk"]
SIGNAL_CASES = ["data generate, SIGINT", "data generate --workers 2, SIGTERM", "convert-dgl, SIGTERM",
                "train, SIGTERM", "eval, SIGINT"]


def check_case(ran, name):
    cases, results = ran
    if name not in results:
        needs_root()
    case, res = cases[name], results[name]
    assert_one_line_error(res["r"], case.needle, case.code)
    assert res["changed"] == [], f"an existing output was changed: {res['changed']}"
    assert res["temporaries"] == [], f"left behind: {res['temporaries']}"
    assert res["appeared"] == [], f"written anyway: {res['appeared']}"
    return res


@pytest.mark.parametrize("name", CLI_CASES)
def test_a_bad_input_is_refused_in_one_line(ran, name):
    # Each of these used to hang, serve silently, allocate gigabytes or print a traceback.
    check_case(ran, name)


@pytest.mark.parametrize("name", DISK_CASES)
def test_an_unwritable_destination_is_refused_before_the_work(ran, name):
    res = check_case(ran, name)
    assert res["seconds"] < 30, "refused only after the work"


@pytest.mark.parametrize("name", SIGNAL_CASES)
def test_sigint_and_sigterm_clean_up_and_exit_130_or_143(ran, name):
    res = check_case(ran, name)
    assert getattr(res["r"], "still_running", True), "the command ended before the signal; make it longer"


@pytest.mark.slow
def test_a_warm_child_answers_as_a_fresh_process_does(warm_cli, tmp_path):
    # The harness behind `ran`: what a refusal and a --help print, and their status, match `python -m
    # scorepa_viz`; a signal reaches the child's own handlers, and a SIGKILL is reported as subprocess does.
    for args in (["eval", "--category", "sofa"], ["data", "generate", "--help"], ["train", "--steps", "zero"]):
        fresh, warm = cli(*args), warm_cli.run(args)
        assert (warm.returncode, warm.stdout, warm.stderr) == (fresh.returncode, fresh.stdout, fresh.stderr), args
    for signum, code in ((signal.SIGTERM, 143), (signal.SIGKILL, -signal.SIGKILL)):
        out = tmp_path / f"g{signum}.h5"
        p = warm_cli.popen(["data", "generate", "--category", "chair", "--num", "400", "--out", out])
        deadline = time.time() + 60
        while time.time() < deadline and not temporaries(tmp_path):
            time.sleep(0.05)
        p.send_signal(signum)
        r = p.wait(60)
        assert r.returncode == code, r.stderr[-1500:]
        if signum == signal.SIGTERM:
            assert_one_line_error(r, "interrupted (SIGTERM)", 143)
            assert not temporaries(tmp_path)
        else:
            for leftover in temporaries(tmp_path):  # nothing ran to clean up
                leftover.unlink()


def test_an_interrupted_training_keeps_a_whole_log_and_a_loadable_state(ran):
    cases, _ = ran
    run = cases["train, SIGTERM"].args[cases["train, SIGTERM"].args.index("--out") + 1]
    lines = (run / "log.jsonl").read_text().splitlines()
    steps = [json.loads(line)["step"] for line in lines]  # every line whole
    state = torch.load(run / "last.pt", weights_only=True)
    assert steps == list(range(1, len(steps) + 1)) and state["step"] in (steps[-1], steps[-1] - 1)


# -- an interrupted command's objects, in process ---------------------------------------------------------
def test_an_interrupted_command_is_not_torn_down_before_the_exit(monkeypatch, capsys):
    # The objects of the interrupted command (a model, tensors, an open file) stay alive to os._exit:
    # freeing them beside torch's worker threads crashed an interrupted eval once (SIGSEGV, rc -11).
    # Its `finally` clean-up still runs, on the way out.
    import gc
    import weakref

    from scorepa_viz import cli
    from scorepa_viz.evaluate import EvalConfig

    class Held:
        pass

    seen: dict = {}

    def interrupted_command(config):
        held = Held()
        seen["ref"] = weakref.ref(held)
        try:
            raise KeyboardInterrupt
        finally:
            seen["cleaned"] = True

    monkeypatch.setitem(cli.COMMANDS, EvalConfig, interrupted_command)
    monkeypatch.setattr(cli, "_INTERRUPTED", [])
    assert cli.main(["eval", "--category", "chair"]) == 130
    gc.collect()
    assert seen["cleaned"] and seen["ref"]() is not None
    assert capsys.readouterr().err.strip() == "scorepa-viz: interrupted (SIGINT)"


# -- the atomic-write helper, in process ------------------------------------------------------------------
def test_a_finished_write_replaces_the_target_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".out.tmp-") and tmp.suffix == ".json"
        assert target.read_text() == "old"  # nothing visible until the end
        tmp.write_text("new")
    assert target.read_text() == "new" and temporaries(tmp_path) == []
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize("failure", [RuntimeError("boom"), KeyboardInterrupt(), ValueError("verify")])
def test_a_failed_or_interrupted_write_leaves_the_target_as_it_was(tmp_path, failure):
    target = tmp_path / "out.mp4"
    target.write_bytes(b"a good video")

    def verify(tmp):
        raise failure

    with pytest.raises(type(failure)):
        if isinstance(failure, ValueError):  # refused by the verify callback, after a complete write
            with atomic_path(target, verify=verify) as tmp:
                tmp.write_bytes(b"frames")
        else:
            with atomic_path(target) as tmp:
                tmp.write_bytes(b"half a vid")
                raise failure
    assert target.read_bytes() == b"a good video" and temporaries(tmp_path) == []


def test_files_written_together_are_replaced_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "w.safetensors", tmp_path / "w.json"
    a.write_text("old a")
    b.write_text("old b")
    seen = []

    def verify(ta, tb):
        seen.append((ta.read_text(), tb.read_text()))
        raise ValueError("the weights don't read back")

    with pytest.raises(ValueError), atomic_paths(a, b, verify=verify) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
    assert seen == [("new a", "new b")] and (a.read_text(), b.read_text()) == ("old a", "old b")
    assert temporaries(tmp_path) == []


def test_a_write_that_fills_the_disk_is_a_one_line_error_and_keeps_the_old_file(disks):
    target = disks.full / "keep.h5"  # torch.save reports a full disk as "unexpected pos ..."
    with pytest.raises(OutputError, match="can't write it") as e:
        with atomic_path(target) as tmp:
            torch.save({"w": torch.zeros(100_000)}, tmp)
    assert "\n" not in str(e.value)
    assert target.read_bytes() == b"an earlier output" and temporaries(disks.full) == []


def test_an_hdf5_file_that_would_fill_the_disk_stops_before_it_does(small_disk):
    rec = next(generate_records("chair", 1, seed=2))
    target = small_disk / "keep.h5"
    write_shapes(target, [rec], category="chair", split="train")
    before = digest(target)
    many = (replace(rec, shape_id=f"copy_{i}") for i in range(200))  # ~12 MB for a 6 MiB disk
    with pytest.raises(OutputError, match="disk is full"):
        write_shapes(target, many, category="chair", split="train")
    assert digest(target) == before and len(ShapeFile(target)) == 1 and temporaries(small_disk) == []


@pytest.mark.parametrize("where,needle", [("missing/deeper/out.h5", None), ("afile/out.h5", "is a file"),
                                          ("adir", "is a folder")])
def test_output_paths_are_checked_before_any_work(tmp_path, where, needle):
    (tmp_path / "afile").write_text("")
    (tmp_path / "adir").mkdir()
    if needle is None:  # a folder that can be made is fine, and is not made by the check
        assert check_output_path(tmp_path / where) == tmp_path / where
        assert not (tmp_path / "missing").exists()
    else:
        with pytest.raises(OutputError, match=needle):
            check_output_path(tmp_path / where)


def test_a_full_or_read_only_disk_is_refused_by_the_check(disks):
    with pytest.raises(OutputError, match="free on its disk"):
        check_output_path(disks.full / "x.h5")
    with pytest.raises(OutputError, match="not writable"):
        check_output_path(disks.ro / "sub" / "x.h5")
    with pytest.raises(OutputError, match="Read-only file system"):  # written without the check first
        write_text(disks.ro / "x.json", "{}")


def test_eval_outputs_are_checked_up_front(tmp_path, disks):
    check_outputs(tmp_path / "r.json", tmp_path / "p.h5")
    with pytest.raises(OutputError, match="not writable"):
        check_outputs(disks.ro / "r.json", None)
    with pytest.raises(OutputError, match="both --json and --predictions-out"):
        check_outputs(tmp_path / "same", tmp_path / "same")


def _viewer_until_its_address(args: list[str], signum: int = signal.SIGINT, delay: float = 0.0,
                              meanwhile: Callable[[str], None] | None = None):
    """Start `scorepa-viz` with `args`, read stdout up to the "open http" line, run `meanwhile(url)`,
    wait `delay` s, send `signum`; (stdout lines, stderr, exit status, seconds from the signal to the exit)."""
    # A clean-up that hangs is cut short after the grace time with every thread's stack on stderr
    # (signals.exit_grace_s): a failure then says where it hung instead of timing out here.
    env = {**os.environ, "SCOREPA_HANG_DUMP": "1"}
    p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    try:
        deadline = time.time() + 90
        while time.time() < deadline and not any("open http" in line for line in lines):
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line.strip())
        if meanwhile is not None:
            meanwhile(re.search(r"open (http://\S+)", "\n".join(lines)).group(1))
        time.sleep(delay)
    finally:
        p.send_signal(signum)
        sent = time.perf_counter()
        try:
            _, err = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:  # not even the watchdog ended it: leave no process behind
            p.kill()
            _, err = p.communicate()
            raise AssertionError(f"still running 60 s after the signal; stderr: {err[-3000:]}") from None
    return lines, err, p.returncode, time.perf_counter() - sent


def test_an_interrupt_whose_clean_up_hangs_still_ends_the_command_within_the_grace_time():
    code = ("import os, signal, time\n"
            "from scorepa_viz.signals import interruptible\n"
            "with interruptible():\n"
            "    try:\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "        time.sleep(30)\n"
            "    finally:\n"
            "        time.sleep(60)  # a clean-up that never ends\n")
    start = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=40,
                       env={**os.environ, "SCOREPA_EXIT_GRACE_S": "1.5"})
    assert r.returncode == 143 and time.perf_counter() - start < 20
    assert r.stderr.strip().splitlines() == ["scorepa-viz: interrupted (SIGTERM); its clean-up did not end "
                                              "within 1.5 s and was cut short"]


def test_a_signal_that_lands_in_a_finaliser_still_interrupts_the_command():
    # Python only prints an exception raised in __del__ or a weakref callback: the handler sends the
    # signal again once the finaliser has returned, instead of losing it.
    code = ("import os, signal, sys, time\n"
            "from scorepa_viz.signals import Interrupted, interruptible\n"
            "class Finalised:\n"
            "    def __del__(self):\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "        time.sleep(0.2)  # the handler runs in here\n"
            "try:\n"
            "    with interruptible():\n"
            "        Finalised()\n"
            "        time.sleep(10)\n"
            "        sys.exit(3)  # the signal was lost\n"
            "except Interrupted:\n"
            "    sys.exit(143)\n")
    start = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=40)
    assert r.returncode == 143 and "Traceback" not in r.stderr, (r.returncode, r.stderr[-2000:])
    assert time.perf_counter() - start < 8


@pytest.mark.parametrize("signum, delay", [(signal.SIGINT, 0.0), (signal.SIGINT, 1.0), (signal.SIGTERM, 1.0)])
@pytest.mark.slow
def test_the_viewer_stops_on_a_signal_at_any_moment_with_one_line_and_130_or_143(signum, delay):
    # At once: the signal can land while the address is still being printed, before the wait.
    lines, err, status, took = _viewer_until_its_address(["--category", "chair", "--port", "0"], signum, delay)
    assert any("open http://127.0.0.1:" in line for line in lines), lines
    assert status == 128 + signum, err[-2000:]
    assert err.strip().splitlines() == [f"scorepa-viz: interrupted ({signal.Signals(signum).name})"], err[-2000:]
    assert took < 30


@pytest.mark.slow
def test_a_tab_closed_mid_playback_leaves_the_terminal_quiet(browser):
    """The session's player may update the closed tab's GUI once more; viser would warn for that."""
    def close_a_tab_mid_playback(url: str) -> None:
        page = browser.new_page()
        page.goto(url)
        page.get_by_role("button", name="Sample").click(timeout=60_000)
        page.get_by_text("done —", exact=False).wait_for(timeout=60_000)
        time.sleep(1.0)  # into the playback (10 s by default)
        page.close()

    _, err, _, _ = _viewer_until_its_address(["--category", "chair", "--port", "0", "--sampler.steps", "30",
                                              "--sampler.final-corrector-steps", "5"], delay=1.5,
                                             meanwhile=close_a_tab_mid_playback)
    assert err.strip().splitlines() == ["scorepa-viz: interrupted (SIGINT)"], err[-2000:]


@pytest.mark.slow
def test_a_remote_host_with_allow_remote_warns_who_can_reach_it_and_prints_the_real_address():
    from scorepa_viz.app.address import url_host

    lines, err, status, _ = _viewer_until_its_address(["--category", "chair", "--host", "0.0.0.0",
                                                       "--allow-remote", "--port", "0"])
    assert status == 130, err[-2000:]
    warning = next(line for line in lines if line.startswith("warning: serving on 0.0.0.0"))
    assert "every network" in warning and "no access control" in warning and url_host("0.0.0.0") in warning
    url = re.search(r"open (http://\S+)", "\n".join(lines)).group(1)
    assert url.startswith(f"http://{url_host('0.0.0.0')}:") and "localhost" not in url and "0.0.0.0" not in url
    assert "Traceback" not in err, err[-2000:]


# -- issue 23: generator workers, long URLs ------------------------------------------------------------
def _children(pid: int) -> list[int]:
    """Every process whose parent is `pid` (from /proc)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_more_workers_than_cores_or_shapes_are_capped_and_said(tmp_path):
    out = tmp_path / "g.h5"
    r = cli("data", "generate", "--category", "chair", "--num", "2", "--workers", "10000", "--out", out, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = message_lines(r.stderr)
    assert lines == [f"scorepa-viz: using 2 workers (--workers 10000; this machine has {os.cpu_count()} cores, "
                     "and 2 shapes were asked for)"], r.stderr[-2000:]
    assert len(ShapeFile(out)) == 2


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
@pytest.mark.slow
def test_no_generator_worker_outlives_its_command(tmp_path, signum):
    """However the command ends: SIGTERM runs the clean-up, SIGKILL runs nothing in the parent."""
    out = tmp_path / "g.h5"
    p = subprocess.Popen([sys.executable, "-m", "scorepa_viz", "data", "generate", "--category", "chair",
                          "--num", "5000", "--workers", "2", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 90
        workers: list[int] = []
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.2)
            workers = _children(p.pid)
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(0.5)
        p.send_signal(signum)
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "a generator worker outlived its command"
    assert p.returncode == (143 if signum == signal.SIGTERM else -signal.SIGKILL)


def test_a_url_segment_longer_than_a_file_name_is_a_414_and_255_characters_a_404(viewer):
    import urllib.error
    import urllib.request

    def status(path: str) -> int:
        try:
            with urllib.request.urlopen(viewer.url.rstrip("/") + path, timeout=30) as resp:
                return resp.status
        except urllib.error.HTTPError as e:
            return e.code

    assert status("/" + "a" * 300) == 414
    assert status("/" + "a" * 255) == 404
    assert status("/deeper/" + "b" * 400 + "/x.js?y=1") == 414
    assert status("/") == 200  # the viewer itself is still served


@pytest.mark.parametrize("args", [["train", "--help"], ["--help"]])
def test_help_into_a_reader_that_left_prints_no_traceback(args):
    """`scorepa-viz train --help | head -1`: the reader has gone when the help is written (a pipe
    whose read end is closed, so every write fails, whatever the pipe's buffer holds)."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        r = subprocess.run([sys.executable, "-m", "scorepa_viz", *args], stdout=write_end, stderr=subprocess.PIPE,
                           text=True, timeout=120)
    finally:
        os.close(write_end)
    assert "Traceback" not in r.stderr and "BrokenPipeError" not in r.stderr, r.stderr[-2000:]
    assert r.returncode in (0, 1), r.returncode


def test_a_signal_that_lands_inside_h5py_is_sent_again_once_h5py_has_returned():
    # h5py's compiled conversions turn an exception raised under them into a TypeError, so the handler
    # must not raise there: it defers, as for a finaliser (the mechanism the test above drives).
    from types import SimpleNamespace as Frame
    from scorepa_viz.signals import _in_h5py

    def frame(path, back=None):
        return Frame(f_code=Frame(co_filename=path, co_name="f"), f_back=back)

    ours = frame("/repo/scorepa_viz/data/h5format.py")
    assert _in_h5py(frame("/venv/lib/python3.11/site-packages/h5py/_hl/attrs.py", ours))
    assert _in_h5py(frame("/repo/scorepa_viz/x.py", frame("/venv/site-packages/h5py/_hl/files.py")))
    assert not _in_h5py(frame("/venv/site-packages/numpy/core/numeric.py", ours))
    assert not _in_h5py(None)
