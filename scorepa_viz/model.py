"""The Score-PA score network S_theta(Q, t | P) (paper §3.2), sized like the official implementation.

PointNet part encoder -> per-part feature; pose encoder (linear 6 -> F); Gaussian Fourier time
embedding + linear + swish; a 20-d instance one-hot among equivalent parts; three EdgeConv layers
over the fully connected part graph, each fed [h, time embedding, part feature, instance label];
a 6-D output divided by sigma_t.

Batches are padded: poses (B, P, 6), part clouds (B, P, N, 3), valid (B, P) bool.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from .constants import INSTANCE_DIM
from .part_attention import PartAttention
from .sde import VESDE


class NetConfig:
    """JSON round trip for the network-size dataclasses (tuples are stored as lists).

    `LEGACY`: values of fields added after the first checkpoints were shipped, used when a stored
    config lacks them, so that an older checkpoint loads exactly as it was trained.
    """

    LEGACY: dict = {}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pointnet_channels"] = list(self.pointnet_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict):
        d = {**cls.LEGACY, **d}
        d["pointnet_channels"] = tuple(d["pointnet_channels"])
        return cls(**d)


GRAPHS = ("official", "self-loops")
EDGE_PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}  # None: the network's own dtype
BF16_MIN_EDGES = 400  # B x P x P; K = 10 of a 10-part shape is 1000 (0.76 s against 1.04 s), K = 1 is 100 (slower)
INSTANCE_LABELS = ("official", "rank")
NETS = ("edgeconv", "attention")  # the paper's EdgeConv graph network, or part attention (part_attention.py)


def instance_labels(instance: torch.Tensor, valid: torch.Tensor, convention: str) -> torch.Tensor:
    """The instance label a network was trained with, from the data's official one.

    instance: (B, P, I) as `data.dataset.collate` makes it: the official convention, a one-hot of a
    part's rank among its equivalent parts, all zeros for a part without an equivalent.
    "rank" (the first shipped checkpoints) gave such a part the rank-0 one-hot instead.
    """
    if convention == "official":
        return instance
    if convention != "rank":
        raise ValueError(f"unknown instance-label convention {convention!r}; expected one of {INSTANCE_LABELS}")
    alone = valid.bool() & (instance.sum(-1) == 0)  # (B, P)
    out = instance.clone()
    out[..., 0] = torch.where(alone, torch.ones_like(out[..., 0]), out[..., 0])
    return out


def edge_mask(valid: torch.Tensor, graph: str) -> torch.Tensor | None:
    """Which edges j -> i carry a message: (B, P) valid -> (B, P_i, P_j) bool, or None for all of them.

    "official": every other real part (the official code's knn_graph with k = P - 1, which has no
    self-loops), and the self-loop alone for a one-part shape. "self-loops": every real part,
    itself included (the first shipped checkpoints).
    """
    if graph not in GRAPHS:
        raise ValueError(f"unknown graph {graph!r}; expected one of {GRAPHS}")
    B, P = valid.shape
    valid = valid.bool()
    if graph == "self-loops":
        return None if bool(valid.all()) else valid[:, None, :].expand(B, P, P)
    eye = torch.eye(P, dtype=torch.bool, device=valid.device)
    many = valid.sum(1) >= 2  # (B,)
    return valid[:, None, :] & ~(eye[None] & many[:, None, None])


@dataclass(frozen=True)
class ModelConfig(NetConfig):
    """Sizes of the score network. Defaults are the paper-sized network."""

    feat_len: int = 256  # official `feat_len`: part feature, pose code, time code and hidden width
    pointnet_channels: tuple[int, ...] = (64, 64, 64, 128, 1024)  # vanilla PointNet per-point MLP
    instance_dim: int = INSTANCE_DIM  # one-hot index of a part among its equivalent copies (max 20 parts)
    num_edgeconv: int = 3
    fourier_scale: float = 30.0  # Song et al.'s Gaussian Fourier features scale
    encoder_points: int = 1000  # points per part seen by the encoder (a CPU model may use fewer)
    graph: str = "official"  # see `edge_mask`; "self-loops" for the first shipped checkpoints
    instance_label: str = "official"  # see `instance_labels`; "rank" for the first shipped checkpoints
    net: str = "edgeconv"  # the paper's; "attention": self-attention over part tokens (not the paper's)
    heads: int = 4  # attention heads (net "attention" only)
    attention_layers: int = 4  # attention blocks (net "attention" only)
    relative_bias: bool = True  # attention logits biased by relative part translation (net "attention")
    relative_values: bool = False  # attention messages carry relative part translation too (net "attention")

    LEGACY = {"graph": "self-loops", "instance_label": "rank"}

    def __post_init__(self):
        if self.graph not in GRAPHS:
            raise ValueError(f"unknown graph {self.graph!r}; expected one of {GRAPHS}")
        if self.instance_label not in INSTANCE_LABELS:
            raise ValueError(f"unknown instance_label {self.instance_label!r}; expected one of {INSTANCE_LABELS}")
        if self.net not in NETS:
            raise ValueError(f"unknown net {self.net!r}; expected one of {NETS}")
        if self.net == "attention" and self.feat_len % self.heads:
            raise ValueError(f"feat_len {self.feat_len} is not a multiple of heads {self.heads}")


def encoder_subset(part_pcs: torch.Tensor, n: int) -> torch.Tensor:
    """Clouds (..., N, 3) cut to a fixed random subset of n points (..., min(N, n), 3).

    Not the first n points: a cloud's stored order need not be random (real data may list its
    points face by face), and training draws random subsets too.
    """
    N = part_pcs.shape[-2]
    if n >= N:
        return part_pcs
    keep = torch.randperm(N, generator=torch.Generator().manual_seed(0))[:n].to(part_pcs.device)
    return part_pcs[..., keep, :]


class PointNetEncoder(nn.Module):
    """Vanilla PointNet: shared per-point MLP with BatchNorm, max-pool, linear to feat_len."""

    def __init__(self, channels: tuple[int, ...], feat_len: int):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c in channels:
            layers += [nn.Conv1d(c_in, c, 1), nn.BatchNorm1d(c), nn.ReLU()]
            c_in = c
        self.point_mlp = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(c_in, feat_len), nn.BatchNorm1d(feat_len), nn.ReLU())

    def forward(self, pcs: torch.Tensor) -> torch.Tensor:
        """pcs: (M, N, 3) part clouds -> (M, feat_len).

        The kernel-1 Conv1d layers run as one matmul over all M*N points, channels last, and
        BatchNorm1d over the same (M*N, C) rows: the same function and statistics as
        `Sequential(Conv1d, BatchNorm1d, ReLU)` on (M, C, N) (the weights stay Conv1d's, so
        checkpoints are unchanged), about 1.7x faster forward and backward on the CPU
        (benchmarks/train.py). The max-pool takes `max` with indices, whose backward scatters to
        the winners instead of building a mask over every point.
        """
        M, N, _ = pcs.shape
        x = pcs.reshape(M * N, 3)
        for layer in self.point_mlp:
            if isinstance(layer, nn.Conv1d):
                x = nn.functional.linear(x, layer.weight.squeeze(-1), layer.bias)  # (M*N, C)
            else:
                x = layer(x)  # BatchNorm1d on (rows, C) normalises per channel, as on (M, C, N)
        pooled = x.reshape(M, N, -1).max(dim=1).values  # (M, C)
        return self.head(pooled)

    def forward_reference(self, pcs: torch.Tensor) -> torch.Tensor:
        """The layer-by-layer form on (M, C, N), as the official code runs it (for tests/benchmarks)."""
        x = self.point_mlp(pcs.transpose(1, 2))  # (M, C, N)
        return self.head(x.amax(dim=-1))


class GaussianFourierProjection(nn.Module):
    """Fixed random Fourier features of t (Song et al. 2021)."""

    def __init__(self, dim: int, scale: float):
        super().__init__()
        self.register_buffer("W", torch.randn(dim // 2) * scale)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        proj = t[:, None] * self.W[None, :] * (2 * math.pi)
        return torch.cat([torch.sin(proj), torch.cos(proj)], dim=-1)


class EdgeConv(nn.Module):
    """h_i' = max_j MLP([x_i, x_j - x_i]) over the edges j -> i of the part graph (see `edge_mask`).

    MLP = Linear(2D, H) -> ReLU -> Linear(H, out). The first layer is linear in [x_i, x_j - x_i], so
    W [x_i, x_j - x_i] = (W_a - W_b) x_i + W_b x_j: it is computed per node and broadcast over edges,
    the same function with far fewer FLOPs than the per-edge form (`forward_reference`).
    A one-part shape keeps its self-edge under either graph, so it still has a message.
    """

    def __init__(self, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.lin1 = nn.Linear(2 * in_dim, hidden)
        self.lin2 = nn.Linear(hidden, out_dim)
        self.in_dim = in_dim

    def node_terms(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (..., D) -> (centre term (W_a - W_b) x + b, neighbour term W_b x), each (..., H)."""
        (w,) = self.split_weights((self.in_dim,))
        centre, neigh = (x @ w).chunk(2, dim=-1)
        return centre + self.lin1.bias, neigh

    def aggregate(self, centre: torch.Tensor, neigh: torch.Tensor, valid: torch.Tensor | None,
                  edges: torch.Tensor | None = None) -> torch.Tensor:
        """centre, neigh: (B, P, H); valid: (B, P), or None when every part is real; edges: (B, P, P)
        from `edge_mask`, or None for every edge -> (B, P, out)."""
        edge = torch.relu(centre[:, :, None, :] + neigh[:, None, :, :])  # (B, P_i, P_j, H)
        msg = self.lin2(edge)  # (B, P_i, P_j, out)
        if edges is not None:
            msg = msg.masked_fill(~edges[..., None], float("-inf"))
        # Under autograd, max with indices: its backward scatters to the winning edge, where amax's
        # builds and normalises a tie mask over every edge (benchmarks/train.py). amax is faster without.
        out = msg.max(dim=2).values if msg.requires_grad else msg.amax(dim=2)
        return out if valid is None else out.masked_fill(~valid[..., None], 0.0)

    def aggregate_inference(self, centre: torch.Tensor, neigh: torch.Tensor, invalid: torch.Tensor | None,
                            blocked: torch.Tensor | None, no_self: bool = False,
                            weight: torch.Tensor | None = None) -> torch.Tensor:
        """`aggregate` without autograd, in fewer passes over the (B, P, P, H) edge tensor.

        invalid: (B, P, 1) padded parts, or None; blocked: (B, P, P, 1) float, -inf on the edges that
        carry no message (`~edge_mask`) and 0 elsewhere, or None; no_self: the only blocked edges are
        the self-loops (the official graph without padding), written as -inf on the diagonal alone
        instead of an add over every edge. In-place ReLU and mask (an add of -inf: a broadcast
        masked_fill_ is 5x slower), and lin2's bias added after the max: max_j (m_j + b) =
        max_j m_j + b exactly, as float rounding is monotonic. weight: lin2's (H, out) weight in the
        dtype to compute the edges in (default: lin2.weight.T); with bfloat16 the edge tensor and its
        matmul run in bfloat16 and the result comes back in centre's dtype.
        """
        B, P, H = centre.shape
        dtype = centre.dtype
        if weight is None:
            weight = self.lin2.weight.T
        edge = (centre[:, :, None, :] + neigh[:, None, :, :]).relu_()  # (B, P_i, P_j, H)
        if weight.dtype != dtype:  # summed and rectified in float32 (bfloat16 elementwise ops are slower), then cast
            edge = edge.to(weight.dtype)
        msg = (edge.view(-1, H) @ weight).view(B, P, P, -1)  # (B, P_i, P_j, out)
        if no_self:
            msg.diagonal(dim1=1, dim2=2).fill_(float("-inf"))
        elif blocked is not None:
            msg.add_(blocked.to(msg.dtype))
        out = msg.amax(dim=2).to(dtype).add_(self.lin2.bias)
        return out if invalid is None else out.masked_fill_(invalid, 0.0)

    def split_weights(self, widths: tuple[int, ...]) -> list[torch.Tensor]:
        """lin1 as per-node weights: for each input block of the given widths, (width, 2H) mapping it
        to [centre term | neighbour term]."""
        w_a, w_b = self.lin1.weight[:, : self.in_dim], self.lin1.weight[:, self.in_dim :]
        both = torch.cat([w_a - w_b, w_b], dim=0)  # (2H, D)
        return [blk.T.contiguous() for blk in both.split(list(widths), dim=1)]

    def forward(self, x: torch.Tensor, valid: torch.Tensor, graph: str = "official") -> torch.Tensor:
        """x: (B, P, D), valid: (B, P) -> (B, P, out)."""
        centre, neigh = self.node_terms(x)
        return self.aggregate(centre, neigh, valid.bool(), edge_mask(valid, graph))

    def forward_reference(self, x: torch.Tensor, valid: torch.Tensor, graph: str = "official") -> torch.Tensor:
        """The straightforward per-edge form, as the official code computes it (for tests/benchmarks)."""
        B, P, D = x.shape
        x_i = x[:, :, None, :].expand(B, P, P, D)
        x_j = x[:, None, :, :].expand(B, P, P, D)
        msg = self.lin2(torch.relu(self.lin1(torch.cat([x_i, x_j - x_i], dim=-1))))  # (B, P, P, out)
        edges = edge_mask(valid, graph)
        if edges is not None:
            msg = msg.masked_fill(~edges[..., None], float("-inf"))
        return msg.amax(dim=2).masked_fill(~valid.bool()[..., None], 0.0)


