"""The loss terms of Ev2Hands, one ``nn.Module`` each (paper Sec. 3.4; docs/losses_metrics.md).

Every term is called as ``term(outputs, batch) -> scalar tensor`` (unweighted) on

* ``outputs``: the network's dict, hands [left, right]: ``joints (B,2,21,3)`` m, ``vertices (B,2,778,3)`` m,
  ``global_orient (B,2,3)``, ``hand_pose (B,2,P)``, ``betas (B,2,10)``, ``transl (B,2,3)`` m,
  ``presence_logit (B,2)``, ``seg_logits (B,N,4)``;
* ``batch``: ``ev2hands.data.collate_event_batch`` output: the same MANO keys and ``joints``, ``joints_2d
  (B,2,21,2)`` px, ``present (B,2)`` bool, ``K (B,3,3)``, ``point_labels (B,N)``, ``has_mano``, ``has_seg``.

Masks: a hand that is not ``present`` adds nothing (except to ``presence``); MANO targets need
``has_mano``, segmentation targets ``has_seg``; inter-hand and intersection terms need both hands.
Averages run over the unmasked entries only, and an empty mask gives an exact 0 that still backpropagates
(zero gradients), never NaN.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from ev2hands.data.targets import IGNORE_INDEX
from ev2hands.hands import PenetrationLoss
from ev2hands.hands.collisions import fuse_hands
from ev2hands.hands.rotations import axis_angle_to_matrix

__all__ = [
    "InterhandJointsLoss",
    "InterhandShapeLoss",
    "InterhandTranslLoss",
    "IntersectionLoss",
    "Joints2DLoss",
    "JointsLoss",
    "LossTerm",
    "ManoOrientLoss",
    "ManoParamLoss",
    "ManoRegularizer",
    "PresenceLoss",
    "SegmentationLoss",
    "masked_mean",
    "project_points",
    "safe_norm",
    "zero_masked",
]

MM_PER_M = 1000.0
WRIST = 0


def safe_norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Euclidean norm along ``dim`` with a zero (not NaN) gradient where the vector is 0."""
    squared = (x * x).sum(dim)
    positive = squared > 0
    return torch.where(positive, torch.where(positive, squared, torch.ones_like(squared)).sqrt(), 0.0)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` where ``mask`` (same shape, bool) is set; exactly 0 when the mask is empty.

    Masked-out entries are replaced (not multiplied) by 0, so a NaN there never leaks into the result.
    """
    selected = torch.where(mask, values, torch.zeros_like(values))
    return selected.sum() / mask.sum().clamp_min(1).to(values.dtype)


def zero_masked(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``values`` with the entries of masked-out leading positions set to 0 (``mask`` broadcast on the right).

    Applied to differences *before* any nonlinearity, so NaN/Inf in an absent hand's prediction or target
    reaches neither the loss nor the gradient.
    """
    expanded = mask.reshape(*mask.shape, *([1] * (values.ndim - mask.ndim)))
    return torch.where(expanded, values, torch.zeros_like(values))


def project_points(points: torch.Tensor, K: torch.Tensor, min_depth_m: float = 0.01) -> torch.Tensor:
    """Pinhole projection ``(K · X) / w`` of ``points (B,...,3)`` metres with per-sample ``K (B,3,3)`` → px.

    The homogeneous depth ``w`` is clamped to at least ``min_depth_m``, so points behind or at the camera
    (an untrained network) give large but finite pixels instead of inf/NaN.
    """
    flat = points.reshape(points.shape[0], -1, 3)
    homogeneous = flat @ K.to(points.dtype).transpose(1, 2)
    depth = homogeneous[..., 2:3].clamp_min(min_depth_m)
    return (homogeneous[..., :2] / depth).reshape(*points.shape[:-1], 2)


def _get(mapping: Mapping[str, Any], key: str, where: str, term: str) -> Any:
    if key not in mapping:
        raise ValueError(f"loss term '{term}': {where} has no '{key}' (keys: {sorted(mapping)})")
    return mapping[key]


def _flag(batch: Mapping[str, Any], key: str, like: torch.Tensor) -> torch.Tensor:
    """``batch[key]`` as a ``(B,)`` bool tensor on ``like``'s device; all True when absent."""
    value = batch.get(key)
    if value is None:
        return torch.ones(like.shape[0], dtype=torch.bool, device=like.device)
    return torch.as_tensor(value, device=like.device).bool().reshape(-1)


class LossTerm(nn.Module):
    """Base class: ``forward(outputs, batch) -> scalar``; ``outputs_needed`` are the network keys it reads."""

    name: ClassVar[str] = ""
    outputs_needed: ClassVar[tuple[str, ...]] = ()

    def present(self, batch: Mapping[str, Any], like: torch.Tensor) -> torch.Tensor:
        """``present (B,2)`` bool on ``like``'s device."""
        present = torch.as_tensor(_get(batch, "present", "batch", self.name), device=like.device).bool()
        if present.ndim != 2 or present.shape[1] != 2:
            raise ValueError(
                f"loss term '{self.name}': batch['present'] must be (B, 2), got {tuple(present.shape)}"
            )
        return present

    def pair(
        self, outputs: Mapping[str, Any], batch: Mapping[str, Any], key: str, target_key: str | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prediction ``outputs[key]`` and target ``batch[target_key or key]`` with equal shapes."""
        pred = _get(outputs, key, "outputs", self.name)
        target = torch.as_tensor(_get(batch, target_key or key, "batch", self.name), device=pred.device)
        if pred.shape != target.shape:
            raise ValueError(
                f"loss term '{self.name}': outputs['{key}'] {tuple(pred.shape)} and "
                f"batch['{target_key or key}'] {tuple(target.shape)} differ in shape"
            )
        return pred, target.to(pred.dtype)


class JointsLoss(LossTerm):
    """3D joint loss (paper Eq. 1): mean per-joint Euclidean error in **millimetres** per present hand.

    ``relative=False`` (``joints``): camera-frame joints. ``relative=True`` (``joints_rel``): joints 1..20
    minus the wrist, in prediction and target (the wrist itself, always 0, is left out).
    """

    outputs_needed = ("joints",)

    def __init__(self, relative: bool = False) -> None:
        super().__init__()
        self.relative = bool(relative)
        self.name = "joints_rel" if relative else "joints"

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pred, target = self.pair(outputs, batch, "joints")
        if self.relative:
            pred = pred[:, :, WRIST + 1 :] - pred[:, :, WRIST : WRIST + 1]
            target = target[:, :, WRIST + 1 :] - target[:, :, WRIST : WRIST + 1]
        mask = self.present(batch, pred)
        per_hand = safe_norm(zero_masked(pred - target, mask)).mean(-1) * MM_PER_M  # (B,2)
        return masked_mean(per_hand, mask)


class Joints2DLoss(LossTerm):
    """2D reprojection loss (paper's L_joints2D) of the present hands.

    Predicted joints are projected with **each sample's own** ``batch["K"]``; the loss is the mean per-joint
    Euclidean distance in **pixels** to ``batch["joints_2d"]``.
    """

    name = "joints_2d"
    outputs_needed = ("joints",)

    def __init__(self, min_depth_m: float = 0.01) -> None:
        super().__init__()
        if not min_depth_m > 0:
            raise ValueError(f"min_depth_m must be positive (metres), got {min_depth_m!r}")
        self.min_depth_m = float(min_depth_m)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pred = _get(outputs, "joints", "outputs", self.name)
        K = torch.as_tensor(_get(batch, "K", "batch", self.name), device=pred.device)
        target = torch.as_tensor(_get(batch, "joints_2d", "batch", self.name), device=pred.device)
        if K.shape != (pred.shape[0], 3, 3):
            raise ValueError(f"loss term '{self.name}': batch['K'] must be (B, 3, 3), got {tuple(K.shape)}")
        if target.shape != (*pred.shape[:-1], 2):
            raise ValueError(
                f"loss term '{self.name}': batch['joints_2d'] must be {(*pred.shape[:-1], 2)}, got "
                f"{tuple(target.shape)}"
            )
        mask = self.present(batch, pred)
        pixels = project_points(zero_masked(pred, mask), K, self.min_depth_m)
        per_hand = safe_norm(zero_masked(pixels - target.to(pixels.dtype), mask)).mean(-1)
        return masked_mean(per_hand, mask)


class ManoParamLoss(LossTerm):
    """MANO parameter loss of one parameter vector per present hand with ``has_mano``.

    ``kind="l2"``: mean squared error over the vector's components (θ PCA pose, β shape, R axis-angle);
    ``kind="l1"``: mean absolute error (t, metres). (The paper writes ‖·‖²; the mean over components
    instead of the sum follows the official code, for which the paper weights were chosen.)
    """

    def __init__(self, key: str, kind: str = "l2", name: str | None = None) -> None:
        super().__init__()
        if kind not in ("l1", "l2"):
            raise ValueError(f"kind must be 'l1' or 'l2', got {kind!r}")
        self.key = key
        self.kind = kind
        self.name = name or f"mano_{key}"
        self.outputs_needed = (key,)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pred, target = self.pair(outputs, batch, self.key)
        mask = self.present(batch, pred) & _flag(batch, "has_mano", pred)[:, None]
        diff = zero_masked(pred - target, mask)
        per_hand = (diff.abs() if self.kind == "l1" else diff * diff).mean(-1)
        return masked_mean(per_hand, mask)


class ManoOrientLoss(ManoParamLoss):
    """MANO global-rotation loss per present hand with ``has_mano`` (``mano_orient``).

    Networks with an axis-angle output: the ℓ2 of :class:`ManoParamLoss` on ``global_orient`` (paper). When
    the outputs hold ``rot6d (B,2,6)`` (``rotation="rot6d"``: the predicted matrix's first two columns) the
    predicted matrix ``R̂`` is compared with the GT's ``R`` by the chordal distance ``‖R̂ − R‖²_F / 6``:
    smooth everywhere (no 2π wrap, no singularity at π), ``(4 − 4 cos δ) / 6 ≈ δ²/3`` for a rotation error
    of ``δ`` rad, i.e. the axis-angle term's mean square for small errors, so ``λ_MANO`` keeps its meaning.
    """

    def __init__(self) -> None:
        super().__init__("global_orient", "l2", name="mano_orient")

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        if "rot6d" not in outputs:
            return super().forward(outputs, batch)
        rot6d = outputs["rot6d"]
        target = torch.as_tensor(_get(batch, "global_orient", "batch", self.name), device=rot6d.device)
        if rot6d.shape[:-1] != target.shape[:-1] or rot6d.shape[-1] != 6 or target.shape[-1] != 3:
            raise ValueError(
                f"loss term '{self.name}': outputs['rot6d'] {tuple(rot6d.shape)} must be (B, 2, 6) and "
                f"batch['global_orient'] {tuple(target.shape)} (B, 2, 3)"
            )
        mask = self.present(batch, rot6d) & _flag(batch, "has_mano", rot6d)[:, None]
        c1, c2 = rot6d[..., :3], rot6d[..., 3:]
        pred = torch.stack([c1, c2, torch.linalg.cross(c1, c2, dim=-1)], dim=-1)
        gt = axis_angle_to_matrix(zero_masked(target.to(rot6d.dtype), mask))
        diff = zero_masked(pred - gt, mask)
        per_hand = (diff * diff).sum((-1, -2)) / 6.0
        return masked_mean(per_hand, mask)


class SegmentationLoss(LossTerm):
    """Weighted per-point cross-entropy on ``seg_logits (B,N,C)`` against ``point_labels (B,N)``.

    Points labelled with ``ignore_labels`` (default: 3, the paper's unsupervised "no class" key — mixed
    pixels and noise), ``IGNORE_INDEX`` or in samples without ``has_seg`` are not supervised. Reduction:
    ``Σ w_y · CE / Σ w_y`` over the supervised points of the batch (``CrossEntropyLoss``'s weighted mean).
    """

    name = "seg"
    outputs_needed = ("seg_logits",)

    def __init__(
        self, class_weights: Sequence[float] = (1.0, 30.0, 30.0, 10.0), ignore_labels: Sequence[int] = (3,)
    ) -> None:
        super().__init__()
        weights = [float(w) for w in class_weights]
        if not weights or any(not (w >= 0) for w in weights):
            raise ValueError(f"seg_class_weights must be non-negative numbers, got {list(class_weights)}")
        self.register_buffer("class_weights", torch.tensor(weights), persistent=False)
        self.ignore_labels = tuple(int(c) for c in ignore_labels)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        logits = _get(outputs, "seg_logits", "outputs", self.name)
        num_classes = self.class_weights.numel()
        if logits.ndim != 3 or logits.shape[-1] != num_classes:
            raise ValueError(
                f"loss term 'seg': outputs['seg_logits'] must be (B, N, {num_classes}) (one weight per "
                f"class), got {tuple(logits.shape)}"
            )
        labels = torch.as_tensor(_get(batch, "point_labels", "batch", self.name), device=logits.device).long()
        if labels.shape != logits.shape[:2]:
            raise ValueError(
                f"loss term 'seg': batch['point_labels'] must be {tuple(logits.shape[:2])}, got "
                f"{tuple(labels.shape)}"
            )
        keep = (labels >= 0) & (labels < num_classes) & _flag(batch, "has_seg", logits)[:, None]
        for c in self.ignore_labels:
            keep &= labels != c
        target = torch.where(keep, labels, torch.full_like(labels, IGNORE_INDEX))
        per_point = F.cross_entropy(
            logits.reshape(-1, num_classes), target.reshape(-1), ignore_index=IGNORE_INDEX, reduction="none"
        )
        class_weights = self.class_weights.to(logits.device, logits.dtype)
        weights = class_weights[target.clamp_min(0).reshape(-1)] * keep.reshape(-1)
        return (per_point * weights).sum() / weights.sum().clamp_min(torch.finfo(logits.dtype).tiny)


class InterhandShapeLoss(LossTerm):
    """‖β̂_left − β̂_right‖² (mean over the 10 components) of the predictions, samples with both hands."""

    name = "interhand_shape"
    outputs_needed = ("betas",)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        betas = _get(outputs, "betas", "outputs", self.name)
        both = self.present(batch, betas).all(dim=1)
        diff = zero_masked(betas[:, 0] - betas[:, 1], both)
        return masked_mean((diff * diff).mean(-1), both)


class InterhandJointsLoss(LossTerm):
    """I_J: mean over joints of ‖(Ĵ_L,i − Ĵ_R,i) − (J_L,i − J_R,i)‖² in **m²**, samples with both hands."""

    name = "interhand_joints"
    outputs_needed = ("joints",)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pred, target = self.pair(outputs, batch, "joints")
        both = self.present(batch, pred).all(dim=1)
        diff = zero_masked((pred[:, 0] - pred[:, 1]) - (target[:, 0] - target[:, 1]), both)
        return masked_mean((diff * diff).sum(-1).mean(-1), both)


class InterhandTranslLoss(LossTerm):
    """I_T: ‖(t̂_L − t̂_R) − (t_L − t_R)‖² in **m²**, samples with both hands and ``has_mano``."""

    name = "interhand_transl"
    outputs_needed = ("transl",)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pred, target = self.pair(outputs, batch, "transl")
        mask = self.present(batch, pred).all(dim=1) & _flag(batch, "has_mano", pred)
        diff = zero_masked((pred[:, 0] - pred[:, 1]) - (target[:, 0] - target[:, 1]), mask)
        return masked_mean((diff * diff).sum(-1), mask)


class IntersectionLoss(LossTerm):
    """Conic distance-field penetration (``ev2hands.hands.PenetrationLoss``) of both predicted hands fused
    into one mesh, **each sample with its own vertices**, averaged over the samples with both hands present
    (samples without collisions count as 0). Self-intersections of each hand count too (paper Sec. 3.4).

    Non-finite vertices give NaN (so the trainer's NaN guard stops the run) instead of an exception.
    """

    name = "intersection"
    outputs_needed = ("vertices",)

    def __init__(
        self,
        sigma: float = 0.5,
        exponent: int = 8,
        faces: tuple[torch.Tensor, torch.Tensor] | None = None,
        hand_model_path: str | None = None,
    ) -> None:
        super().__init__()
        self.penetration = PenetrationLoss(sigma=sigma, exponent=exponent)
        self.hand_model_path = hand_model_path
        self._faces = None if faces is None else (torch.as_tensor(faces[0]), torch.as_tensor(faces[1]))

    def faces(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Left and right faces (loaded from the hand model on first use unless given)."""
        if self._faces is None:
            from ev2hands.hands import load_hand_model

            self._faces = tuple(
                load_hand_model(side, model_path=self.hand_model_path).faces.detach().cpu().clone()
                for side in ("left", "right")
            )
        return self._faces

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        vertices = _get(outputs, "vertices", "outputs", self.name)
        if vertices.ndim != 4 or vertices.shape[1] != 2 or vertices.shape[-1] != 3:
            raise ValueError(
                f"loss term '{self.name}': outputs['vertices'] must be (B, 2, V, 3), got "
                f"{tuple(vertices.shape)}"
            )
        both = self.present(batch, vertices).all(dim=1)
        zero = vertices.sum() * 0.0
        rows = torch.nonzero(both).reshape(-1)
        if rows.numel() == 0:
            return zero
        sub = vertices.index_select(0, rows)
        if not bool(torch.isfinite(sub).all()):
            return zero + float("nan")
        left_faces, right_faces = self.faces()
        fused, faces = fuse_hands(sub[:, 0], sub[:, 1], left_faces, right_faces)
        return self.penetration(fused, faces).sum() / rows.numel() + zero


class ManoRegularizer(LossTerm):
    """Tikhonov regulariser (paper): ``λθ ‖θ̂‖² + λβ ‖β̂‖²`` on the predicted PCA pose and shape coefficients,
    mean over the present hands. Needs no target (works on real data). The squared norms are means over
    the components, as in the official code (``0.025 · (1e3 · mean β² + mean θ²)``), which is where the
    paper's λθ = 0.025 and λβ = 25 come from."""

    name = "regularizer"
    outputs_needed = ("hand_pose", "betas")

    def __init__(self, reg_pose: float = 0.025, reg_shape: float = 25.0) -> None:
        super().__init__()
        self.reg_pose = float(reg_pose)
        self.reg_shape = float(reg_shape)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        pose = _get(outputs, "hand_pose", "outputs", self.name)
        betas = _get(outputs, "betas", "outputs", self.name)
        mask = self.present(batch, pose)
        pose, betas = zero_masked(pose, mask), zero_masked(betas, mask)
        per_hand = self.reg_pose * (pose * pose).mean(-1) + self.reg_shape * (betas * betas).mean(-1)
        return masked_mean(per_hand, mask)


class PresenceLoss(LossTerm):
    """Binary cross-entropy with logits of ``presence_logit (B,2)`` against ``present``, mean over hands."""

    name = "presence"
    outputs_needed = ("presence_logit",)

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> torch.Tensor:
        logits = _get(outputs, "presence_logit", "outputs", self.name)
        target = self.present(batch, logits)
        if logits.shape != target.shape:
            raise ValueError(
                f"loss term 'presence': outputs['presence_logit'] must be {tuple(target.shape)}, got "
                f"{tuple(logits.shape)}"
            )
        return F.binary_cross_entropy_with_logits(logits, target.to(logits.dtype))
