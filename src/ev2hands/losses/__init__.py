"""The Ev2Hands loss set (paper Sec. 3.4): named, weighted terms for synthetic and real-data training.

See docs/losses_metrics.md for every term's formula, units, default weight and mask.
"""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "LossSet": "lossset",
    "LossOutput": "lossset",
    "TERM_NAMES": "lossset",
    "SYNTHETIC_WEIGHTS": "lossset",
    "REAL_WEIGHTS": "lossset",
    "LossTerm": "terms",
    "JointsLoss": "terms",
    "Joints2DLoss": "terms",
    "ManoParamLoss": "terms",
    "ManoOrientLoss": "terms",
    "SegmentationLoss": "terms",
    "InterhandShapeLoss": "terms",
    "InterhandJointsLoss": "terms",
    "InterhandTranslLoss": "terms",
    "IntersectionLoss": "terms",
    "ManoRegularizer": "terms",
    "PresenceLoss": "terms",
    "project_points": "terms",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