def _cached_for(cache: dict, t: torch.Tensor) -> bool:
    """Whether the time terms kept in a Condition's `cache` were computed for exactly these times t (B,)."""
    last = cache.get("t")
    return last is not None and last.shape == t.shape and last.dtype == t.dtype and torch.equal(last, t)


@dataclass
class Condition:
    """What the network needs from the parts, computed once per shape and reused at every step.

    part_feat: (B, P, F) PointNet features; instance: (B, P, I) the network's instance labels;
    valid: (B, P) bool; edges: (B, P, P) bool from `edge_mask`, or None when every edge is used.
    cond_terms: per EdgeConv layer, the contributions of [part_feat, instance] (and lin1's bias) to
    the per-node centre and neighbour terms, which never change during sampling.
    """

    part_feat: torch.Tensor
    instance: torch.Tensor
    valid: torch.Tensor
    cond_terms: list[torch.Tensor]  # per layer (B, P, 2H): [centre | neighbour] terms of the static inputs + bias
    layer_weights: list[torch.Tensor]  # per layer (F, 2H): h -> [centre | neighbour]
    time_weight: torch.Tensor  # (F, L * 2H): the time embedding's terms of all L layers in one matmul
    all_valid: bool = False  # no padding: masking can be skipped
    graph: str = "official"
    edges: torch.Tensor | None = None
    # Derived tensors of the no-grad score (masks, and the time terms of the last t seen); never
    # copied by `subset` / `repeat`, which build a fresh Condition.
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    def subset(self, rows: torch.Tensor, max_parts: int) -> "Condition":
        """Shapes `rows` only, cut to their first max_parts slots (padding beyond them dropped)."""
        sel = lambda x: x[rows, :max_parts]  # noqa: E731
        valid = sel(self.valid)
        return Condition(sel(self.part_feat), sel(self.instance), valid, [sel(c) for c in self.cond_terms],
                         self.layer_weights, self.time_weight, bool(valid.all()), self.graph,
                         edge_mask(valid, self.graph))

    def repeat(self, k: int) -> "Condition":
        """Repeat each shape k times along the batch: (B, ...) -> (B * k, ...), shape-major."""
        rep = lambda x: x.repeat_interleave(k, dim=0)  # noqa: E731
        return Condition(rep(self.part_feat), rep(self.instance), rep(self.valid),
                         [rep(c) for c in self.cond_terms], self.layer_weights, self.time_weight, self.all_valid,
                         self.graph, None if self.edges is None else rep(self.edges))


