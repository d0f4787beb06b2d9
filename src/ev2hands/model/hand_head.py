"""Shared output side of the networks: raw regressor outputs → MANO parameters → meshes and joints.

:class:`HandRegressionNet` is the base of :class:`~ev2hands.model.Ev2HandsNet` and
:class:`~ev2hands.model.LNESNet`. Per hand the regressor predicts ``raw (B, 2, D)`` laid out as
``[rotation (3 axis-angle | 6 continuous 6D), hand_pose (P PCA coefficients), betas (10),
transl (3, decimetres: ``transl = 0.1 · raw`` metres), presence logit (1, if enabled)]``.

**Output prior.** :meth:`HandRegressionNet.set_output_prior` stores per-hand mean parameters as persistent
buffers (they are part of the checkpoint); ``hand_pose``, ``betas`` and ``transl`` are ``raw + prior``, the
axis-angle rotation is ``raw + prior`` and the 6D rotation is composed, ``R = R6D(raw + I₆) · R_prior``.
With ``rotation="rot6d"`` the hand layer runs at zero global rotation and its output is rotated by ``R``
about the shaped root joint (exact: the gradient reaches ``R`` without an axis-angle round trip); the
``global_orient`` output is ``R``'s axis-angle and ``rot6d`` its first two columns, which the loss set
supervises with the chordal distance to the GT rotation (``ev2hands.losses.ManoOrientLoss``).
The last regressor layers start with small weights (std ``1e-4/√fan_in``) and zero bias, so an untrained
network predicts about the prior (the training set's mean when the trainer sets it).

**Hand model.** Both hand layers (:func:`ev2hands.hands.load_hand_model`, ``flat_hand_mean=False``) are
submodules whose tensors are all *non-persistent* buffers: a ``state_dict()`` never carries the (licensed)
MANO data, and stand-in and real-MANO checkpoints are interchangeable. Decoding always runs in float32
(autocast off).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ev2hands.hands.layer import load_hand_model
from ev2hands.hands.rotations import axis_angle_to_matrix, matrix_to_axis_angle

__all__ = ["ROTATIONS", "HandRegressionNet", "matrix_to_rot6d", "rot6d_to_matrix"]

ROTATIONS = ("axis_angle", "rot6d")
NUM_BETAS = 10
#: The raw translation output is in decimetres (``transl = 0.1 · raw + prior`` metres): one unit of every raw
#: output then moves the joints by a comparable few centimetres, which balances the optimiser's steps.
TRANSL_SCALE = 0.1


def rot6d_to_matrix(x: Tensor) -> Tensor:
    """Continuous 6D rotation (Zhou et al. 2019) ``(..., 6)`` → rotation matrices ``(..., 3, 3)``.

    The 6 numbers are the first two columns; Gram–Schmidt makes them orthonormal, the third is their cross
    product.
    """
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(matrix: Tensor) -> Tensor:
    """Rotation matrices ``(..., 3, 3)`` → their 6D representation (first two columns) ``(..., 6)``."""
    return torch.cat([matrix[..., :, 0], matrix[..., :, 1]], dim=-1)


def _rotated_about_root(
    hand: nn.Module, matrix: Tensor, hand_pose: Tensor, betas: Tensor, transl: Tensor
) -> tuple[Tensor, Tensor]:
    """The hand layer's ``(vertices (B,778,3), joints (B,21,3))`` with the global rotation given as a matrix
    ``(B,3,3)``: the layer at zero global rotation, rotated about the shaped root joint ``j0``
    (``X = R (X₀ − j0) + j0 + t``; MANO's root rotation acts about ``j0`` and no blend shape depends on it).
    Exact, and the gradient reaches the matrix without an axis-angle round trip."""
    res = hand(
        global_orient=torch.zeros_like(transl),
        hand_pose=hand_pose,
        betas=betas,
        transl=torch.zeros_like(transl),
    )
    root = hand.shaped_joints(betas)[:, :1]  # (B,1,3)

    def rotate(x: Tensor) -> Tensor:
        return (x - root) @ matrix.transpose(1, 2) + root + transl[:, None]

    return rotate(res.vertices), rotate(res.joints)


def _as_prior(name: str, value: Any, width: int) -> Tensor:
    t = torch.as_tensor(np.asarray(value, dtype=np.float32) if not isinstance(value, Tensor) else value)
    if t.shape != (2, width):
        raise ValueError(
            f"set_output_prior: {name} must have shape (2, {width}) [left, right], got {tuple(t.shape)}"
        )
    t = t.detach().float().cpu()
    if not torch.isfinite(t).all():
        raise ValueError(f"set_output_prior: {name} contains NaN or Inf")
    return t


class HandRegressionNet(nn.Module):
    """Base class: output layout, output prior and decoding into both hands ([left, right])."""

    prior_global_orient: Tensor
    prior_hand_pose: Tensor
    prior_betas: Tensor
    prior_transl: Tensor

    def __init__(
        self, rotation: str, num_pca_comps: int, presence: bool, hand_model_path: str | None
    ) -> None:
        super().__init__()
        if rotation not in ROTATIONS:
            raise ValueError(f"rotation must be one of {list(ROTATIONS)}, got {rotation!r}")
        if not isinstance(num_pca_comps, int) or not 1 <= num_pca_comps <= 45:
            raise ValueError(f"num_pca_comps must be an int in 1..45, got {num_pca_comps!r}")
        self.rotation = rotation
        self.num_pca_comps = num_pca_comps
        self.presence = bool(presence)
        self.hand_model_path = hand_model_path
        self.rot_dim = 3 if rotation == "axis_angle" else 6
        self.raw_dim = self.rot_dim + num_pca_comps + NUM_BETAS + 3 + int(self.presence)
        hands = [
            load_hand_model(
                side, model_path=hand_model_path, num_pca_comps=num_pca_comps, flat_hand_mean=False
            )
            for side in ("left", "right")
        ]
        for hand in hands:
            hand.check_finite = False  # no host sync per step; the trainer checks the loss
        self.hand_models = nn.ModuleList(hands)
        self.register_buffer("prior_global_orient", torch.zeros(2, 3))
        self.register_buffer("prior_hand_pose", torch.zeros(2, num_pca_comps))
        self.register_buffer("prior_betas", torch.zeros(2, NUM_BETAS))
        self.register_buffer("prior_transl", torch.zeros(2, 3))

    # ------------------------------------------------------------------------------------------------------
    @staticmethod
    def init_last_layer(linear: nn.Linear) -> None:
        """Small weights (std ``1e-4/√fan_in``), zero bias: the untrained output is about the prior."""
        nn.init.normal_(linear.weight, std=1e-4 / math.sqrt(linear.in_features))
        nn.init.zeros_(linear.bias)

    @torch.no_grad()
    def set_output_prior(self, global_orient: Any, hand_pose: Any, betas: Any, transl: Any) -> None:
        """Mean parameters per hand [left, right] added to the regressor outputs (persistent buffers).

        ``global_orient (2,3)`` axis-angle [rad], ``hand_pose (2,P)`` PCA, ``betas (2,10)``, ``transl (2,3)``
        [m]. With ``rotation="rot6d"`` the rotation is composed, not added.
        """
        values = {
            "global_orient": _as_prior("global_orient", global_orient, 3),
            "hand_pose": _as_prior("hand_pose", hand_pose, self.num_pca_comps),
            "betas": _as_prior("betas", betas, NUM_BETAS),
            "transl": _as_prior("transl", transl, 3),
        }
        for key, value in values.items():
            buf = getattr(self, f"prior_{key}")
            buf.copy_(value.to(buf.device))

    # ------------------------------------------------------------------------------------------------------
    def decode_parameters(
        self, matrix: Tensor, hand_pose: Tensor, betas: Tensor, transl: Tensor
    ) -> dict[str, Tensor]:
        """Both hands' outputs from given parameters (no prior added): global rotation matrices
        ``(B,2,3,3)``, ``hand_pose (B,2,P)``, ``betas (B,2,10)``, ``transl (B,2,3)`` metres → the
        :meth:`decode` keys but ``presence_logit`` (``rot6d`` only for ``rotation="rot6d"``)."""
        with torch.autocast(device_type=matrix.device.type, enabled=False):
            matrix, hand_pose, betas, transl = (x.float() for x in (matrix, hand_pose, betas, transl))
            verts, joints = [], []
            for i, hand in enumerate(self.hand_models):
                v, j = _rotated_about_root(hand, matrix[:, i], hand_pose[:, i], betas[:, i], transl[:, i])
                verts.append(v)
                joints.append(j)
            out = {
                "global_orient": matrix_to_axis_angle(matrix),
                "hand_pose": hand_pose,
                "betas": betas,
                "transl": transl,
                "joints": torch.stack(joints, 1),
                "vertices": torch.stack(verts, 1),
            }
            if self.rotation == "rot6d":
                out["rot6d"] = matrix_to_rot6d(matrix)
            return out

    def decode(self, raw: Tensor) -> dict[str, Tensor]:
        """``raw (B,2,raw_dim)`` → parameters (prior applied), ``joints``, ``vertices`` (see class doc)."""
        with torch.autocast(device_type=raw.device.type, enabled=False):
            raw = raw.float()
            batch = raw.shape[0]
            o = self.rot_dim
            rot = raw[..., :o]
            hand_pose = raw[..., o : o + self.num_pca_comps] + self.prior_hand_pose
            o += self.num_pca_comps
            betas = raw[..., o : o + NUM_BETAS] + self.prior_betas
            o += NUM_BETAS
            transl = raw[..., o : o + 3] * TRANSL_SCALE + self.prior_transl
            out: dict[str, Tensor] = {}
            matrix: Tensor | None = None
            if self.rotation == "axis_angle":
                global_orient = rot + self.prior_global_orient
            else:
                eye6 = rot.new_tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
                r_delta = rot6d_to_matrix(rot + eye6)
                r_prior = axis_angle_to_matrix(self.prior_global_orient)  # (2,3,3)
                matrix = r_delta @ r_prior
                global_orient = matrix_to_axis_angle(matrix)
                out["rot6d"] = matrix_to_rot6d(matrix)
            verts, joints = [], []
            for i, hand in enumerate(self.hand_models):
                if matrix is None:
                    res = hand(
                        global_orient=global_orient[:, i],
                        hand_pose=hand_pose[:, i],
                        betas=betas[:, i],
                        transl=transl[:, i],
                    )
                    verts.append(res.vertices)
                    joints.append(res.joints)
                else:
                    v, j = _rotated_about_root(hand, matrix[:, i], hand_pose[:, i], betas[:, i], transl[:, i])
                    verts.append(v)
                    joints.append(j)
            out.update(
                global_orient=global_orient,
                hand_pose=hand_pose,
                betas=betas,
                transl=transl,
                joints=torch.stack(joints, 1),
                vertices=torch.stack(verts, 1),
            )
            if self.presence:
                out["presence_logit"] = raw[..., -1]
            assert out["joints"].shape[:2] == (batch, 2)
            return out
