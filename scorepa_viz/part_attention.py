"""A part-attention score head: self-attention over a shape's part tokens, beside the paper's EdgeConv.

Not the paper's network (issue 26's lever): the strongest learned assembly models encode the parts of
a shape with a transformer over part tokens. Each token is [pose code, part feature, instance label]
plus the time embedding; every block is pre-norm multi-head self-attention and an MLP, and the
attention logits of part i to part j get a learned bias from their relative translation t_j - t_i,
so where parts sit relative to each other is seen directly instead of through a max over edges.
With `relative_values` (off in the shipped checkpoints) each message carries a code of t_j - t_i too.

Poses enter scaled by c_in = 1 / sqrt(1 + sigma_t^2) (Karras et al. 2022's input preconditioning),
so that tokens keep unit scale from sigma_t = 25 down to 0; the output is divided by sigma_t as the
EdgeConv network's is. `ScoreNet` builds this head when `ModelConfig.net == "attention"`.

Batches are padded: poses (B, P, 6) translation xyz then Euler xyz radians, valid (B, P) bool.
"""

from __future__ import annotations

import torch
from torch import nn

REL_HIDDEN = 32  # width of the relative-translation bias MLP (per pair, so kept small)


def relative_translations(trans: torch.Tensor) -> torch.Tensor:
    """(B, P, 3) translations -> (B, P_i, P_j, 4): t_j - t_i and its length."""
    d = trans[:, None, :, :] - trans[:, :, None, :]
    return torch.cat([d, d.norm(dim=-1, keepdim=True)], dim=-1)


class AttentionBlock(nn.Module):
    """x + MHA(LN(x) + time) then x + MLP(LN(x)): (B, P, D) tokens -> (B, P, D)."""

    def __init__(self, dim: int, heads: int, relative_values: bool = False):
        super().__init__()
        if dim % heads:
            raise ValueError(f"attention width {dim} is not a multiple of its {heads} heads")
        self.heads = heads
        self.time = nn.Linear(dim, dim)  # the time embedding's shift of this block's attention input
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        # SiLU, not GELU: the same role, and GELU's erf took a quarter of a sampler update on this CPU.
        self.mlp = nn.Sequential(nn.Linear(dim, 2 * dim), nn.SiLU(), nn.Linear(2 * dim, dim))
        # Relative values (Shaw et al. 2018): each message also carries where its sender sits from the
        # receiver, as EdgeConv's edge features x_j - x_i do, instead of the sender's absolute pose only.
        self.rel_value = nn.Linear(REL_HIDDEN, dim) if relative_values else None

    def forward(self, x: torch.Tensor, t_shift: torch.Tensor, bias: torch.Tensor,
                pair: torch.Tensor | None = None) -> torch.Tensor:
        """x: (B, P, D); t_shift: (B, 1, D) this block's time shift (`self.time` of the time token);
        bias: (B, heads, P, P) additive logits, -inf on the keys that are padding; pair: (B, P, P,
        REL_HIDDEN) features of t_j - t_i (`PartAttention.pair_features`), used with relative values."""
        B, P, D = x.shape
        h = self.norm1(x) + t_shift
        q, k, v = self.qkv(h).view(B, P, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)  # 3 x (B, H, P, D/H)
        # Attention written out: with a handful of parts, CPU SDPA's kernel set-up cost more than its maths.
        logits = (q @ k.transpose(-1, -2)) * (D // self.heads) ** -0.5 + bias  # (B, H, P, P)
        attn = logits.softmax(-1)
        a = attn @ v  # (B, H, P, D/H)
        if self.rel_value is not None:
            # (B, P, P, D) -> (B, H, P_i, P_j, D/H), summed over the senders j by their attention
            rel = self.rel_value(pair).view(B, P, P, self.heads, D // self.heads).permute(0, 3, 1, 2, 4)
            a = a + (attn.unsqueeze(-1) * rel).sum(-2)
        x = x + self.proj(a.transpose(1, 2).reshape(B, P, D))
        return x + self.mlp(self.norm2(x))


class PartAttention(nn.Module):
    """The attention head of the score network: (poses, time embedding, static tokens) -> (B, P, 6).

    feat_len: the part feature and time embedding width F; instance_dim: I; dim: token width;
    heads, layers: of the transformer; relative_bias: add the relative-translation logit bias;
    relative_values: messages carry the relative translation too (`AttentionBlock.rel_value`).
    """

    def __init__(self, feat_len: int, instance_dim: int, dim: int, heads: int, layers: int,
                 relative_bias: bool = True, relative_values: bool = False):
        super().__init__()
        self.heads = heads
        self.pose_in = nn.Linear(6, dim)
        self.static_in = nn.Linear(feat_len + instance_dim, dim)  # [part feature, instance label]
        self.time_in = nn.Linear(feat_len, dim)
        self.blocks = nn.ModuleList(AttentionBlock(dim, heads, relative_values) for _ in range(layers))
        self.pair_in = nn.Sequential(nn.Linear(4, REL_HIDDEN), nn.ReLU()) if relative_values else None
        self.rel = (nn.Sequential(nn.Linear(4, REL_HIDDEN), nn.ReLU(), nn.Linear(REL_HIDDEN, heads))
                    if relative_bias else None)
        self.norm = nn.LayerNorm(dim)
        self.out = nn.Linear(dim, 6)

    def static_tokens(self, part_feat: torch.Tensor, instance: torch.Tensor) -> torch.Tensor:
        """(B, P, F) part features and (B, P, I) instance labels -> (B, P, D): fixed while sampling."""
        return self.static_in(torch.cat([part_feat, instance], dim=-1))

    def logit_bias(self, trans: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """trans: (B, P, 3) scaled translations, valid: (B, P) -> (B, heads, P, P) additive logits."""
        B, P, _ = trans.shape
        if self.rel is None:
            bias = trans.new_zeros(B, self.heads, P, P)
        else:
            bias = self.rel(relative_translations(trans)).permute(0, 3, 1, 2)  # (B, heads, P, P)
        return bias.masked_fill(~valid[:, None, None, :], float("-inf"))

    def pair_features(self, trans: torch.Tensor) -> torch.Tensor | None:
        """trans: (B, P, 3) scaled translations -> (B, P, P, REL_HIDDEN) for the relative values, or None."""
        return None if self.pair_in is None else self.pair_in(relative_translations(trans))

    def time_terms(self, temb: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """temb: (B, F) swished time embedding -> (the time token (B, 1, D), each block's shift (B, 1, D))."""
        t_tok = self.time_in(temb)[:, None, :]
        return t_tok, [block.time(t_tok) for block in self.blocks]

    def forward(self, poses: torch.Tensor, std: torch.Tensor, time: tuple[torch.Tensor, list[torch.Tensor]],
                static: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """poses: (B, P, 6); std: (B,) sigma_t; time: `time_terms`; static: (B, P, D); valid: (B, P)
        bool -> (B, P, 6) unscaled network output, zero on padding (the caller divides by sigma_t)."""
        c_in = torch.rsqrt(1.0 + std**2)[:, None, None]  # (B, 1, 1)
        scaled = poses * c_in
        t_tok, shifts = time
        x = self.pose_in(scaled) + static + t_tok  # (B, P, D)
        bias = self.logit_bias(scaled[..., :3], valid)
        pair = self.pair_features(scaled[..., :3])
        for block, shift in zip(self.blocks, shifts):
            x = block(x, shift, bias, pair)
        out = self.out(self.norm(x))
        return out.masked_fill(~valid[..., None], 0.0)
