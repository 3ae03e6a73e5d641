"""A part-attention score head: self-attention over a shape's part tokens, beside the paper's EdgeConv.

Not the paper's network (issue 26's lever): the strongest learned assembly models encode the parts of
a shape with a transformer over part tokens. Each token is [pose code, part feature, instance label]
plus the time embedding; every block is pre-norm multi-head self-attention and an MLP, and the
attention logits of part i to part j get a learned bias from their relative translation t_j - t_i,
so where parts sit relative to each other is seen directly instead of through a max over edges.

Poses enter scaled by c_in = 1 / sqrt(1 + sigma_t^2) (Karras et al. 2022's input preconditioning),
so that tokens keep unit scale from sigma_t = 25 down to 0; the output is divided by sigma_t as the
EdgeConv network's is. `ScoreNet` builds this head when `ModelConfig.net == "attention"`.

Batches are padded: poses (B, P, 6) translation xyz then Euler xyz radians, valid (B, P) bool.
"""

from __future__ import annotations

import torch
from torch import nn

REL_HIDDEN = 32  # width of the relative-translation bias MLP (per pair, so kept small)


class AttentionBlock(nn.Module):
    """x + MHA(LN(x) + time) then x + MLP(LN(x)): (B, P, D) tokens -> (B, P, D)."""

    def __init__(self, dim: int, heads: int):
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

    def forward(self, x: torch.Tensor, t_shift: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """x: (B, P, D); t_shift: (B, 1, D) this block's time shift (`self.time` of the time token);
        bias: (B, heads, P, P) additive logits, -inf on the keys that are padding."""
        B, P, D = x.shape
        h = self.norm1(x) + t_shift
        q, k, v = self.qkv(h).view(B, P, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)  # 3 x (B, H, P, D/H)
        # Attention written out: with a handful of parts, CPU SDPA's kernel set-up cost more than its maths.
        logits = (q @ k.transpose(-1, -2)) * (D // self.heads) ** -0.5 + bias  # (B, H, P, P)
        a = logits.softmax(-1) @ v  # (B, H, P, D/H)
        x = x + self.proj(a.transpose(1, 2).reshape(B, P, D))
        return x + self.mlp(self.norm2(x))


class PartAttention(nn.Module):
    """The attention head of the score network: (poses, time embedding, static tokens) -> (B, P, 6).

    feat_len: the part feature and time embedding width F; instance_dim: I; dim: token width;
    heads, layers: of the transformer; relative_bias: add the relative-translation logit bias.
    """

    def __init__(self, feat_len: int, instance_dim: int, dim: int, heads: int, layers: int,
                 relative_bias: bool = True):
        super().__init__()
        self.heads = heads
        self.pose_in = nn.Linear(6, dim)
        self.static_in = nn.Linear(feat_len + instance_dim, dim)  # [part feature, instance label]
        self.time_in = nn.Linear(feat_len, dim)
        self.blocks = nn.ModuleList(AttentionBlock(dim, heads) for _ in range(layers))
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
            d = trans[:, None, :, :] - trans[:, :, None, :]  # (B, P_i, P_j, 3): t_j - t_i
            pair = torch.cat([d, d.norm(dim=-1, keepdim=True)], dim=-1)  # (B, P, P, 4)
            bias = self.rel(pair).permute(0, 3, 1, 2)  # (B, heads, P, P)
        return bias.masked_fill(~valid[:, None, None, :], float("-inf"))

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
        for block, shift in zip(self.blocks, shifts):
            x = block(x, shift, bias)
        out = self.out(self.norm(x))
        return out.masked_fill(~valid[..., None], 0.0)
