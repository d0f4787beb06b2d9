"""MANO hand layer in torch: batched linear blend skinning with a 3-level kinematic chain.

``load_hand_model(side)`` returns a :class:`HandModel` built from the embedded stand-in (default) or from
genuine MANO v1.2 pickles (``model_path`` or ``EV2HANDS_MANO_DIR``). Units are metres throughout.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ev2hands.hands.joints import MANO21_TO_OPENPOSE
from ev2hands.hands.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from ev2hands.hands.standin import MANO_PARENTS, NUM_FACES, NUM_JOINTS, NUM_VERTICES, check_side

__all__ = ["MANO_TIP_VERTEX_IDS", "STANDIN", "HandModel", "HandOutput", "load_hand_model"]

#: ``model_path`` value that selects the embedded stand-in even when ``EV2HANDS_MANO_DIR`` is set.
STANDIN = "standin"
#: Fingertip vertices of genuine MANO (manopth / InterHand2.6M choice), order thumb, index, middle, ring,
#: pinky.
MANO_TIP_VERTEX_IDS = {"right": (745, 317, 444, 556, 673), "left": (745, 317, 445, 556, 673)}
_LEVELS = ((1, 4, 7, 10, 13), (2, 5, 8, 11, 14), (3, 6, 9, 12, 15))


@dataclass
class HandOutput(Mapping):
    """Posed hand. ``vertices`` (B,778,3) m; ``joints`` (B,21,3) m in OpenPose order (wrist, thumb, index,
    middle, ring, pinky, each base→tip; tips are mesh vertices); ``skeleton_joints`` (B,16,3) m in MANO
    native order; ``full_pose`` (B,48) axis-angle actually applied (root + 15 joints, mean included).
    Also readable as a mapping: ``out["vertices"]``."""

    vertices: Tensor
    joints: Tensor
    skeleton_joints: Tensor
    full_pose: Tensor

    def __getitem__(self, key: str) -> Tensor:
        if key not in self._keys():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    @classmethod
    def _keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def _as_param(
    name: str,
    value: Any,
    width: int | tuple[int, ...],
    dtype: torch.dtype,
    device: torch.device,
    check_finite: bool,
) -> Tensor:
    """Validate one forward argument: float tensor (B, width) on ``device``; returns it in ``dtype``."""
    widths = (width,) if isinstance(width, int) else width
    expected = " or ".join(f"(B, {w})" for w in widths)
    if not isinstance(value, Tensor):
        try:
            value = torch.as_tensor(np.asarray(value))
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"{name} must be a float tensor of shape {expected}, got {type(value).__name__}"
            ) from exc
    if not value.is_floating_point():
        raise ValueError(
            f"{name} must be a floating-point tensor of shape {expected}, got dtype {value.dtype}"
        )
    if value.ndim != 2 or value.shape[1] not in widths:
        raise ValueError(f"{name} must have shape {expected}, got {tuple(value.shape)}")
    if value.device != device:
        raise ValueError(f"{name} is on {value.device}, the hand model on {device}; move one of them")
    if check_finite and not bool(torch.isfinite(value).all()):
        raise ValueError(f"{name} contains NaN or Inf values")
    return value.to(dtype)


class HandModel(nn.Module):
    """MANO-format hand layer (right or left) over a parameter dict in MANO's pkl layout.

    Forward: ``global_orient (B,3)`` axis-angle [rad], ``hand_pose (B,num_pca_comps)`` PCA coefficients
    (``(B,45)`` axis-angle when ``use_pca=False``), ``betas (B,≤10)``, ``transl (B,3)`` [m]; all optional
    (zeros), the batch size comes from any given tensor. Returns a :class:`HandOutput`.
    The global rotation pivots about J0 of the shaped template; ``transl`` is added last (as MANO).
    """

    faces: Tensor
    v_template: Tensor
    shapedirs: Tensor
    posedirs: Tensor
    J_regressor: Tensor
    lbs_weights: Tensor
    hands_components: Tensor
    hands_components_inv: Tensor
    hand_mean: Tensor
    tip_vertex_ids: Tensor

    def __init__(
        self,
        params: Mapping[str, Any],
        side: str,
        *,
        num_pca_comps: int = 6,
        flat_hand_mean: bool = False,
        use_pca: bool = True,
        dtype: torch.dtype = torch.float32,
        tip_vertex_ids: tuple[int, ...] | np.ndarray | None = None,
        name: str = "hand",
    ) -> None:
        super().__init__()
        check_side(side)
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if not isinstance(num_pca_comps, int) or not 1 <= num_pca_comps <= 45:
            raise ValueError(f"num_pca_comps must be an int in 1..45, got {num_pca_comps!r}")
        parents = np.asarray(params["kintree_table"])[0].astype(np.int64)
        parents = np.where(parents >= NUM_JOINTS, -1, parents)
        if not np.array_equal(parents, MANO_PARENTS):
            raise ValueError(
                f"kintree_table parents must be MANO's {MANO_PARENTS.tolist()}, got {parents.tolist()}"
            )
        self.side = side
        self.name = name
        self.num_pca_comps = num_pca_comps
        self.use_pca = use_pca
        self.flat_hand_mean = flat_hand_mean
        self.check_finite = True

        def buf(key: str, value: Any, kind: torch.dtype = dtype) -> None:
            self.register_buffer(
                key, torch.as_tensor(np.ascontiguousarray(value), dtype=kind), persistent=False
            )

        comps = np.asarray(params["hands_components"], dtype=np.float64)
        mean = (
            np.zeros(45) if flat_hand_mean else np.asarray(params["hands_mean"], dtype=np.float64).reshape(45)
        )
        buf("faces", np.asarray(params["f"]).astype(np.int64), torch.int64)
        buf("v_template", params["v_template"])
        buf("shapedirs", np.asarray(params["shapedirs"])[:, :, :10])
        buf("posedirs", np.asarray(params["posedirs"]).reshape(NUM_VERTICES * 3, 135).T)
        buf("J_regressor", params["J_regressor"])
        buf("lbs_weights", params["weights"])
        buf("hands_components", comps)
        buf("hands_components_inv", np.linalg.inv(comps))
        buf("hand_mean", mean)
        if tip_vertex_ids is None:
            tip_vertex_ids = MANO_TIP_VERTEX_IDS[side]
        buf("tip_vertex_ids", np.asarray(tip_vertex_ids, dtype=np.int64), torch.int64)
        buf("_openpose_index", np.asarray(MANO21_TO_OPENPOSE), torch.int64)
        j_template = np.asarray(params["J_regressor"]) @ np.asarray(params["v_template"])
        j_shapedirs = np.einsum(
            "jv,vck->jck", np.asarray(params["J_regressor"]), np.asarray(params["shapedirs"])[:, :, :10]
        )
        buf("j_template", j_template)
        buf("j_shapedirs", j_shapedirs)
        order = [0, *[j for level in _LEVELS for j in level]]
        buf("_level_order_inv", np.argsort(order), torch.int64)

    # ------------------------------------------------------------------------------------------------------
    @property
    def pose_dim(self) -> int:
        """Width of ``hand_pose``: ``num_pca_comps`` with PCA, else 45."""
        return self.num_pca_comps if self.use_pca else 45

    def extra_repr(self) -> str:
        return (
            f"name={self.name!r}, side={self.side!r}, use_pca={self.use_pca}, "
            f"num_pca_comps={self.num_pca_comps}, flat_hand_mean={self.flat_hand_mean}"
        )

    def _inputs(self, global_orient: Any, hand_pose: Any, betas: Any, transl: Any) -> tuple[Tensor, ...]:
        dtype, device = self.v_template.dtype, self.v_template.device
        specs = {
            "global_orient": (global_orient, 3),
            "hand_pose": (hand_pose, self.pose_dim),
            "betas": (betas, tuple(range(1, 11))),
            "transl": (transl, 3),
        }
        given = {
            k: _as_param(k, v, w, dtype, device, self.check_finite)
            for k, (v, w) in specs.items()
            if v is not None
        }
        sizes = {k: v.shape[0] for k, v in given.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"all parameters must share the batch size B, got {sizes}")
        batch = next(iter(sizes.values()), 1)
        zeros = {"global_orient": 3, "hand_pose": self.pose_dim, "betas": 10, "transl": 3}
        out = []
        for key, width in zeros.items():
            value = given.get(key)
            if value is None:
                value = torch.zeros(batch, width, dtype=dtype, device=device)
            elif key == "betas" and value.shape[1] < 10:
                value = torch.cat([value, value.new_zeros(batch, 10 - value.shape[1])], dim=1)
            out.append(value)
        return tuple(out)

    def shaped_joints(self, betas: Tensor | None = None) -> Tensor:
        """Rest joints (B,16,3) of the shaped template (before pose and translation) [m]."""
        (_, _, betas_t, _) = self._inputs(None, None, betas, None)
        return self.j_template + torch.einsum("jck,bk->bjc", self.j_shapedirs, betas_t)

    def pca_to_axis_angle(self, coeffs: Tensor) -> Tensor:
        """PCA coefficients (B,k), k ≤ 45 → finger pose (B,45) axis-angle, mean added unless flat."""
        if not isinstance(coeffs, Tensor) or coeffs.ndim != 2 or not 1 <= coeffs.shape[1] <= 45:
            raise ValueError(
                f"coeffs must be a tensor of shape (B, k) with 1 <= k <= 45, "
                f"got {getattr(coeffs, 'shape', coeffs)}"
            )
        comps = self.hands_components[: coeffs.shape[1]]
        return coeffs.to(comps.dtype) @ comps + self.hand_mean

    def axis_angle_to_pca(self, pose45: Tensor, num_comps: int | None = None) -> Tensor:
        """Finger pose (B,45) axis-angle → PCA coefficients (B,num_comps) (default ``num_pca_comps``).

        ``c = (pose45 - mean) · inv(hands_components)`` truncated (mean = 0 for ``flat_hand_mean``).
        """
        if not isinstance(pose45, Tensor) or pose45.ndim != 2 or pose45.shape[1] != 45:
            raise ValueError(f"pose45 must have shape (B, 45), got {getattr(pose45, 'shape', pose45)}")
        n = self.num_pca_comps if num_comps is None else num_comps
        if not isinstance(n, int) or not 1 <= n <= 45:
            raise ValueError(f"num_comps must be an int in 1..45, got {num_comps!r}")
        full = (pose45.to(self.hand_mean.dtype) - self.hand_mean) @ self.hands_components_inv
        return full[:, :n]

    def full_pose(self, global_orient: Tensor, hand_pose: Tensor) -> Tensor:
        """(B,48) axis-angle: root + 15 finger joints (PCA decoded, mean added)."""
        pose45 = hand_pose @ self.hands_components[: self.num_pca_comps] if self.use_pca else hand_pose
        return torch.cat([global_orient, pose45 + self.hand_mean], dim=1)

    def forward(
        self,
        global_orient: Tensor | None = None,
        hand_pose: Tensor | None = None,
        betas: Tensor | None = None,
        transl: Tensor | None = None,
    ) -> HandOutput:
        global_orient, hand_pose, betas, transl = self._inputs(global_orient, hand_pose, betas, transl)
        batch = global_orient.shape[0]
        pose = self.full_pose(global_orient, hand_pose)
        rot = axis_angle_to_matrix(pose.view(batch, NUM_JOINTS, 3))  # (B,16,3,3)

        v_shaped = self.v_template + torch.einsum("vck,bk->bvc", self.shapedirs, betas)
        j_rest = self.j_template + torch.einsum("jck,bk->bjc", self.j_shapedirs, betas)
        eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
        pose_feature = (rot[:, 1:] - eye).reshape(batch, 135)
        v_posed = v_shaped + (pose_feature @ self.posedirs).view(batch, NUM_VERTICES, 3)

        # Kinematic chain, one batched step per level (wrist; MCP/CMC; PIP/MCP; DIP/IP).
        g_rot = [rot[:, 0]]
        g_pos = [j_rest[:, 0]]
        prev_rot, prev_pos = rot[:, :1].expand(batch, 5, 3, 3), j_rest[:, :1].expand(batch, 5, 3)
        prev_idx = [0] * 5
        for level in _LEVELS:
            idx = list(level)
            offset = j_rest[:, idx] - j_rest[:, prev_idx]
            cur_pos = prev_pos + (prev_rot @ offset.unsqueeze(-1)).squeeze(-1)
            cur_rot = prev_rot @ rot[:, idx]
            g_rot.append(cur_rot)
            g_pos.append(cur_pos)
            prev_rot, prev_pos, prev_idx = cur_rot, cur_pos, idx
        g_rot_t = torch.cat([g_rot[0].unsqueeze(1), *g_rot[1:]], dim=1)[:, self._level_order_inv]
        g_pos_t = torch.cat([g_pos[0].unsqueeze(1), *g_pos[1:]], dim=1)[:, self._level_order_inv]

        # Skinning transforms G'_k = G_k [I | -J_k], blended per vertex.
        skin_t = g_pos_t - (g_rot_t @ j_rest.unsqueeze(-1)).squeeze(-1)
        skin = torch.cat([g_rot_t.reshape(batch, NUM_JOINTS, 9), skin_t], dim=2)  # (B,16,12)
        blended = torch.einsum("vj,bjk->bvk", self.lbs_weights, skin)
        blend_rot = blended[..., :9].view(batch, NUM_VERTICES, 3, 3)
        vertices = (blend_rot @ v_posed.unsqueeze(-1)).squeeze(-1) + blended[..., 9:]

        offset = transl.unsqueeze(1)
        vertices = vertices + offset
        skeleton = g_pos_t + offset
        joints21 = torch.cat([skeleton, vertices[:, self.tip_vertex_ids]], dim=1)[:, self._openpose_index]
        return HandOutput(vertices=vertices, joints=joints21, skeleton_joints=skeleton, full_pose=pose)

    # ------------------------------------------------------------------------------------------------------
    def transform_params(
        self,
        global_orient: Tensor,
        transl: Tensor,
        betas: Tensor | None,
        rotation: Tensor,
        translation: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """Express MANO parameters in another frame ``x' = R x + t``.

        ``global_orient (B,3)``, ``transl (B,3)``, ``betas (B,≤10)`` or None, ``rotation (3,3)`` or (B,3,3),
        ``translation (3,)`` or (B,3). Returns ``(global_orient', transl')`` with
        ``R' = R·R0`` and ``transl' = R·transl − J0 + R·J0 + t`` (J0: shaped rest wrist), so that the hand
        posed with the new parameters equals the old hand mapped by ``(R, t)``.
        """
        global_orient, _, betas_t, transl = self._inputs(global_orient, None, betas, transl)
        dtype = global_orient.dtype
        rotation = torch.as_tensor(rotation, dtype=dtype, device=global_orient.device)
        translation = torch.as_tensor(translation, dtype=dtype, device=global_orient.device)
        if rotation.shape[-2:] != (3, 3) or translation.shape[-1] != 3:
            raise ValueError(
                f"rotation must be (3,3) or (B,3,3) and translation (3,) or (B,3), got "
                f"{tuple(rotation.shape)} and {tuple(translation.shape)}"
            )
        j0 = self.j_template[0] + torch.einsum("ck,bk->bc", self.j_shapedirs[0], betas_t)
        new_rot = rotation @ axis_angle_to_matrix(global_orient)
        rj0 = (rotation @ j0.unsqueeze(-1)).squeeze(-1)
        new_transl = (rotation @ transl.unsqueeze(-1)).squeeze(-1) - j0 + rj0 + translation
        return matrix_to_axis_angle(new_rot), new_transl


def _resolve_model_dir(model_path: str | os.PathLike[str] | None) -> Path | None:
    if model_path is None:
        env = os.environ.get("EV2HANDS_MANO_DIR")
        return Path(env) if env else None
    if str(model_path) == STANDIN:
        return None
    return Path(model_path)


def load_hand_model(
    side: str,
    model_path: str | os.PathLike[str] | None = None,
    num_pca_comps: int = 6,
    flat_hand_mean: bool = False,
    use_pca: bool = True,
    dtype: torch.dtype = torch.float32,
) -> HandModel:
    """Hand layer for ``side`` ('left' or 'right').

    ``model_path``: a folder with ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (or one such file) → genuine MANO
    loaded without chumpy (see :mod:`ev2hands.hands.mano_io`); ``None`` → ``EV2HANDS_MANO_DIR`` when set,
    else the embedded stand-in; ``"standin"`` → always the stand-in (which is **not MANO**).
    """
    check_side(side)
    model_dir = _resolve_model_dir(model_path)
    if model_dir is None:
        from ev2hands.hands.standin import STANDIN_NAME, standin_params, standin_tip_vertex_ids

        params: Mapping[str, Any] = standin_params(side)
        tips: Any = standin_tip_vertex_ids(side)
        name = STANDIN_NAME
    else:
        from ev2hands.hands.mano_io import load_mano_params

        params = load_mano_params(side, model_dir)
        tips = MANO_TIP_VERTEX_IDS[side]
        name = "mano"
    assert np.asarray(params["f"]).shape == (NUM_FACES, 3)
    return HandModel(
        params,
        side,
        num_pca_comps=num_pca_comps,
        flat_hand_mean=flat_hand_mean,
        use_pca=use_pca,
        dtype=dtype,
        tip_vertex_ids=tips,
        name=name,
    )
