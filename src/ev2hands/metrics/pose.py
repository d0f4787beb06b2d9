"""3D hand-pose metrics on two-hand joints: PCK curves and AUC (R / RR / absolute), MPJPE, MRRPE.

Inputs are joints ``(N, 2, 21, 3)`` in **metres**, hands ordered [left, right], joint 0 = wrist (our
OpenPose order), as numpy arrays or torch tensors (any device; gradients are ignored). Errors are
reported in **millimetres**. ``present (N, 2)`` bool leaves missing hands out (default: every hand counts).

PCK at threshold ``s`` mm is the fraction of the evaluated joints whose Euclidean error is **strictly
below** ``s``; thresholds are ``0, 1, ..., max_mm``. Errors are rounded to 1 µm first, so float round-off
of the inputs (float32, metre → mm) never decides a tie: a constant 20 mm offset fails at 20 mm and passes
at 21. The evaluated joints of all frames are pooled (for frames with both hands this equals the
official mean over frames of the per-frame 42-joint PCK).

Modes:

* ``"relative"`` (R-PCK): each hand minus its **own** wrist, in prediction and ground truth. The wrists
  then have zero error and stay in the count (as in the official code).
* ``"right_relative"`` (RR-PCK): **both** hands minus the **right** wrist. A frame whose right hand is
  absent cannot be evaluated and is left out entirely (its left hand too).
* ``"absolute"``: camera-frame positions.

AUC normalisation (``normalize=``):

* ``"official"`` (default, Ev2Hands code): trapezoid over the thresholds with unit spacing divided by
  their **count** ``max_mm + 1``. Because PCK(0) = 0 under the strict ``<``, a perfect prediction scores
  ``(max_mm − 0.5) / (max_mm + 1)``: 0.98515 for 0–100 mm, 0.97059 for 0–50 mm.
* ``"unit"``: the threshold axis rescaled to [0, 1] (trapezoid divided by ``max_mm``); perfect =
  ``1 − 0.5 / max_mm`` (0.995 for 0–100 mm).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

__all__ = [
    "MODES",
    "NORMALIZATIONS",
    "as_numpy",
    "auc_from_curve",
    "joint_errors_mm",
    "mpjpe_mm",
    "mrrpe_mm",
    "pck_auc",
    "pck_curve",
    "per_action_metrics",
    "pose_metrics",
]

MODES = ("relative", "right_relative", "absolute")
NORMALIZATIONS = ("official", "unit")
NUM_JOINTS = 21
WRIST = 0
RIGHT = 1
#: Errors are rounded to this many decimals of a millimetre (1 µm) before thresholding.
ERROR_DECIMALS = 3


def as_numpy(value: Any, name: str, dtype: type = np.float64) -> np.ndarray:
    """``value`` (numpy array, torch tensor or nested sequence) as a numpy array of ``dtype``."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu()
        if value.dtype == torch.bfloat16:
            value = value.float()
        value = value.numpy()
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a numeric array, got {type(value).__name__} ({exc})") from None


def _joints(value: Any, name: str) -> np.ndarray:
    joints = as_numpy(value, name)
    if joints.ndim != 4 or joints.shape[1:] != (2, NUM_JOINTS, 3):
        raise ValueError(f"{name}: expected shape (N, 2, 21, 3) metres [left, right], got {joints.shape}")
    return joints


def _present(present: Any, num_frames: int) -> np.ndarray:
    if present is None:
        return np.ones((num_frames, 2), dtype=bool)
    mask = as_numpy(present, "present", dtype=np.float64)
    if mask.shape != (num_frames, 2):
        raise ValueError(f"present: expected shape ({num_frames}, 2) bool [left, right], got {mask.shape}")
    return mask != 0


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")


def _check_max_mm(max_mm: Any) -> int:
    if isinstance(max_mm, bool) or not isinstance(max_mm, int | np.integer) or max_mm < 1:
        raise ValueError(f"max_mm: expected a positive integer number of millimetres, got {max_mm!r}")
    return int(max_mm)


