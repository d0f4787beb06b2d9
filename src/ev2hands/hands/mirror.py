"""Moving and mirroring MANO parameters (numpy, float64): a camera rotation and a left ↔ right mirror.

Frame: the camera frame (metres), as in the synthetic GT. MANO poses a hand as
``X = R_g (X_local − J0(β)) + J0(β) + t``: the global rotation ``R_g`` pivots about the shaped rest root
joint ``J0(β)`` and ``t`` (``transl``) is added last. Hence

* a rotation ``R`` of all points (``X → R X``) gives ``R_g' = R R_g`` and ``t' = R (J0 + t) − J0``;
* the mirror ``F = diag(−1, 1, 1)`` (``x → −x``) turns hand ``s`` into a hand of the other side ``o``:
  ``F R_g F`` (axis-angle ``(x, y, z) → (x, −y, −z)``) for the global and every finger joint rotation,
  ``t' = F (J0_s + t) − J0_o``, ``β`` unchanged. The finger pose goes through the full 45-D axis-angle
  pose (PCA decoded with the source basis and mean, each joint mirrored) and is projected by least squares
  onto the target side's PCA basis; the residual is returned (exactly 0 when the target model is the mirror
  of the source, as for the embedded stand-in; docs/data.md, "Geometric augmentation").
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

__all__ = [
    "MIRROR_X",
    "HandParamSpace",
    "MirroredParams",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "mirror_axis_angle",
    "mirror_hand_params",
    "rotate_about_camera",
    "rotate_hand_params",
]

#: The mirror ``x → −x`` of the camera frame (a reflection, det −1).
MIRROR_X = np.diag([-1.0, 1.0, 1.0])


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: axis-angle ``(..., 3)`` radians → rotation matrices ``(..., 3, 3)``."""
    aa = np.asarray(axis_angle, dtype=np.float64)
    angle = np.sqrt(np.sum(aa * aa, axis=-1))[..., None, None]
    x, y, z = (aa[..., i] / np.maximum(angle[..., 0, 0], 1e-300) for i in range(3))
    zero = np.zeros_like(x)
    skew = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(*aa.shape[:-1], 3, 3)
    return np.eye(3) + np.sin(angle) * skew + (1.0 - np.cos(angle)) * (skew @ skew)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` → axis-angle ``(..., 3)`` radians, angle in ``[0, π]``.

    The axis comes from the antisymmetric part (``sin θ · a``), and near ``θ = π``, where that vanishes,
    from the symmetric part ``(M + Mᵀ)/2 − cos θ · I = (1 − cos θ) a aᵀ``.
    """
    m = np.asarray(matrix, dtype=np.float64)
    v = 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )
    sin = np.linalg.norm(v, axis=-1)
    cos = 0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(sin, cos)
    aa = v * np.where(sin > 1e-12, angle / np.maximum(sin, 1e-300), 1.0)[..., None]
    near_pi = cos < -0.99
    if np.any(near_pi):
        sym = 0.5 * (m[near_pi] + np.swapaxes(m[near_pi], -1, -2)) - cos[near_pi][..., None, None] * np.eye(3)
        column = np.argmax(np.diagonal(sym, axis1=-2, axis2=-1), axis=-1)
        axis = np.take_along_axis(sym, column[..., None, None], axis=-1)[..., 0]
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.sum(axis * v[near_pi], axis=-1) < 0, -1.0, 1.0)
        aa[near_pi] = axis * (sign * angle[near_pi])[..., None]
    return aa


def mirror_axis_angle(axis_angle: np.ndarray) -> np.ndarray:
    """Mirror rotations across the y-z plane: ``(x, y, z) → (x, −y, −z)`` per joint of ``(..., 3k)``
    radians (``F R F`` with ``F = diag(−1, 1, 1)`` for each rotation ``R``)."""
    axis_angle = np.asarray(axis_angle, dtype=np.float64)
    if axis_angle.shape[-1] % 3:
        raise ValueError(f"axis_angle must end with a multiple of 3 values, got shape {axis_angle.shape}")
    return axis_angle * np.tile([1.0, -1.0, -1.0], axis_angle.shape[-1] // 3)


@dataclass(frozen=True, eq=False)
class HandParamSpace:
    """What moving and mirroring one hand model's parameters needs.

    Attributes:
        side: ``"left"`` or ``"right"``.
        root_template: ``(3,)`` metres, root joint J0 of the template; ``root_shapedirs`` ``(3, 10)`` its
            shape blend directions (``J0(β) = root_template + root_shapedirs · β``).
        components: ``(45, 45)`` PCA basis (rows); ``mean`` ``(45,)`` radians (zeros for a flat hand mean).
        num_pca_comps: width ``P`` of ``hand_pose`` (PCA coefficients), or ``None`` for 45-D axis-angle.
    """

    side: str
    root_template: np.ndarray
    root_shapedirs: np.ndarray
    components: np.ndarray
    mean: np.ndarray
    num_pca_comps: int | None

    @classmethod
    def from_model(cls, model: Any) -> HandParamSpace:
        """From a :class:`ev2hands.hands.layer.HandModel` (its PCA width, mean and shaped root joint)."""
        return cls(
            side=str(model.side),
            root_template=model.j_template[0].detach().double().cpu().numpy(),
            root_shapedirs=model.j_shapedirs[0].detach().double().cpu().numpy(),
            components=model.hands_components.detach().double().cpu().numpy(),
            mean=model.hand_mean.detach().double().cpu().numpy(),
            num_pca_comps=int(model.num_pca_comps) if model.use_pca else None,
        )

    @cached_property
    def _pinv(self) -> np.ndarray:
        return np.linalg.pinv(self.components[: self.num_pca_comps or 45])

    def root_joint(self, betas: np.ndarray) -> np.ndarray:
        """``J0(β)`` ``(..., 3)`` metres for ``betas`` ``(..., ≤10)``."""
        betas = np.asarray(betas, dtype=np.float64)
        return self.root_template + betas @ self.root_shapedirs[:, : betas.shape[-1]].T

    def full_pose(self, hand_pose: np.ndarray) -> np.ndarray:
        """Finger pose ``(..., 45)`` radians (mean included) of ``hand_pose`` ``(..., P)``."""
        hand_pose = np.asarray(hand_pose, dtype=np.float64)
        if self.num_pca_comps is None:
            return hand_pose + self.mean
        return hand_pose @ self.components[: hand_pose.shape[-1]] + self.mean

    def pose_coefficients(self, pose45: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares ``hand_pose`` ``(..., width)`` of a full pose ``(..., 45)`` radians, and the norm
        ``(...)`` radians of the part of ``pose45`` that the first ``width`` components cannot express."""
        target = np.asarray(pose45, dtype=np.float64) - self.mean
        if self.num_pca_comps is None:
            return target, np.zeros(target.shape[:-1])
        basis = self.components[:width]  # (width, 45)
        pinv = self._pinv if width == self.num_pca_comps else np.linalg.pinv(basis)
        coeffs = target @ pinv
        residual = np.linalg.norm(coeffs @ basis - target, axis=-1)
        return coeffs, residual


def rotate_hand_params(
    global_orient: np.ndarray,
    transl: np.ndarray,
    betas: np.ndarray,
    rotation: np.ndarray,
    space: HandParamSpace,
) -> tuple[np.ndarray, np.ndarray]:
    """Parameters of the hand rotated by ``rotation`` ``(3, 3)`` about the camera centre.

    ``global_orient`` ``(..., 3)`` radians, ``transl`` ``(..., 3)`` metres, ``betas`` ``(..., ≤10)``. Returns
    ``(R · R_g as axis-angle, R (J0(β) + t) − J0(β))``: the hand posed with them is the old hand rotated.
    """
    return rotate_about_camera(global_orient, transl, space.root_joint(betas), rotation)


def rotate_about_camera(
    global_orient: np.ndarray, transl: np.ndarray, root_joint: np.ndarray, rotation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rotate_hand_params` with the shaped root joints ``J0(β)`` ``(..., 3)`` metres given."""
    rotation = np.asarray(rotation, dtype=np.float64)
    new_orient = matrix_to_axis_angle(rotation @ axis_angle_to_matrix(global_orient))
    root_joint = np.asarray(root_joint, dtype=np.float64)
    new_transl = (root_joint + np.asarray(transl, dtype=np.float64)) @ rotation.T - root_joint
    return new_orient, new_transl


@dataclass(frozen=True)
class MirroredParams:
    """MANO parameters of the mirrored hand (target side), and the PCA projection residual.

    ``pose_residual_rad`` ``(...)``: norm (radians) of the 45-D finger pose that the target basis cannot
    express; 0 when the target model is the mirror of the source.
    """

    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    pose_residual_rad: np.ndarray


def mirror_hand_params(
    global_orient: np.ndarray,
    hand_pose: np.ndarray,
    betas: np.ndarray,
    transl: np.ndarray,
    source: HandParamSpace,
    target: HandParamSpace,
) -> MirroredParams:
    """Parameters for ``target`` (the other side) of the mirror image ``x → −x`` of a ``source`` hand.

    Shapes ``(..., 3)``, ``(..., P)``, ``(..., 10)``, ``(..., 3)``. The hand posed by ``target`` with the
    result is the mirror of the source hand (exactly up to the returned PCA residual when ``target`` is the
    mirror model of ``source``; the root joint lands exactly on the mirrored one for any pair of models).
    """
    if source.side == target.side:
        raise ValueError(
            f"mirror_hand_params maps a hand to the other side, got {source.side} → {target.side}"
        )
    betas = np.asarray(betas, dtype=np.float64)
    hand_pose = np.asarray(hand_pose, dtype=np.float64)
    pose45 = mirror_axis_angle(source.full_pose(hand_pose))
    coeffs, residual = target.pose_coefficients(pose45, hand_pose.shape[-1])
    root_source, root_target = source.root_joint(betas), target.root_joint(betas)
    new_transl = (root_source + np.asarray(transl, dtype=np.float64)) @ MIRROR_X - root_target
    return MirroredParams(
        global_orient=mirror_axis_angle(global_orient),
        hand_pose=coeffs,
        betas=betas.copy(),
        transl=new_transl,
        pose_residual_rad=residual,
    )
