"""Evaluation metrics: PCK / AUC (R, RR, absolute), MPJPE, MRRPE, Coll%, segmentation, per action.

Plain functions take numpy arrays or torch tensors; :class:`HandPoseMetrics` and
:class:`SegmentationMetrics` are ``torchmetrics.Metric`` accumulators for the trainer. See
docs/losses_metrics.md.
"""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "MODES": "pose",
    "auc_from_curve": "pose",
    "joint_errors_mm": "pose",
    "mpjpe_mm": "pose",
    "mrrpe_mm": "pose",
    "pck_auc": "pose",
    "pck_curve": "pose",
    "per_action_metrics": "pose",
    "pose_metrics": "pose",
    "coll_pct": "collisions",
    "collision_frame_stats": "collisions",
    "hand_faces": "collisions",
    "confusion_matrix": "segmentation",
    "scores_from_confusion": "segmentation",
    "segmentation_accuracy": "segmentation",
    "segmentation_miou": "segmentation",
    "HandPoseMetrics": "modules",
    "SegmentationMetrics": "modules",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
