"""Pose conventions, written once for the whole package.

- The diffusion state of a part is a 6-D pose: translation (tx, ty, tz) followed by Euler angles
  (ex, ey, ez) in radians, convention "xyz" as in the paper: R = Rx(ex) @ Ry(ey) @ Rz(ez)
  (pytorch3d's "XYZ", intrinsic).
- The output / dataset pose is 7-D: translation followed by a unit quaternion (qw, qx, qy, qz),
  real part first.
- Points are column vectors: a canonical part point p maps into the assembled shape as p' = R p + t.
- viser also uses wxyz quaternions, so 7-D poses go to it unchanged. Never hand these Euler angles
  to viser's `from_rpy_radians` (that is ZYX).

All functions are pure torch, batched over any leading dimensions.
"""

from __future__ import annotations

import torch

__all__ = [
    "euler_to_matrix",
    "matrix_to_euler",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "euler_to_quaternion",
    "quaternion_to_euler",
    "pose6_to_pose7",
    "pose7_to_pose6",
    "apply_pose6",
    "apply_pose7",
    "apply_rt",
]


def _check_last(x: torch.Tensor, n: int, name: str) -> None:
    if x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {tuple(x.shape)}")


def _check_matrix(m: torch.Tensor) -> None:
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {tuple(m.shape)}")


def euler_to_matrix(euler: torch.Tensor) -> torch.Tensor:
    """Euler angles (..., 3) radians, "xyz" (R = Rx Ry Rz) -> rotation matrices (..., 3, 3)."""
    _check_last(euler, 3, "euler")
    cx, cy, cz = torch.cos(euler).unbind(-1)
    sx, sy, sz = torch.sin(euler).unbind(-1)
    # Closed form of Rx @ Ry @ Rz; one stack is far cheaper than three batched matmuls.
    row0 = torch.stack([cy * cz, -cy * sz, sy], -1)
    row1 = torch.stack([cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy], -1)
    row2 = torch.stack([sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy], -1)
    return torch.stack([row0, row1, row2], -2)


def matrix_to_euler(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> Euler angles (..., 3) radians, "xyz"; ey in [-pi/2, pi/2]."""
    _check_matrix(matrix)
    ey = torch.asin(matrix[..., 0, 2].clamp(-1.0, 1.0))
    ex = torch.atan2(-matrix[..., 1, 2], matrix[..., 2, 2])
    ez = torch.atan2(-matrix[..., 0, 1], matrix[..., 0, 0])
    # At gimbal lock (cos ey = 0) only ex + ez (or ex - ez) is defined; put it all into ex.
    locked = (1.0 - matrix[..., 0, 2].abs()) < 1e-9
    if locked.any():
        ex_locked = torch.atan2(matrix[..., 2, 1], matrix[..., 1, 1])
        ex = torch.where(locked, ex_locked, ex)
        ez = torch.where(locked, torch.zeros_like(ez), ez)
    return torch.stack([ex, ey, ez], -1)


def quaternion_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4), real part first (wxyz), any norm > 0 -> rotation matrices (..., 3, 3)."""
    _check_last(quat, 4, "quaternion")
    w, x, y, z = quat.unbind(-1)
    two_s = 2.0 / (quat * quat).sum(-1)
    m = torch.stack(
        [
            1 - two_s * (y * y + z * z), two_s * (x * y - z * w), two_s * (x * z + y * w),
            two_s * (x * y + z * w), 1 - two_s * (x * x + z * z), two_s * (y * z - x * w),
            two_s * (x * z - y * w), two_s * (y * z + x * w), 1 - two_s * (x * x + y * y),
        ],
        -1,
    )
    return m.reshape(quat.shape[:-1] + (3, 3))


def matrix_to_quaternion(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), wxyz, with w >= 0."""
    _check_matrix(matrix)
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions, each stable where its leading component is large; pick the best.
    q_abs = torch.sqrt(
        torch.stack(
            [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
        ).clamp_min(0.0)
    )
    cands = torch.stack(
        [
            torch.stack([q_abs[..., 0] ** 2, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], q_abs[..., 1] ** 2, m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1], q_abs[..., 2] ** 2, m[..., 2, 1] + m[..., 1, 2]], -1),
            torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] + m[..., 1, 2], q_abs[..., 3] ** 2], -1),
        ],
        -2,
    )
    cands = cands / (2.0 * q_abs[..., :, None].clamp_min(0.1))
    best = q_abs.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def euler_to_quaternion(euler: torch.Tensor) -> torch.Tensor:
    """Euler angles (..., 3) radians, "xyz" -> unit quaternions (..., 4), wxyz."""
    _check_last(euler, 3, "euler")
    half = euler / 2
    cx, cy, cz = torch.cos(half).unbind(-1)
    sx, sy, sz = torch.sin(half).unbind(-1)
    # q = qx * qy * qz (Hamilton product), matching R = Rx Ry Rz.
    w = cx * cy * cz - sx * sy * sz
    x = sx * cy * cz + cx * sy * sz
    y = cx * sy * cz - sx * cy * sz
    z = cx * cy * sz + sx * sy * cz
    return torch.stack([w, x, y, z], -1)


def quaternion_to_euler(quat: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) wxyz -> Euler angles (..., 3) radians, "xyz"."""
    return matrix_to_euler(quaternion_to_matrix(quat))


def pose6_to_pose7(pose6: torch.Tensor) -> torch.Tensor:
    """Poses (..., 6) translation + Euler xyz -> (..., 7) translation + quaternion wxyz."""
    _check_last(pose6, 6, "pose6")
    return torch.cat([pose6[..., :3], euler_to_quaternion(pose6[..., 3:])], -1)


def pose7_to_pose6(pose7: torch.Tensor) -> torch.Tensor:
    """Poses (..., 7) translation + quaternion wxyz -> (..., 6) translation + Euler xyz."""
    _check_last(pose7, 7, "pose7")
    return torch.cat([pose7[..., :3], quaternion_to_euler(pose7[..., 3:])], -1)


def apply_rt(rotation: torch.Tensor, translation: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """p' = R p + t for rotation (..., 3, 3), translation (..., 3) and points (..., N, 3)."""
    return points @ rotation.transpose(-1, -2) + translation[..., None, :]


def apply_pose6(pose6: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Move canonical part points (..., N, 3) by poses (..., 6); returns (..., N, 3)."""
    _check_last(pose6, 6, "pose6")
    _check_last(points, 3, "points")
    return apply_rt(euler_to_matrix(pose6[..., 3:]), pose6[..., :3], points)


def apply_pose7(pose7: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Move canonical part points (..., N, 3) by poses (..., 7); returns (..., N, 3)."""
    _check_last(pose7, 7, "pose7")
    _check_last(points, 3, "points")
    return apply_rt(quaternion_to_matrix(pose7[..., 3:]), pose7[..., :3], points)
