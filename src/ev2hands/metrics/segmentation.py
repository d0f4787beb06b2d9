"""Per-point segmentation metrics: confusion matrix, accuracy and mean IoU.

Classes (``ev2hands.data``): 0 background/forearm, 1 left, 2 right, 3 "no class" (a pixel whose events
disagree, or augmentation noise). Points labelled with an ``ignore_labels`` class (default: 3, the
unsupervised "no class") or :data:`~ev2hands.data.targets.IGNORE_INDEX` are **not evaluated**; a point
of an evaluated class predicted as class 3 counts as wrong.

* accuracy = correctly classified evaluated points / evaluated points;
* IoU_c = TP_c / (TP_c + FP_c + FN_c) over the evaluated points, for each evaluated class c;
  mIoU = mean IoU over the evaluated classes whose union is non-empty (nan if none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch

from ev2hands.data.targets import IGNORE_INDEX

__all__ = [
    "CLASS_NAMES",
    "confusion_matrix",
    "predicted_labels",
    "scores_from_confusion",
    "segmentation_accuracy",
    "segmentation_miou",
]

CLASS_NAMES = ("background", "left", "right", "no_class")


def _tensor(value: Any, name: str) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.detach()
    try:
        return torch.as_tensor(value)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{name}: expected an array, got {type(value).__name__} ({exc})") from None


def predicted_labels(pred: Any, num_classes: int = 4) -> torch.Tensor:
    """Class ids from logits ``(..., num_classes)`` (argmax) or from integer labels ``(...)``."""
    pred_t = _tensor(pred, "pred")
    if pred_t.is_floating_point():
        if pred_t.ndim < 1 or pred_t.shape[-1] != num_classes:
            raise ValueError(
                f"pred: floating-point logits must end with a {num_classes}-class axis, got "
                f"{tuple(pred_t.shape)}"
            )
        return pred_t.argmax(-1)
    return pred_t.long()


def confusion_matrix(
    pred: Any,
    labels: Any,
    num_classes: int = 4,
    ignore_labels: Sequence[int] = (3,),
    mask: Any = None,
) -> torch.Tensor:
    """Confusion matrix ``(C, C)`` int64, rows = label, columns = prediction, of the evaluated points.

    Args:
        pred: logits ``(B, N, C)`` or labels ``(B, N)``.
        labels: ``(B, N)`` int, ``IGNORE_INDEX`` (−100) where unknown.
        ignore_labels: label classes that are not evaluated (default: 3, "no class").
        mask: optional ``(B,)`` bool (e.g. ``has_seg``): samples to evaluate.
    """
    pred_l = predicted_labels(pred, num_classes)
    labels_t = _tensor(labels, "labels").long().to(pred_l.device)
    if pred_l.shape != labels_t.shape:
        raise ValueError(
            f"pred and labels must cover the same points, got {tuple(pred_l.shape)} and "
            f"{tuple(labels_t.shape)}"
        )
    keep = (labels_t != IGNORE_INDEX) & (labels_t >= 0) & (labels_t < num_classes)
    for c in ignore_labels:
        keep &= labels_t != int(c)
    if mask is not None:
        mask_t = _tensor(mask, "mask").bool().to(pred_l.device)
        if mask_t.shape != labels_t.shape[: mask_t.ndim]:
            raise ValueError(f"mask: expected shape {tuple(labels_t.shape[:1])}, got {tuple(mask_t.shape)}")
        keep &= mask_t.reshape(mask_t.shape + (1,) * (labels_t.ndim - mask_t.ndim))
    bad = keep & ((pred_l < 0) | (pred_l >= num_classes))
    if bool(bad.any()):
        raise ValueError(f"pred: predicted classes must lie in [0, {num_classes}), got {int(pred_l[bad][0])}")
    flat = labels_t[keep] * num_classes + pred_l[keep]
    return torch.bincount(flat, minlength=num_classes * num_classes).reshape(num_classes, num_classes)


def scores_from_confusion(confmat: torch.Tensor, ignore_labels: Sequence[int] = (3,)) -> dict[str, float]:
    """``seg_acc``, ``seg_miou`` and ``seg_iou_<class>`` (evaluated classes) from a confusion matrix."""
    conf = confmat.double()
    num_classes = conf.shape[0]
    total = float(conf.sum())
    out = {"seg_acc": float(conf.diagonal().sum()) / total if total > 0 else math.nan}
    ious = []
    for c in range(num_classes):
        if c in ignore_labels:
            continue
        tp = float(conf[c, c])
        union = float(conf[c, :].sum() + conf[:, c].sum()) - tp
        iou = tp / union if union > 0 else math.nan
        name = CLASS_NAMES[c] if c < len(CLASS_NAMES) else str(c)
        out[f"seg_iou_{name}"] = iou
        if union > 0:
            ious.append(iou)
    out["seg_miou"] = sum(ious) / len(ious) if ious else math.nan
    return out


def segmentation_accuracy(
    pred: Any, labels: Any, num_classes: int = 4, ignore_labels: Sequence[int] = (3,), mask: Any = None
) -> float:
    """Fraction of the evaluated points classified correctly (nan when none is evaluated)."""
    return scores_from_confusion(
        confusion_matrix(pred, labels, num_classes, ignore_labels, mask), ignore_labels
    )["seg_acc"]


def segmentation_miou(
    pred: Any, labels: Any, num_classes: int = 4, ignore_labels: Sequence[int] = (3,), mask: Any = None
) -> float:
    """Mean IoU over the evaluated classes with a non-empty union (nan when none)."""
    return scores_from_confusion(
        confusion_matrix(pred, labels, num_classes, ignore_labels, mask), ignore_labels
    )["seg_miou"]
