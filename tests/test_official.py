"""Importing and exporting the official Score-PA implementation's state dicts.

The official `Network` is rebuilt here from its source, not from `scorepa_viz.official`: its key
names and shapes (`official_state_dict`) and its forward pass written per edge, the way
torch_geometric's EdgeConv computes it (`official_score`). Our imported network must compute the
same score.
"""

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from scorepa_viz.checkpoint import load_checkpoint, read_meta
from scorepa_viz.model import ModelConfig, ScoreNet
from scorepa_viz.official import OfficialExportError, OfficialImportError, export_official, import_official

REPO = Path(__file__).resolve().parents[1]
POINTNET = (64, 64, 64, 128, 1024)
INSTANCE = 20
SIGMA = 25.0


# -- the official Network, from its source ------------------------------------------------------
def official_shapes(feat_len: int) -> dict[str, tuple[int, ...]]:
    """Every state-dict entry of model_score_based.Network(conf(feat_len), input_dim=6), in its order."""
    Fl = feat_len
    shapes: dict[str, tuple[int, ...]] = {}
    c_in = 3
    convs = []
    for k, c in enumerate(POINTNET, 1):  # MLP2.conv1..conv5: Conv1d(c_in, c, 1)
        convs.append((f"cloud_point_encoder.conv{k}", c_in, c))
        c_in = c
    for name, i, o in convs:
        shapes[f"{name}.weight"], shapes[f"{name}.bias"] = (o, i, 1), (o,)
    for k, c in enumerate(POINTNET, 1):  # MLP2.bn1..bn5
        for p in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"cloud_point_encoder.bn{k}.{p}"] = (c,)
        shapes[f"cloud_point_encoder.bn{k}.num_batches_tracked"] = ()
    shapes["cloud_point_encoder.mlp1.weight"], shapes["cloud_point_encoder.mlp1.bias"] = (Fl, 1024), (Fl,)
    for p in ("weight", "bias", "running_mean", "running_var"):
        shapes[f"cloud_point_encoder.bn6.{p}"] = (Fl,)
    shapes["cloud_point_encoder.bn6.num_batches_tracked"] = ()
    shapes["x_encoder.weight"], shapes["x_encoder.bias"] = (Fl, 6), (Fl,)
    in_dim = Fl * 2 + Fl * 2 + Fl * 2 + INSTANCE * 2
    for k, out in ((1, Fl), (2, Fl), (3, 6)):
        for prefix in (f"mlp{k}", f"conv{k}.nn"):  # EdgeConv(self.mlpK) registers the Sequential again as .nn
            shapes[f"{prefix}.0.weight"], shapes[f"{prefix}.0.bias"] = (Fl, in_dim), (Fl,)
            shapes[f"{prefix}.2.weight"], shapes[f"{prefix}.2.bias"] = (out, Fl), (out,)
    shapes["t_embed.0.W"] = (Fl // 2,)
    shapes["t_embed.1.weight"], shapes["t_embed.1.bias"] = (Fl, Fl), (Fl,)
    return shapes


def official_state_dict(feat_len: int = 32, seed: int = 0) -> dict[str, torch.Tensor]:
    """Seeded random tensors under the official names; convK.nn.* shares mlpK.*'s tensors, as saved."""
    gen = torch.Generator().manual_seed(seed)
    sd: dict[str, torch.Tensor] = {}
    for key, shape in official_shapes(feat_len).items():
        if key.startswith("conv") and ".nn." in key:
            sd[key] = sd[key.replace(f"conv{key[4]}.nn.", f"mlp{key[4]}.")]
        elif key.endswith("num_batches_tracked"):
            sd[key] = torch.tensor(1234)
        elif key.endswith("running_var"):
            sd[key] = torch.rand(shape, generator=gen) + 0.5
        elif key == "t_embed.0.W":
            sd[key] = torch.randn(shape, generator=gen) * 30.0  # GaussianFourierProjection(scale=30)
        elif len(shape) >= 2:
            sd[key] = torch.randn(shape, generator=gen) / math.sqrt(shape[1])
        else:
            sd[key] = torch.randn(shape, generator=gen) * 0.3
    return sd


def official_score(sd: dict, poses: torch.Tensor, t: float, pcs: torch.Tensor, inst: torch.Tensor) -> torch.Tensor:
    """Network.forward for one shape, literally: poses (P, 6), pcs (P, N, 3), inst (P, 20) -> (P, 6); float64."""
    sd = {k: v.double() for k, v in sd.items()}
    P = poses.shape[0]

    def bn(x, name):  # BatchNorm1d in eval mode, eps 1e-5
        shape = (1, -1, 1) if x.dim() == 3 else (1, -1)
        mean, var = sd[f"{name}.running_mean"].view(shape), sd[f"{name}.running_var"].view(shape)
        return (x - mean) / torch.sqrt(var + 1e-5) * sd[f"{name}.weight"].view(shape) + sd[f"{name}.bias"].view(shape)

    # MLP2
    x = pcs.permute(0, 2, 1)
    for k in range(1, 6):
        enc = "cloud_point_encoder"
        x = torch.relu(bn(F.conv1d(x, sd[f"{enc}.conv{k}.weight"], sd[f"{enc}.conv{k}.bias"]), f"{enc}.bn{k}"))
    x = x.max(dim=-1)[0]
    part_feat = torch.relu(bn(F.linear(x, sd["cloud_point_encoder.mlp1.weight"], sd["cloud_point_encoder.mlp1.bias"]),
                              "cloud_point_encoder.bn6"))
    # t is per node in the official code: (P, 1), squeezed for the embedding
    tt = torch.full((P, 1), t, dtype=torch.float64)
    x_proj = tt.squeeze(-1)[:, None] * sd["t_embed.0.W"][None, :] * 2 * math.pi
    t_embed = F.linear(torch.cat([torch.sin(x_proj), torch.cos(x_proj)], dim=-1), sd["t_embed.1.weight"],
                       sd["t_embed.1.bias"])
    t_embed = t_embed * torch.sigmoid(t_embed)
    # knn_graph(k = P - 1) has every other node; one node gets the single edge (0, 0)
    edges = [(j, i) for i in range(P) for j in range(P) if i != j] if P >= 2 else [(0, 0)]

    def edge_conv(h, k):  # EdgeConv(nn=mlpK), aggr "max": x_i' = max_j nn([x_i, x_j - x_i])
        out = [None] * P
        for j, i in edges:
            e = torch.cat([h[i], h[j] - h[i]])
            m = F.linear(torch.relu(F.linear(e, sd[f"mlp{k}.0.weight"], sd[f"mlp{k}.0.bias"])),
                         sd[f"mlp{k}.2.weight"], sd[f"mlp{k}.2.bias"])
            out[i] = m if out[i] is None else torch.maximum(out[i], m)
        return torch.stack(out)

    x = F.linear(poses, sd["x_encoder.weight"], sd["x_encoder.bias"])
    x = torch.relu(edge_conv(torch.cat([x, t_embed, part_feat, inst], dim=-1), 1))
    x = torch.relu(edge_conv(torch.cat([x, t_embed, part_feat, inst], dim=-1), 2))
    x = edge_conv(torch.cat([x, t_embed, part_feat, inst], dim=-1), 3)
    std = torch.sqrt((SIGMA ** (2 * tt) - 1.0) / 2.0 / math.log(SIGMA))  # utils.marginal_prob_std
    return x / (std + 1e-7)


def shape_inputs(P: int, N: int = 200, seed: int = 0):
    """Poses (P, 6), clouds (P, N, 3), instance labels (P, 20): parts 0..3 equivalent, then 4..5, others alone."""
    gen = torch.Generator().manual_seed(seed)
    poses = torch.randn(P, 6, generator=gen, dtype=torch.float64) * 2
    pcs = torch.randn(P, N, 3, generator=gen, dtype=torch.float64) * 0.3
    inst = torch.zeros(P, INSTANCE, dtype=torch.float64)
    for group in ([0, 1, 2, 3], [4, 5]):
        members = [p for p in group if p < P]
        if len(members) >= 2:
            for rank, p in enumerate(members):
                inst[p, rank] = 1.0
    return poses, pcs, inst


def save(obj, path: Path) -> Path:
    torch.save(obj, path)
    return path


def cli(*args: str, cwd: Path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("SCOREPA_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "scorepa_viz", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


# -- the imported network computes the official function ----------------------------------------
@pytest.mark.parametrize("P", [1, 2, 10])
def test_imported_network_matches_the_official_forward_per_edge(tmp_path, P):
    sd = official_state_dict(feat_len=32, seed=P)
    model, _ = import_official(save(sd, tmp_path / "chair.pth"), "chair")
    model = model.double()
    poses, pcs, inst = shape_inputs(P, seed=P)
    valid = torch.ones(1, P, dtype=torch.bool)
    for t in (1e-3, 0.05, 0.3, 0.7, 1.0):
        with torch.no_grad():
            ours = model(poses[None], torch.tensor([t], dtype=torch.float64), pcs[None], inst[None], valid)[0]
        ref = official_score(sd, poses, t, pcs, inst)
        torch.testing.assert_close(ours, ref, atol=1e-5, rtol=0, msg=f"P={P}, t={t}")


def test_imported_network_matches_the_official_forward_in_a_padded_batch(tmp_path):
    """Shapes of 1, 2 and 10 parts padded into one batch, each at its own t."""
    sd = official_state_dict(feat_len=32, seed=7)
    model, _ = import_official(save(sd, tmp_path / "table.pth"), "table")
    model = model.double()
    sizes, ts, N = (1, 2, 10), (0.02, 0.5, 0.9), 120
    poses, pcs, inst = torch.zeros(3, 10, 6, dtype=torch.float64), torch.zeros(3, 10, N, 3, dtype=torch.float64), \
        torch.zeros(3, 10, INSTANCE, dtype=torch.float64)
    valid = torch.zeros(3, 10, dtype=torch.bool)
    shapes = [shape_inputs(P, N, seed=10 + P) for P in sizes]
    for b, (P, (q, pc, ins)) in enumerate(zip(sizes, shapes)):
        poses[b, :P], pcs[b, :P], inst[b, :P], valid[b, :P] = q, pc, ins, True
    with torch.no_grad():
        ours = model(poses, torch.tensor(ts, dtype=torch.float64), pcs, inst, valid)
    for b, (P, (q, pc, ins)) in enumerate(zip(sizes, shapes)):
        torch.testing.assert_close(ours[b, :P], official_score(sd, q, ts[b], pc, ins), atol=1e-5, rtol=0)


def test_imported_network_matches_the_official_forward_at_the_paper_size(tmp_path):
    sd = official_state_dict(feat_len=256, seed=3)
    model, _ = import_official(save(sd, tmp_path / "lamp.pth"), "lamp")
    assert model.config == ModelConfig(feat_len=256, pointnet_channels=POINTNET, encoder_points=1000,
                                       graph="official", instance_label="official")
    model = model.double()
    poses, pcs, inst = shape_inputs(10, seed=3)
    with torch.no_grad():
        ours = model(poses[None], torch.tensor([0.1], dtype=torch.float64), pcs[None], inst[None],
                     torch.ones(1, 10, dtype=torch.bool))[0]
    torch.testing.assert_close(ours, official_score(sd, poses, 0.1, pcs, inst), atol=1e-5, rtol=0)


def test_equivalent_parts_are_told_apart_only_by_their_instance_labels(tmp_path):
    """Two copies of one part at one pose get different scores because of their labels, as officially."""
    sd = official_state_dict(feat_len=32, seed=5)
    model, _ = import_official(save(sd, tmp_path / "chair.pth"), "chair")
    model = model.double()
    poses, pcs, inst = shape_inputs(4, seed=5)  # parts 0..3 equivalent: ranks 0..3
    poses[1], pcs[1] = poses[0], pcs[0]
    with torch.no_grad():
        ours = model(poses[None], torch.tensor([0.4], dtype=torch.float64), pcs[None], inst[None],
                     torch.ones(1, 4, dtype=torch.bool))[0]
    torch.testing.assert_close(ours, official_score(sd, poses, 0.4, pcs, inst), atol=1e-5, rtol=0)
    assert not torch.allclose(ours[0], ours[1])


def test_feat_len_is_read_off_the_tensors(tmp_path):
    model, meta = import_official(save(official_state_dict(feat_len=48), tmp_path / "chair.pth"), "Chair")
    assert model.config.feat_len == 48 and not model.training
    assert meta["category"] == "chair" and meta["provenance"]["source"] == "official Score-PA"


# -- what is not the official Network is refused, in one line, with exit status 2 -----------------
def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, what its error message must name)."""
    sd = official_state_dict()
    missing = dict(sd)
    del missing["cloud_point_encoder.bn3.running_var"]
    unexpected = {**sd, "extra.weight": torch.zeros(3)}
    wrong_shape = {**sd, "mlp2.0.weight": torch.zeros(32, 100)}
    aliases_differ = {**sd, "conv1.nn.2.bias": sd["mlp1.2.bias"] + 1}
    marker = tmp_path / "code_ran"

    class RunsCode:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    return {
        "missing key": (save(missing, tmp_path / "missing.pth"), "cloud_point_encoder.bn3.running_var"),
        "unexpected key": (save(unexpected, tmp_path / "unexpected.pth"), "extra.weight"),
        "shape mismatch": (save(wrong_shape, tmp_path / "shape.pth"), "mlp2.0.weight"),
        "aliases differ": (save(aliases_differ, tmp_path / "alias.pth"), "conv1.nn.2.bias"),
        "a tensor": (save(torch.zeros(3), tmp_path / "tensor.pth"), "not a state dict"),
        "a list": (save([sd["x_encoder.weight"]], tmp_path / "list.pth"), "not a state dict"),
        "a non-tensor value": (save({**sd, "x_encoder.bias": [1.0]}, tmp_path / "value.pth"), "x_encoder.bias"),
        "a custom class": (save({"x": RunsCode()}, tmp_path / "pickle.pth"), "open"),
        "not a torch file": (tmp_path / "junk.pth", "junk.pth"),
        "no file": (tmp_path / "absent.pth", "no such file"),
    }


def test_every_bad_file_raises_an_import_error_naming_the_problem(tmp_path):
    bad = _bad_files(tmp_path)
    bad["not a torch file"][0].write_bytes(b"this is not a zip archive")
    for case, (path, named) in bad.items():
        with pytest.raises(OfficialImportError, match=None) as err:
            import_official(path, "chair")
        msg = str(err.value)
        assert named in msg and "\n" not in msg, f"{case}: {msg!r}"
    assert not (tmp_path / "code_ran").exists()  # the weights-only load never ran the pickle's code


@pytest.mark.parametrize("case", ["missing key", "unexpected key", "shape mismatch", "a tensor", "a list",
                                  "a custom class"])
@pytest.mark.slow
def test_cli_import_of_a_bad_file_exits_2_with_one_line(tmp_path, case):
    path, named = _bad_files(tmp_path)[case]
    out = tmp_path / "out.safetensors"
    r = cli("import-official", path, "--category", "chair", "--out", out, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scorepa-viz: error:") and named in lines[0], r.stderr
    assert not out.exists() and not (tmp_path / "code_ran").exists()


# -- round trips ---------------------------------------------------------------------------------
def test_export_then_import_gives_identical_tensors(tmp_path):
    sd = official_state_dict(feat_len=32, seed=11)
    model, _ = import_official(save(sd, tmp_path / "a.pth"), "chair")
    flags = export_official(model, tmp_path / "b.pth")
    assert flags == {"feat_len": 32, "sigma": SIGMA}
    back = torch.load(tmp_path / "b.pth", map_location="cpu", weights_only=True)
    assert list(back) == list(official_shapes(32))  # the official Network's own key order
    for k, v in sd.items():
        assert back[k].dtype == v.dtype and torch.equal(back[k], v), k
    assert back["mlp3.0.weight"].data_ptr() == back["conv3.nn.0.weight"].data_ptr()  # one module, two names
    again, _ = import_official(tmp_path / "b.pth", "chair")
    for k, v in model.state_dict().items():
        assert torch.equal(again.state_dict()[k], v), k


@pytest.mark.slow
def test_cli_round_trip_through_our_checkpoint(tmp_path):
    sd = official_state_dict(feat_len=32, seed=12)
    src = save(sd, tmp_path / "chair.pth")
    ckpt = tmp_path / "ckpts" / "chair_official.safetensors"
    r = cli("import-official", src, "--category", "chair", "--out", ckpt, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    meta = read_meta(ckpt)
    assert meta["category"] == "chair" and meta["kind"] == "score"
    assert meta["model"]["feat_len"] == 32 and meta["model"]["graph"] == "official"
    assert meta["model"]["instance_label"] == "official" and meta["model"]["encoder_points"] == 1000
    assert meta["provenance"] == {"source": "official Score-PA", "file": "chair.pth",
                                  "sha256": hashlib.sha256(src.read_bytes()).hexdigest()}
    assert load_checkpoint(ckpt, category="chair", kind="score").model.config.feat_len == 32
    r = cli("export-official", ckpt, "--out", tmp_path / "model.pth", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "--feat_len 32" in r.stdout and "--sigma 25" in r.stdout
    back = torch.load(tmp_path / "model.pth", map_location="cpu", weights_only=True)
    assert set(back) == set(sd)
    for k, v in sd.items():
        assert torch.equal(back[k], v), k


@pytest.mark.parametrize("change", [{"graph": "self-loops"}, {"instance_label": "rank"},
                                    {"pointnet_channels": (16, 32)}, {"encoder_points": 256}])
def test_export_refuses_a_network_the_official_code_cannot_run(tmp_path, change):
    cfg = ModelConfig(**{**dict(feat_len=32, pointnet_channels=POINTNET, encoder_points=1000), **change})
    with pytest.raises(OfficialExportError, match=next(iter(change))):
        export_official(ScoreNet(cfg), tmp_path / "x.pth")
    assert not (tmp_path / "x.pth").exists()
