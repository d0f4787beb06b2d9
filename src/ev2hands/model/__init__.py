"""ev2hands.model: the Ev2Hands network, the LNES baseline and their PointNet++ ops (docs/model.md)."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "Ev2HandsNet": "ev2hands_net",
    "FeatureWiseAttention": "ev2hands_net",
    "LNESNet": "lnes_net",
    "build_network": "build",
    "NETWORKS": "build",
    "HandRegressionNet": "hand_head",
    "rot6d_to_matrix": "hand_head",
    "matrix_to_rot6d": "hand_head",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