def joint_errors_mm(pred: Any, gt: Any, mode: str, present: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint Euclidean errors in mm under ``mode`` and which of them are evaluated.

    Args:
        pred, gt: ``(N, 2, 21, 3)`` metres, [left, right].
        mode: ``"relative"``, ``"right_relative"`` or ``"absolute"`` (see the module docstring).
        present: ``(N, 2)`` bool; ``None`` = every hand counts.

    Returns:
        ``errors (N, 2, 21)`` float64 mm (0 where not evaluated) and ``valid (N, 2, 21)`` bool.
    """
    _check_mode(mode)
    pred_j, gt_j = _joints(pred, "pred"), _joints(gt, "gt")
    if pred_j.shape != gt_j.shape:
        raise ValueError(f"pred and gt must have the same shape, got {pred_j.shape} and {gt_j.shape}")
    hands = _present(present, pred_j.shape[0])
    if mode == "relative":
        pred_j = pred_j - pred_j[:, :, WRIST : WRIST + 1]
        gt_j = gt_j - gt_j[:, :, WRIST : WRIST + 1]
    elif mode == "right_relative":
        pred_j = pred_j - pred_j[:, RIGHT : RIGHT + 1, WRIST : WRIST + 1]
        gt_j = gt_j - gt_j[:, RIGHT : RIGHT + 1, WRIST : WRIST + 1]
        hands = hands & hands[:, RIGHT : RIGHT + 1]
    valid = np.broadcast_to(hands[:, :, None], pred_j.shape[:3]).copy()
    with np.errstate(invalid="ignore", over="ignore"):
        errors = np.linalg.norm(pred_j - gt_j, axis=-1) * 1000.0
    bad = valid & ~np.isfinite(errors)
    if bad.any():
        frame = int(np.argwhere(bad)[0, 0])
        raise ValueError(
            f"pred/gt: non-finite joints in an evaluated hand (first at frame {frame}); mark missing hands "
            "with present=False"
        )
    # Round to 1 µm so that float round-off (float32 joints, metre → mm) never decides a threshold tie.
    return np.where(valid, np.round(errors, ERROR_DECIMALS), 0.0), valid


def _curve_from_errors(errors: np.ndarray, max_mm: int) -> np.ndarray:
    """PCK ``(max_mm + 1,)`` of flat errors (mm) at thresholds 0..max_mm, strict ``<``; nan if empty."""
    if errors.size == 0:
        return np.full(max_mm + 1, np.nan)
    thresholds = np.arange(max_mm + 1, dtype=np.float64)
    below = np.searchsorted(np.sort(errors), thresholds, side="left")
    return below / errors.size


def pck_curve(pred: Any, gt: Any, mode: str, max_mm: int = 100, present: Any = None) -> np.ndarray:
    """PCK curve ``(max_mm + 1,)`` float64 at thresholds 0, 1, ..., ``max_mm`` mm (strict ``<``).

    Args:
        pred, gt: joints ``(N, 2, 21, 3)`` metres, [left, right]; numpy or torch.
        mode: ``"relative"`` (each hand relative to its own wrist), ``"right_relative"`` (both hands
            relative to the right wrist; frames without a right hand are left out) or ``"absolute"``.
        max_mm: last threshold in mm (integer).
        present: ``(N, 2)`` bool, missing hands are left out; default every hand counts.

    Returns all-nan when no joint is evaluated.
    """
    max_mm = _check_max_mm(max_mm)
    errors, valid = joint_errors_mm(pred, gt, mode, present)
    return _curve_from_errors(errors[valid], max_mm)


def auc_from_curve(curve: Any, normalize: str = "official") -> float:
    """Area under a PCK curve sampled at 0, 1, ..., max_mm mm (see the module docstring for ``normalize``)."""
    if normalize not in NORMALIZATIONS:
        raise ValueError(f"normalize: expected one of {list(NORMALIZATIONS)}, got {normalize!r}")
    values = as_numpy(curve, "curve")
    if values.ndim != 1 or values.size < 2:
        raise ValueError(f"curve: expected a 1-D PCK curve with at least 2 thresholds, got {values.shape}")
    area = float((values[1:] + values[:-1]).sum() / 2.0)
    return area / (values.size if normalize == "official" else values.size - 1)


def pck_auc(
    pred: Any,
    gt: Any,
    mode: str,
    max_mm: int = 100,
    present: Any = None,
    normalize: str = "official",
) -> float:
    """AUC of :func:`pck_curve` (official normalisation: trapezoid / number of thresholds); nan if empty."""
    return auc_from_curve(pck_curve(pred, gt, mode, max_mm, present), normalize)


def mpjpe_mm(pred: Any, gt: Any, present: Any = None, mode: str = "relative") -> float:
    """Mean per-joint position error in mm, by default root-relative (each hand minus its own wrist).

    The wrists (zero error in ``"relative"`` mode) stay in the mean, as in the official 42-joint
    ``joint_loss``. Missing hands (``present`` False) are left out; nan when no joint is evaluated.
    """
    errors, valid = joint_errors_mm(pred, gt, mode, present)
    return float(errors[valid].mean()) if valid.any() else math.nan


def mrrpe_mm(pred: Any, gt: Any, present: Any = None) -> float:
    """Mean relative-root position error in mm: ``‖(p̂_L,wrist − p̂_R,wrist) − (p_L,wrist − p_R,wrist)‖``.

    Only frames with both hands present count (InterHand2.6M's definition); nan when there is none.
    """
    pred_j, gt_j = _joints(pred, "pred"), _joints(gt, "gt")
    if pred_j.shape != gt_j.shape:
        raise ValueError(f"pred and gt must have the same shape, got {pred_j.shape} and {gt_j.shape}")
    both = _present(present, pred_j.shape[0]).all(axis=1)
    if not both.any():
        return math.nan
    pred_rel = pred_j[both, 0, WRIST] - pred_j[both, RIGHT, WRIST]
    gt_rel = gt_j[both, 0, WRIST] - gt_j[both, RIGHT, WRIST]
    errors = np.linalg.norm(pred_rel - gt_rel, axis=-1) * 1000.0
    if not np.isfinite(errors).all():
        raise ValueError("pred/gt: non-finite wrists in frames with both hands present")
    return float(errors.mean())


def pose_metrics(
    pred: Any, gt: Any, present: Any = None, max_mm: int = 100, normalize: str = "official"
) -> dict[str, float]:
    """The fixed-name pose metrics of a set of frames.

    Keys: ``r_auc``, ``rr_auc``, ``abs_auc`` (0–``max_mm``), ``r_auc_50``, ``rr_auc_50``, ``abs_auc_50``
    (0–50 mm, the official synthetic validation), ``mpjpe_mm``, ``mrrpe_mm``.
    """
    out: dict[str, float] = {}
    for key, mode in (("r", "relative"), ("rr", "right_relative"), ("abs", "absolute")):
        errors, valid = joint_errors_mm(pred, gt, mode, present)
        flat = errors[valid]
        out[f"{key}_auc"] = auc_from_curve(_curve_from_errors(flat, _check_max_mm(max_mm)), normalize)
        out[f"{key}_auc_50"] = auc_from_curve(_curve_from_errors(flat, 50), normalize)
        if mode == "relative":
            out["mpjpe_mm"] = float(flat.mean()) if flat.size else math.nan
    out["mrrpe_mm"] = mrrpe_mm(pred, gt, present)
    return out


def per_action_metrics(
    pred: Any,
    gt: Any,
    action: Sequence[Any] | np.ndarray,
    present: Any = None,
    max_mm: int = 100,
    normalize: str = "official",
) -> dict[str, dict[str, float]]:
    """:func:`pose_metrics` per action label, plus ``"frames"`` (the number of frames of that action).

    Args:
        action: ``(N,)`` labels (strings or ints), one per frame; groups are sorted by label.
    """
    pred_j, gt_j = _joints(pred, "pred"), _joints(gt, "gt")
    labels = np.asarray([str(a) for a in (action.tolist() if hasattr(action, "tolist") else action)])
    if labels.shape != (pred_j.shape[0],):
        raise ValueError(f"action: expected one label per frame ({pred_j.shape[0]}), got {labels.shape}")
    hands = _present(present, pred_j.shape[0])
    out: dict[str, dict[str, float]] = {}
    for name in sorted(set(labels.tolist())):
        rows = labels == name
        values = pose_metrics(pred_j[rows], gt_j[rows], hands[rows], max_mm, normalize)
        values["frames"] = float(rows.sum())
        out[name] = values
    return out
