"""The score network: equivariance over parts, padding invariance, the per-node EdgeConv, the loss."""

import math
from dataclasses import replace

import pytest
import torch

from scorepa_viz.loss import dsm_loss
from scorepa_viz.checkpoint import load_checkpoint, save_checkpoint
from scorepa_viz.model import NETS, EdgeConv, ModelConfig, ScoreNet

SMALL = ModelConfig(feat_len=32, pointnet_channels=(16, 32), encoder_points=64)


def make_inputs(B=2, P=5, N=64, seed=0):
    gen = torch.Generator().manual_seed(seed)
    pcs = torch.randn(B, P, N, 3, generator=gen)
    instance = torch.zeros(B, P, 20)
    instance[..., 0] = 1
    poses = torch.randn(B, P, 6, generator=gen)
    t = torch.rand(B, generator=gen) * 0.9 + 0.05
    return pcs, instance, poses, t


# Each net, and the attention net with relative values (issue 26's lever), for the tests every net must pass.
VARIANTS = (*NETS, "attention+relative_values")


def small_model(seed=0, net="edgeconv"):
    """A small ScoreNet of net `net` (a VARIANTS name: "attention+relative_values" sets that field too)."""
    torch.manual_seed(seed)
    net, *flags = net.split("+")
    return ScoreNet(replace(SMALL, net=net, **{f: True for f in flags})).eval()


@pytest.mark.parametrize("net", VARIANTS)
def test_output_is_permutation_equivariant_over_parts(net):
    model = small_model(net=net)
    pcs, inst, poses, t = make_inputs()
    valid = torch.ones(2, 5, dtype=torch.bool)
    perm = torch.tensor([3, 0, 4, 1, 2])
    with torch.no_grad():
        out = model(poses, t, pcs, inst, valid)
        out_p = model(poses[:, perm], t, pcs[:, perm], inst[:, perm], valid)
    assert torch.allclose(out[:, perm], out_p, atol=1e-5)


@pytest.mark.parametrize("net", VARIANTS)
def test_padding_never_changes_a_real_part(net):
    model = small_model(net=net)
    pcs, inst, poses, t = make_inputs(B=1, P=4)
    valid = torch.ones(1, 4, dtype=torch.bool)
    pad = 3
    pcs_p = torch.cat([pcs, torch.randn(1, pad, pcs.shape[2], 3) * 50], 1)
    inst_p = torch.cat([inst, torch.rand(1, pad, 20)], 1)
    poses_p = torch.cat([poses, torch.randn(1, pad, 6) * 100], 1)
    valid_p = torch.cat([valid, torch.zeros(1, pad, dtype=torch.bool)], 1)
    with torch.no_grad():
        out = model(poses, t, pcs, inst, valid)
        out_p = model(poses_p, t, pcs_p, inst_p, valid_p)
    assert torch.allclose(out, out_p[:, :4], atol=1e-5)
    assert torch.all(out_p[:, 4:] == 0)


def test_padding_never_changes_a_real_part_in_training_mode():
    """BatchNorm sees only real parts, so batch statistics don't depend on padding either."""
    model = small_model().train()
    pcs, inst, poses, t = make_inputs(B=1, P=4)
    valid = torch.ones(1, 4, dtype=torch.bool)
    pcs_p = torch.cat([pcs, torch.randn(1, 2, pcs.shape[2], 3) * 50], 1)
    valid_p = torch.cat([valid, torch.zeros(1, 2, dtype=torch.bool)], 1)
    f = model.encode_parts(pcs, valid)
    f_p = model.encode_parts(pcs_p, valid_p)
    assert torch.allclose(f, f_p[:, :4], atol=1e-5)


def test_per_node_edgeconv_equals_the_per_edge_reference():
    torch.manual_seed(1)
    conv = EdgeConv(in_dim=12, hidden=16, out_dim=8)
    x = torch.randn(3, 6, 12)
    valid = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 1, 1, 0, 0, 0], [1, 0, 0, 0, 0, 0]], dtype=torch.bool)
    assert torch.allclose(conv(x, valid), conv.forward_reference(x, valid), atol=1e-5)