class ScoreNet(nn.Module):
    """S_theta(Q, t | P): (B, P, 6) poses at time t (B,) -> (B, P, 6) score estimate."""

    def __init__(self, config: ModelConfig = ModelConfig(), sde: VESDE = VESDE()):
        super().__init__()
        self.config = config
        self.sde = sde
        F, I = config.feat_len, config.instance_dim
        self.part_encoder = PointNetEncoder(config.pointnet_channels, F)
        self.pose_encoder = nn.Linear(6, F)
        self.time_embed = nn.Sequential(GaussianFourierProjection(F, config.fourier_scale), nn.Linear(F, F))
        if config.net == "attention":
            self.attention = PartAttention(F, I, F, config.heads, config.attention_layers, config.relative_bias,
                                           config.relative_values)
            self.convs = nn.ModuleList()
        else:
            in_dim = F + F + F + I  # [h, time embedding, part feature, instance label]
            outs = [F] * (config.num_edgeconv - 1) + [6]
            self.convs = nn.ModuleList(EdgeConv(in_dim, F, o) for o in outs)
        # The dtype of the edge MLP's second matmul in the no-grad score (`set_edge_precision`), None for
        # the network's own; not stored in checkpoints.
        self.edge_dtype: torch.dtype | None = None

    def set_edge_precision(self, precision: str) -> None:
        """"fp32" (default: the exact function) or "bf16": the no-grad score casts its (B, P, P, H)
        edge tensors (summed and rectified in float32) to bfloat16 for their matmul, nine tenths of a
        sampler update's arithmetic, and runs the node-term matmuls in bfloat16 too: about 8x the
        float32 matmul rate on a CPU with AMX, used once the batch has at least BF16_MIN_EDGES edges
        (see the README's speed section). Training (autograd) is unaffected; the shipped checkpoints
        were trained under bfloat16 autocast."""
        if precision not in EDGE_PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {tuple(EDGE_PRECISIONS)}")
        self.edge_dtype = EDGE_PRECISIONS[precision]

    # -- conditioning --------------------------------------------------------------------------
    def encode_parts(self, part_pcs: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """part_pcs: (B, P, N, 3), valid: (B, P) -> (B, P, F); padded parts get zeros.

        Only real parts go through the encoder, so padding never changes BatchNorm statistics.
        Clouds of more than `encoder_points` points are cut to a fixed random subset of that size.
        """
        B, P, N, _ = part_pcs.shape
        part_pcs = encoder_subset(part_pcs, self.config.encoder_points)
        feats = part_pcs.new_zeros(B, P, self.config.feat_len)
        feats[valid] = self.part_encoder(part_pcs[valid]).to(feats.dtype)  # autocast may give bf16
        return feats

    def condition(self, part_pcs: torch.Tensor, instance: torch.Tensor, valid: torch.Tensor) -> Condition:
        """Everything that depends on the parts only: (B, P, N, 3), (B, P, I), (B, P) -> Condition."""
        part_feat = self.encode_parts(part_pcs, valid)
        return self.condition_from_features(part_feat, instance, valid)

    def condition_from_features(self, part_feat: torch.Tensor, instance: torch.Tensor, valid: torch.Tensor) -> Condition:
        """Condition from precomputed part features (B, P, F); instance (B, P, I) in the data's convention."""
        F, I = self.config.feat_len, self.config.instance_dim
        instance = instance_labels(instance, valid, self.config.instance_label)
        if self.config.net == "attention":  # one static token per part; no per-layer edge terms
            valid = valid.bool()
            return Condition(part_feat, instance, valid, [self.attention.static_tokens(part_feat, instance)], [],
                             part_feat.new_zeros(0), bool(valid.all()), self.config.graph, None)
        static = torch.cat([part_feat, instance], dim=-1)  # (B, P, F + I)
        terms, weights, time_weights = [], [], []
        for conv in self.convs:
            w_h, w_t, w_s = conv.split_weights((F, F, F + I))  # inputs: [h, time embedding, static]
            bias = torch.cat([conv.lin1.bias, torch.zeros_like(conv.lin1.bias)])  # the bias belongs to the centre term
            terms.append(static @ w_s + bias)
            weights.append(w_h)
            time_weights.append(w_t)
        valid = valid.bool()
        return Condition(part_feat, instance, valid, terms, weights, torch.cat(time_weights, dim=1), bool(valid.all()),
                         self.config.graph, edge_mask(valid, self.config.graph))

    # -- score ---------------------------------------------------------------------------------
    def score(self, poses: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """poses: (B, P, 6), t: (B,) -> score (B, P, 6); zero on padded parts."""
        if self.config.net == "attention":
            return self.score_attention(poses, t, cond)
        if not torch.is_grad_enabled():
            return self._score_inference(poses, t, cond)
        return self.score_autograd(poses, t, cond)

    def score_autograd(self, poses: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """`score` for training: plain out-of-place ops (also the pre-issue-14 inference path, which
        benchmarks/sampler.py times as "before")."""
        temb = self.time_embed(t)
        temb = temb * torch.sigmoid(temb)  # swish
        h = self.pose_encoder(poses)  # (B, P, F)
        mask = None if cond.all_valid else cond.valid
        # The time embedding is shared by a shape's parts: its terms for every layer in one matmul.
        t_terms = (temb @ cond.time_weight).chunk(len(self.convs), dim=-1)  # L x (B, 2H)
        for k, conv in enumerate(self.convs):
            # One matmul gives both per-node terms of h.
            terms = torch.addmm(cond.cond_terms[k].flatten(0, 1), h.flatten(0, 1), cond.layer_weights[k])
            terms = terms.view(h.shape[0], h.shape[1], -1) + t_terms[k][:, None, :]  # (B, P, 2H)
            centre, neigh = terms.chunk(2, dim=-1)
            h = conv.aggregate(centre, neigh, mask, cond.edges)
            if k < len(self.convs) - 1:
                h = torch.relu(h)
        std = self.sde.marginal_std(t)
        return h / (std[:, None, None] + 1e-7)

    def score_attention(self, poses: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """`score` of the part-attention network (net "attention"), with or without autograd.

        Without autograd the time terms (embedding, token, each block's shift, sigma_t) are kept on
        `cond` for the last t asked, as `time_terms` does for EdgeConv: a sampler asks each t C + 1 times.
        """
        cache = None if torch.is_grad_enabled() else cond.cache
        if cache is not None and _cached_for(cache, t):
            time, std = cache["time"], cache["std"]
        else:
            temb = self.time_embed(t)
            temb = temb * torch.sigmoid(temb)  # swish
            time, std = self.attention.time_terms(temb), self.sde.marginal_std(t)
            if cache is not None:
                cache.update(t=t.clone(), time=time, std=std)
        out = self.attention(poses, std, time, cond.cond_terms[0], cond.valid)
        return out / (std[:, None, None] + 1e-7)

    def time_terms(self, t: torch.Tensor, cond: Condition) -> tuple[list[torch.Tensor], torch.Tensor]:
        """t: (B,) -> (per layer the time embedding's (B, 1, 2H) node terms, (B, 1, 1) sigma_t + 1e-7).

        Without autograd they are kept on `cond` for the last t asked: a sampler asks C + 1 times at
        each time of its grid and C_F + 1 times at the last, so most updates reuse them.
        """
        cache = None if torch.is_grad_enabled() else cond.cache
        if cache is not None and _cached_for(cache, t):
            return cache["t_terms"], cache["t_scale"]
        temb = self.time_embed(t)
        temb = temb * torch.sigmoid(temb)  # swish
        # The time embedding is shared by a shape's parts: its terms for every layer in one matmul.
        t_terms = [c[:, None, :] for c in (temb @ cond.time_weight).chunk(len(self.convs), dim=-1)]
        scale = self.sde.marginal_std(t)[:, None, None] + 1e-7
        if cache is not None:
            cache.update(t=t.clone(), t_terms=t_terms, t_scale=scale)
        return t_terms, scale

    def _score_inference(self, poses: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """`score` without autograd: the same function in fewer, partly in-place ops (issue 14).

        The pose encoder is linear and feeds the first layer's node terms only, so the two are one
        (6, 2H) map: poses @ (W_pose^T W_h) + b_pose W_h, 40x fewer FLOPs than encoding to F first.
        """
        B, P, _ = poses.shape
        cache = cond.cache
        if "blocked" not in cache:
            cache["invalid"] = None if cond.all_valid else ~cond.valid[..., None]  # (B, P, 1)
            # The official graph on unpadded shapes of 2+ parts blocks the self-loops alone.
            cache["no_self"] = cond.all_valid and cond.graph == "official" and P >= 2
            blocked = None
            if cond.edges is not None and not cache["no_self"]:  # (B, P, P, 1): -inf where no message, 0 elsewhere
                blocked = torch.zeros(cond.edges.shape + (1,), dtype=poses.dtype, device=poses.device)
                blocked.masked_fill_(~cond.edges[..., None], float("-inf"))
            cache["blocked"] = blocked
            w_h = cond.layer_weights[0]  # (F, 2H)
            cache["pose_weight"] = self.pose_encoder.weight.T @ w_h  # (6, 2H)
            cache["static0"] = cond.cond_terms[0] + self.pose_encoder.bias @ w_h  # (B, P, 2H)
        # bfloat16 pays on large edge tensors only: below BF16_MIN_EDGES the casts cost more than the matmul saves.
        low = self.edge_dtype if B * P * P >= BF16_MIN_EDGES else None
        if cache.get("edge_dtype", False) != low:
            cache["edge_dtype"] = low
            cache["edge_weights"] = [conv.lin2.weight.T if low is None else conv.lin2.weight.T.to(low)
                                     for conv in self.convs]
            cache["node_weights"] = [w if low is None else w.to(low) for w in cond.layer_weights]
        invalid, blocked, no_self = cache["invalid"], cache["blocked"], cache["no_self"]
        t_terms, scale = self.time_terms(t, cond)
        # Node terms: a plain matmul and in-place adds (addmm with a (B * P, 2H) addend is slower).
        terms = (poses.reshape(B * P, -1) @ cache["pose_weight"]).view(B, P, -1).add_(cache["static0"])
        h = None  # layer k's input, from layer k - 1 (layer 0 has its terms already)
        for k, conv in enumerate(self.convs):
            if k:
                w = cache["node_weights"][k]
                terms = (h.to(w.dtype) @ w).to(h.dtype) if low is not None else h @ w
                terms = terms.view(B, P, -1).add_(cond.cond_terms[k])
            centre, neigh = terms.add_(t_terms[k]).chunk(2, dim=-1)  # (B, P, H) each
            out = conv.aggregate_inference(centre, neigh, invalid, blocked, no_self,
                                           cache["edge_weights"][k])  # (B, P, out)
            if k < len(self.convs) - 1:
                h = out.relu_().flatten(0, 1)  # (B * P, F)
        return out / scale

    def score_reference(self, poses: torch.Tensor, t: torch.Tensor, cond: Condition) -> torch.Tensor:
        """The same function computed per edge, the way the official implementation does."""
        if self.config.net == "attention":
            return self.score_attention(poses, t, cond)
        temb = self.time_embed(t)
        temb = temb * torch.sigmoid(temb)
        B, P, _ = poses.shape
        h = self.pose_encoder(poses)
        for k, conv in enumerate(self.convs):
            x = torch.cat([h, temb[:, None, :].expand(B, P, -1), cond.part_feat, cond.instance], dim=-1)
            h = conv.forward_reference(x, cond.valid, cond.graph)
            if k < len(self.convs) - 1:
                h = torch.relu(h)
        std = self.sde.marginal_std(t)
        return h / (std[:, None, None] + 1e-7)

    def forward(self, poses: torch.Tensor, t: torch.Tensor, part_pcs: torch.Tensor,
                instance: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """poses (B, P, 6), t (B,), part_pcs (B, P, N, 3), instance (B, P, I), valid (B, P) -> (B, P, 6)."""
        return self.score(poses, t, self.condition(part_pcs, instance, valid))
