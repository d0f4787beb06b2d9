"""``torchmetrics.Metric`` accumulators for the trainer: ``HandPoseMetrics``, ``SegmentationMetrics``.

Both work under DDP: joints are ``cat`` list states (gathered across ranks), collision and segmentation
statistics are ``sum`` tensor states. ``compute()`` returns a dict of float64 scalar tensors with fixed names
and equals the plain functions of :mod:`ev2hands.metrics` on the concatenated data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from .collisions import collision_frame_stats
from .pose import NORMALIZATIONS, per_action_metrics, pose_metrics
from .segmentation import confusion_matrix, scores_from_confusion

__all__ = ["HandPoseMetrics", "SegmentationMetrics"]


def _scalar(value: float) -> torch.Tensor:
    return torch.tensor(value, dtype=torch.float64)


class HandPoseMetrics(Metric):
    """Accumulates predicted / ground-truth joints (and optionally meshes) over batches.

    ``compute()`` keys: ``r_auc``, ``rr_auc``, ``abs_auc`` (0–``max_mm``), ``r_auc_50``, ``rr_auc_50``,
    ``abs_auc_50`` (0–50 mm), ``mpjpe_mm`` (root-relative), ``mrrpe_mm``, ``frames``; with vertices given
    to ``update``: ``coll_pct`` (pairs), ``coll_triangles_pct``, ``coll_frames`` (close frames); with
    ``presence_logit``: ``presence_acc``; with ``actions``: ``<metric>/<action>`` for r_auc, rr_auc,
    mpjpe_mm and frames. Values are nan when nothing could be evaluated.

    Args:
        max_mm: last PCK threshold (mm) of the main curves.
        normalize: AUC normalisation, ``"official"`` (trapezoid / number of thresholds) or ``"unit"``.
        actions: names of the actions, to report per-action values (``update(..., action=[...])``).
        max_hand_distance_m: the "hands close" distance of Coll% (metres).
        hand_model_path: hand model whose faces Coll% uses (``None``: ``load_hand_model``'s default).
    """

    full_state_update = False
    higher_is_better = True

    def __init__(
        self,
        max_mm: int = 100,
        normalize: str = "official",
        actions: Sequence[str] | None = None,
        max_hand_distance_m: float = 0.05,
        hand_model_path: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if normalize not in NORMALIZATIONS:
            raise ValueError(f"normalize: expected one of {list(NORMALIZATIONS)}, got {normalize!r}")
        self.max_mm = int(max_mm)
        self.normalize = normalize
        self.actions = None if actions is None else [str(a) for a in actions]
        self.max_hand_distance_m = float(max_hand_distance_m)
        self.hand_model_path = hand_model_path
        self.add_state("pred", default=[], dist_reduce_fx="cat")
        self.add_state("gt", default=[], dist_reduce_fx="cat")
        self.add_state("present", default=[], dist_reduce_fx="cat")
        self.add_state("action_index", default=[], dist_reduce_fx="cat")
        for name in ("coll_pairs_sum", "coll_triangles_sum", "coll_close", "coll_evaluated"):
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("presence_correct", "presence_total"):
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(
        self,
        pred_joints: torch.Tensor,
        gt_joints: torch.Tensor,
        present: torch.Tensor | None = None,
        pred_vertices: torch.Tensor | None = None,
        presence_logit: torch.Tensor | None = None,
        action: Sequence[str] | None = None,
    ) -> None:
        """Add a batch: joints ``(B, 2, 21, 3)`` metres, ``present (B, 2)`` bool (default all), optional
        predicted meshes ``(B, 2, V, 3)`` (Coll%), presence logits ``(B, 2)`` and action names ``(B,)``."""
        pred = pred_joints.detach().to(self.device, torch.float64)
        gt = gt_joints.detach().to(self.device, torch.float64)
        if pred.ndim != 4 or pred.shape[1:] != (2, 21, 3) or gt.shape != pred.shape:
            raise ValueError(
                f"pred_joints/gt_joints: expected equal shapes (B, 2, 21, 3), got {tuple(pred.shape)} and "
                f"{tuple(gt.shape)}"
            )
        if present is None:
            mask = torch.ones(pred.shape[:2], dtype=torch.bool, device=self.device)
        else:
            mask = present.detach().to(self.device).bool()
            if mask.shape != pred.shape[:2]:
                raise ValueError(f"present: expected shape {tuple(pred.shape[:2])}, got {tuple(mask.shape)}")
        self.pred.append(pred)
        self.gt.append(gt)
        self.present.append(mask.to(torch.uint8))
        if self.actions is not None:
            if action is None or len(action) != pred.shape[0]:
                raise ValueError("action: HandPoseMetrics(actions=...) needs one action name per sample")
            unknown = sorted({str(a) for a in action} - set(self.actions))
            if unknown:
                raise ValueError(f"action: unknown action(s) {unknown}; expected one of {self.actions}")
            index = [self.actions.index(str(a)) for a in action]
            self.action_index.append(torch.tensor(index, dtype=torch.int64, device=self.device))
        if pred_vertices is not None:
            stats = collision_frame_stats(
                pred_vertices,
                mask,
                max_hand_distance_m=self.max_hand_distance_m,
                hand_model_path=self.hand_model_path,
            )
            close = torch.as_tensor(stats["close"])
            self.coll_pairs_sum += float(stats["pairs_percent"][stats["close"]].sum())
            self.coll_triangles_sum += float(stats["triangles_percent"][stats["close"]].sum())
            self.coll_close += float(close.sum())
            self.coll_evaluated += float(mask.all(dim=1).sum())
        if presence_logit is not None:
            logits = presence_logit.detach().to(self.device)
            if logits.shape != mask.shape:
                raise ValueError(
                    f"presence_logit: expected shape {tuple(mask.shape)}, got {tuple(logits.shape)}"
                )
            self.presence_correct += float(((logits > 0) == mask).sum())
            self.presence_total += float(mask.numel())

    def compute(self) -> dict[str, torch.Tensor]:
        """The metrics dict (see the class docstring)."""
        if not self.pred:
            pred = gt = torch.zeros(0, 2, 21, 3, dtype=torch.float64)
            present = torch.zeros(0, 2, dtype=torch.bool)
        else:
            pred, gt = dim_zero_cat(self.pred), dim_zero_cat(self.gt)
            present = dim_zero_cat(self.present).bool()
        values = pose_metrics(pred, gt, present, self.max_mm, self.normalize)
        values["frames"] = float(pred.shape[0])
        if float(self.coll_evaluated) > 0:
            close = float(self.coll_close)
            values["coll_pct"] = float(self.coll_pairs_sum) / close if close > 0 else math.nan
            values["coll_triangles_pct"] = float(self.coll_triangles_sum) / close if close > 0 else math.nan
            values["coll_frames"] = close
        if float(self.presence_total) > 0:
            values["presence_acc"] = float(self.presence_correct) / float(self.presence_total)
        if self.actions is not None and self.pred:
            index = dim_zero_cat(self.action_index).cpu().numpy()
            names = [self.actions[i] for i in index]
            groups = per_action_metrics(pred, gt, names, present, self.max_mm, self.normalize)
            for name in self.actions:
                if name in groups:
                    for key in ("r_auc", "rr_auc", "mpjpe_mm", "frames"):
                        values[f"{key}/{name}"] = groups[name][key]
        return {key: _scalar(value) for key, value in values.items()}


class SegmentationMetrics(Metric):
    """Per-point segmentation accuracy and mIoU from a ``sum``-reduced confusion matrix.

    ``compute()`` keys: ``seg_acc``, ``seg_miou``, ``seg_iou_<class>`` for the evaluated classes
    (background, left, right by default; label 3 "no class" and ``IGNORE_INDEX`` are not evaluated).
    """

    full_state_update = False
    higher_is_better = True

    def __init__(self, num_classes: int = 4, ignore_labels: Sequence[int] = (3,), **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.num_classes = int(num_classes)
        self.ignore_labels = tuple(int(c) for c in ignore_labels)
        self.add_state(
            "confmat",
            default=torch.zeros(self.num_classes, self.num_classes, dtype=torch.int64),
            dist_reduce_fx="sum",
        )

    def update(self, seg: torch.Tensor, labels: torch.Tensor, has_seg: torch.Tensor | None = None) -> None:
        """Add logits ``(B, N, C)`` (or predicted labels ``(B, N)``), labels ``(B, N)``, ``has_seg (B,)``."""
        conf = confusion_matrix(seg, labels, self.num_classes, self.ignore_labels, has_seg)
        self.confmat += conf.to(self.confmat.device)

    def compute(self) -> dict[str, torch.Tensor]:
        """``seg_acc``, ``seg_miou`` and per-class IoUs, float64 scalars (nan when nothing was evaluated)."""
        return {k: _scalar(v) for k, v in scores_from_confusion(self.confmat, self.ignore_labels).items()}