def test_score_equals_reference_with_cached_condition():
    model = small_model()
    pcs, inst, poses, t = make_inputs(B=3, P=6)
    valid = torch.ones(3, 6, dtype=torch.bool)
    valid[1, 4:] = False
    with torch.no_grad():
        cond = model.condition(pcs, inst, valid)
        fast = model.score(poses, t, cond)
        ref = model.score_reference(poses, t, cond)
    assert torch.allclose(fast, ref, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("net", NETS)
def test_condition_repeat_gives_k_identical_copies_per_shape(net):
    model = small_model(net=net)
    pcs, inst, poses, t = make_inputs(B=2, P=3)
    valid = torch.ones(2, 3, dtype=torch.bool)
    with torch.no_grad():
        cond = model.condition(pcs, inst, valid).repeat(4)
        out = model.score(poses.repeat_interleave(4, 0), t.repeat_interleave(4), cond)
    assert out.shape == (8, 3, 6)
    assert torch.allclose(out[0], out[3]) and torch.allclose(out[4], out[7])


def test_output_scales_as_one_over_sigma_t():
    """The last layer is divided by sigma_t: zeroing time features isolates the 1 / sigma_t factor."""
    model = small_model()
    for p in model.time_embed.parameters():
        torch.nn.init.zeros_(p)
    pcs, inst, poses, _ = make_inputs(B=1)
    valid = torch.ones(1, 5, dtype=torch.bool)
    with torch.no_grad():
        a = model(poses, torch.tensor([0.3]), pcs, inst, valid)
        b = model(poses, torch.tensor([0.8]), pcs, inst, valid)
    ratio = model.sde.marginal_std(torch.tensor(0.8)) / model.sde.marginal_std(torch.tensor(0.3))
    assert torch.allclose(a, b * ratio, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("net", NETS)
def test_dsm_loss_ignores_padding_and_trains_down(net):
    torch.manual_seed(0)
    model = ScoreNet(replace(SMALL, net=net)).train()
    pcs, inst, poses, _ = make_inputs(B=4, P=4)
    valid = torch.ones(4, 4, dtype=torch.bool)
    valid[2:, 3] = False
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for step in range(60):
        cond = model.condition(pcs, inst, valid)
        loss = dsm_loss(model, cond, poses, noise_levels=4, generator=torch.Generator().manual_seed(step % 4))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-10:]) / 10 < 0.8 * sum(losses[:10]) / 10


def test_log_std_time_sampling_puts_the_asked_share_on_small_sigma():
    from scorepa_viz.loss import sample_times
    from scorepa_viz.sde import VESDE

    sde = VESDE()
    gen = torch.Generator().manual_seed(0)
    uniform = sde.marginal_std(sample_times(sde, 50_000, generator=gen))
    mixed = sde.marginal_std(sample_times(sde, 50_000, log_std_frac=0.5, generator=gen))
    # Uniform t: P(sigma_t < 0.1) = t(0.1) ~ 0.0097. Log-uniform on [0.01, sigma_1]: 2.30 / 6.89 of its share.
    assert abs(float((uniform < 0.1).float().mean()) - float(sde.time_of_std(torch.tensor(0.1)))) < 0.003
    expect = 0.5 * float(sde.time_of_std(torch.tensor(0.1))) + 0.5 * math.log(10) / math.log(sde.prior_std() / 0.01)
    assert abs(float((mixed < 0.1).float().mean()) - expect) < 0.01
    assert float(mixed.min()) >= float(sde.marginal_std(torch.tensor(1e-5))) - 1e-9
    assert float(mixed.max()) <= sde.prior_std() + 1e-6


def _independent_edgeconv(conv, x, valid):
    """Per-edge EdgeConv over the official graph, written edge by edge: each real part takes the max
    message from every other real part, and a lone part from itself."""
    B, P, _ = x.shape
    out = torch.zeros(B, P, conv.lin2.out_features)
    for b in range(B):
        real = [i for i in range(P) if valid[b, i]]
        for i in real:
            sources = [j for j in real if j != i] or [i]
            msgs = [conv.lin2(torch.relu(conv.lin1(torch.cat([x[b, i], x[b, j] - x[b, i]])))) for j in sources]
            out[b, i] = torch.stack(msgs).amax(0)
    return out


def test_official_graph_has_no_self_edges_except_for_a_lone_part():
    torch.manual_seed(2)
    conv = EdgeConv(in_dim=12, hidden=16, out_dim=8)
    x = torch.randn(3, 5, 12)
    valid = torch.tensor([[1, 1, 1, 1, 1], [1, 1, 0, 0, 0], [1, 0, 0, 0, 0]], dtype=torch.bool)
    with torch.no_grad():
        ref = _independent_edgeconv(conv, x, valid)
        assert torch.allclose(conv(x, valid, "official"), ref, atol=1e-5)
        assert torch.allclose(conv.forward_reference(x, valid, "official"), ref, atol=1e-5)
        # With self-loops a two-part shape's answer differs (its own message can win the max).
        assert not torch.allclose(conv(x, valid, "self-loops")[:2], ref[:2], atol=1e-5)


def test_rank_instance_labels_give_a_part_without_equivalents_the_first_one_hot():
    from scorepa_viz.model import instance_labels

    inst = torch.zeros(1, 3, 20)
    inst[0, 1, 0] = inst[0, 2, 1] = 1  # parts 1 and 2 are equivalent, part 0 stands alone
    valid = torch.ones(1, 3, dtype=torch.bool)
    rank = instance_labels(inst, valid, "rank")
    assert rank[0, 0, 0] == 1 and torch.equal(rank[0, 1:], inst[0, 1:])
    assert torch.equal(instance_labels(inst, valid, "official"), inst)


