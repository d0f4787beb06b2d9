"""Batched, differentiable rotation conversions (torch): axis-angle ↔ rotation matrix ↔ quaternion."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["axis_angle_to_matrix", "matrix_to_axis_angle", "matrix_to_quaternion", "quaternion_to_axis_angle"]


def _skew(v: Tensor) -> Tensor:
    """Cross-product matrices (...,3,3) of vectors (...,3)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(axis_angle: Tensor) -> Tensor:
    """Rodrigues: axis-angle (...,3) [rad] → rotation matrices (...,3,3); exact and differentiable at 0."""
    theta2 = (axis_angle * axis_angle).sum(-1, keepdim=True)
    small = theta2 < 1e-12
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2_safe)
    sin_term = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    half_sin = torch.sin(0.5 * theta)
    cos_term = torch.where(small, 0.5 - theta2 / 24.0, 2.0 * half_sin * half_sin / theta2_safe)
    k = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye + sin_term[..., None] * k + cos_term[..., None] * (k @ k)


def matrix_to_quaternion(matrix: Tensor) -> Tensor:
    """Rotation matrices (...,3,3) → unit quaternions (...,4) as (w, x, y, z) with w ≥ 0."""
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate (unnormalised) quaternions; pick the best-conditioned one per matrix.
    cands = torch.stack(
        [
            torch.stack(
                [
                    1 + m00 + m11 + m22,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        dim=-2,
    )
    diag = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    best = diag.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_axis_angle(quat: Tensor) -> Tensor:
    """Unit quaternions (...,4) (w, x, y, z) → axis-angle (...,3), angle in [0, π]."""
    q = torch.where(quat[..., :1] < 0, -quat, quat)
    vec = q[..., 1:]
    sin_half = vec.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, q[..., :1])
    small = sin_half < 1e-7
    scale = torch.where(
        small,
        2.0 / q[..., :1].clamp_min(1e-12),
        angle / torch.where(small, torch.ones_like(sin_half), sin_half),
    )
    return vec * scale


def matrix_to_axis_angle(matrix: Tensor) -> Tensor:
    """Rotation matrices (...,3,3) → axis-angle (...,3) [rad]."""
    return quaternion_to_axis_angle(matrix_to_quaternion(matrix))
