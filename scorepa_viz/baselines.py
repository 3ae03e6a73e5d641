"""B-Global (Huang et al. 2020): a deterministic regressor of part poses, for side-by-side comparison.

PointNet part feature + max-pooled global feature + instance one-hot -> MLP -> 7-D pose per part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from .constants import INSTANCE_DIM
from .geometry import quaternion_to_matrix
from .model import INSTANCE_LABELS, NetConfig, PointNetEncoder, encoder_subset, instance_labels


@dataclass(frozen=True)
class BGlobalConfig(NetConfig):
    feat_len: int = 256
    pointnet_channels: tuple[int, ...] = (64, 64, 64, 128, 1024)
    instance_dim: int = INSTANCE_DIM
    encoder_points: int = 1000
    instance_label: str = "official"  # see model.instance_labels; "rank" for the first shipped checkpoint

    LEGACY = {"instance_label": "rank"}

    def __post_init__(self):
        if self.instance_label not in INSTANCE_LABELS:
            raise ValueError(f"unknown instance_label {self.instance_label!r}; expected one of {INSTANCE_LABELS}")


class BGlobal(nn.Module):
    """(B, P, N, 3) clouds, (B, P, I) instance, (B, P) valid -> (B, P, 7) poses (t, unit q wxyz)."""

    def __init__(self, config: BGlobalConfig = BGlobalConfig()):
        super().__init__()
        self.config = config
        F, I = config.feat_len, config.instance_dim
        self.part_encoder = PointNetEncoder(config.pointnet_channels, F)
        self.head = nn.Sequential(nn.Linear(2 * F + I, F), nn.ReLU(), nn.Linear(F, F), nn.ReLU(), nn.Linear(F, 7))

    def predict(self, part_pcs: torch.Tensor, instance: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        B, P, N, _ = part_pcs.shape
        feat = part_pcs.new_zeros(B, P, self.config.feat_len)
        feat[valid] = self.part_encoder(encoder_subset(part_pcs[valid], self.config.encoder_points))
        glob = feat.masked_fill(~valid[..., None], float("-inf")).amax(dim=1)  # (B, F)
        instance = instance_labels(instance, valid, self.config.instance_label)
        x = torch.cat([feat, glob[:, None, :].expand(B, P, -1), instance], dim=-1)
        out = self.head(x)
        quat = out[..., 3:] + torch.tensor([1.0, 0.0, 0.0, 0.0])  # start near identity
        quat = quat / quat.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        pose = torch.cat([out[..., :3], quat], dim=-1)
        identity = torch.tensor([0.0, 0, 0, 1, 0, 0, 0])  # padding gets the identity pose, finite everywhere
        return torch.where(valid[..., None], pose, identity)

    forward = predict


def bglobal_loss(pred7: torch.Tensor, gt7: torch.Tensor, part_pcs: torch.Tensor, valid: torch.Tensor,
                 geo_part_ids: torch.Tensor) -> torch.Tensor:
    """Translation L2 + rotated-point L2 (DGL's losses), after matching equivalent parts by centre distance.

    All (B, P, ...) padded tensors; returns the mean over shapes of the mean over real parts.
    """
    gt7 = _match_equivalent(pred7.detach(), gt7, geo_part_ids, valid)
    pts = part_pcs[:, :, :200]
    rot_p = pts @ quaternion_to_matrix(pred7[..., 3:]).transpose(-1, -2)
    rot_g = pts @ quaternion_to_matrix(gt7[..., 3:]).transpose(-1, -2)
    per_part = ((pred7[..., :3] - gt7[..., :3]) ** 2).sum(-1) + ((rot_p - rot_g) ** 2).sum(-1).mean(-1)
    per_shape = (per_part * valid).sum(1) / valid.sum(1).clamp_min(1)
    return per_shape.mean()


def _match_equivalent(pred7, gt7, geo, valid):
    """Reorder gt poses inside each equivalence group to the Hungarian match of predicted centres."""
    out = gt7.clone()
    pred_np, gt_np, geo_np, valid_np = pred7.numpy(), gt7.numpy(), geo.numpy(), valid.numpy()
    for b in range(pred_np.shape[0]):
        for g in np.unique(geo_np[b][valid_np[b]]):
            idx = np.nonzero((geo_np[b] == g) & valid_np[b])[0]
            if len(idx) < 2:
                continue
            cost = ((pred_np[b, idx, None, :3] - gt_np[b, None, idx, :3]) ** 2).sum(-1)
            rows, cols = linear_sum_assignment(cost)
            out[b, idx[rows]] = gt7[b, idx[cols]]
    return out