def test_configs_without_graph_fields_load_as_the_first_shipped_checkpoints():
    d = ModelConfig().to_dict()
    del d["graph"], d["instance_label"]
    old = ModelConfig.from_dict(d)
    assert old.graph == "self-loops" and old.instance_label == "rank"
    assert ModelConfig.from_dict(ModelConfig().to_dict()) == ModelConfig()
    assert ModelConfig().graph == "official" and ModelConfig().instance_label == "official"


def test_the_encoder_sees_the_same_features_whatever_order_a_cloud_is_stored_in():
    """More points than the encoder takes: a fixed random subset, so a cloud stored sorted (as real
    data may be) is not cut to one corner of the part."""
    from scorepa_viz.model import encoder_subset

    pts = torch.randn(1000, 3)
    sorted_pts = pts[torch.argsort(pts[:, 0])]  # stored face by face, say: sorted along x
    sub = encoder_subset(sorted_pts, 128)
    assert sub.shape == (128, 3)
    # The first 128 sorted points are all on the low-x side; a random subset spans the part.
    assert sorted_pts[:128, 0].max() < 0 < sub[:, 0].max()
    assert torch.equal(encoder_subset(sorted_pts, 128), sub)  # fixed: the same subset every call
    assert encoder_subset(pts, 2000) is pts


def test_the_attention_net_sees_where_parts_are_relative_to_each_other():
    """Moving one part changes the score of the others (through attention and the relative bias),
    and the relative bias alone depends on translation differences, not on where the shape is."""
    model = small_model(net="attention")
    pcs, inst, poses, t = make_inputs(B=1, P=4)
    valid = torch.ones(1, 4, dtype=torch.bool)
    moved = poses.clone()
    moved[0, 0, :3] += 0.5
    with torch.no_grad():
        cond = model.condition(pcs, inst, valid)
        a, b = model.score(poses, t, cond), model.score(moved, t, cond)
        shifted = poses[..., :3] + torch.tensor([1.0, -2.0, 0.5])
        bias = model.attention.logit_bias(poses[..., :3], valid)
    assert (a[0, 1:] - b[0, 1:]).abs().max() > 1e-4
    assert torch.allclose(bias, model.attention.logit_bias(shifted, valid), atol=1e-5)


@pytest.mark.parametrize("net", [v for v in VARIANTS if v.startswith("attention")])
def test_an_attention_checkpoint_saves_and_loads_the_same_function(tmp_path, net):
    model = small_model(net=net)
    save_checkpoint(tmp_path / "a.safetensors", model, {"category": "chair", "kind": "score"})
    loaded = load_checkpoint(tmp_path / "a.safetensors", category="chair", kind="score").model
    assert loaded.config.net == "attention"
    assert loaded.config.relative_values is ("relative_values" in net)
    pcs, inst, poses, t = make_inputs(B=1, P=3)
    valid = torch.ones(1, 3, dtype=torch.bool)
    with torch.no_grad():
        assert torch.allclose(model(poses, t, pcs, inst, valid), loaded(poses, t, pcs, inst, valid))


def test_an_unknown_net_is_a_one_line_error():
    with pytest.raises(ValueError, match="unknown net 'mlp'"):
        ModelConfig(net="mlp")



def test_relative_values_carry_where_parts_sit_from_each_other_and_leave_the_shipped_net_as_it_was():
    plain, rel = small_model(net="attention"), small_model(net="attention+relative_values")
    assert not any("rel_value" in n or "pair_in" in n for n, _ in plain.named_parameters())  # shipped weights load
    assert all(b.rel_value is not None for b in rel.attention.blocks)
    pcs, inst, poses, t = make_inputs(B=1, P=4)
    trans = poses[..., :3]
    shifted = trans + torch.tensor([1.0, -2.0, 0.5])
    with torch.no_grad():
        assert torch.allclose(rel.attention.pair_features(trans), rel.attention.pair_features(shifted), atol=1e-5)
        # The relative values change the score: zeroing them gives another function.
        valid = torch.ones(1, 4, dtype=torch.bool)
        a = rel(poses, t, pcs, inst, valid)
        for block in rel.attention.blocks:
            block.rel_value.weight.zero_(), block.rel_value.bias.zero_()
        assert (a - rel(poses, t, pcs, inst, valid)).abs().max() > 1e-5
    assert ModelConfig.from_dict({k: v for k, v in replace(SMALL, net="attention").to_dict().items()
                                  if k != "relative_values"}).relative_values is False
