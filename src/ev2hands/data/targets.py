"""Training targets of a window: hand parameters, 3D/2D joints and presence masks.

Conventions: metres, camera frame (x right, y down, z forward), pixels for 2D, hands ordered [left, right].
A missing hand has all its arrays set to zero and ``present=False``; it never aliases the other hand.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "IGNORE_INDEX",
    "MANO_KEYS",
    "hands_present",
    "nearest_frame",
    "project_joints",
    "zero_missing_hands",
]

#: Per-point label used where no segmentation label exists (``torch.nn.CrossEntropyLoss`` default).
IGNORE_INDEX = -100

#: Per-hand MANO parameter keys of an item, each shaped ``(2, D)``.
MANO_KEYS = ("global_orient", "hand_pose", "betas", "transl")


def project_joints(joints: np.ndarray, K: np.ndarray, present: np.ndarray | None = None) -> np.ndarray:
    """Pinhole projection ``u = K · J / z`` of camera-frame joints.

    Args:
        joints: ``(..., J, 3)`` metres, camera frame.
        K: ``(3, 3)`` intrinsics in pixels.
        present: optional boolean mask broadcastable to ``joints.shape[:-2]``; absent hands project to 0.

    Returns:
        ``(..., J, 2)`` float32 pixel coordinates; points with ``z <= 0`` (or of absent hands) are 0.
    """
    joints = np.asarray(joints, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    if joints.shape[-1] != 3:
        raise ValueError(f"joints must end with a 3-vector axis, got shape {joints.shape}")
    homogeneous = joints @ K.T
    z = homogeneous[..., 2:3]
    valid = z > 0
    if present is not None:
        valid = valid & np.asarray(present, dtype=bool)[..., None, None]
    uv = np.divide(homogeneous[..., :2], z, out=np.zeros((*joints.shape[:-1], 2)), where=valid)
    return uv.astype(np.float32)


def hands_present(joints: np.ndarray) -> np.ndarray:
    """Presence ``(..., 2)`` bool of each hand in joints ``(..., 2, 21, 3)``: all finite and not all zero."""
    joints = np.asarray(joints)
    finite = np.isfinite(joints).all(axis=(-1, -2))
    nonzero = np.abs(np.nan_to_num(joints)).sum(axis=(-1, -2)) > 0
    return finite & nonzero


def zero_missing_hands(arrays: dict[str, np.ndarray], present: np.ndarray) -> dict[str, np.ndarray]:
    """Copies of per-hand arrays ``(2, ...)`` with the rows of absent hands (``present (2,)`` False) zeroed.

    Non-finite values of absent hands are zeroed too; each array is copied, so no two keys share memory.
    """
    present = np.asarray(present, dtype=bool)
    out: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        value = np.array(value, dtype=np.float32, copy=True)
        if value.shape[0] != 2:
            raise ValueError(f"'{key}' must have a leading hand axis of size 2, got shape {value.shape}")
        value[~present] = 0.0
        out[key] = value
    return out


def nearest_frame(frame_t_us: np.ndarray, query_t_us: np.ndarray) -> np.ndarray:
    """Index of the frame whose time is nearest to each query time (ties → the earlier frame).

    Args:
        frame_t_us: ``(F,)`` frame times, non-decreasing (µs).
        query_t_us: ``(W,)`` query times (µs).

    Returns:
        ``(W,)`` int64 indices into ``frame_t_us``.
    """
    frame_t = np.asarray(frame_t_us, dtype=np.float64)
    query = np.asarray(query_t_us, dtype=np.float64)
    if frame_t.ndim != 1 or not len(frame_t):
        raise ValueError("frame_t_us must be a non-empty 1-D array")
    if np.any(np.diff(frame_t) < 0):
        raise ValueError("frame_t_us must be non-decreasing")
    right = np.clip(np.searchsorted(frame_t, query, side="left"), 0, len(frame_t) - 1)
    left = np.clip(right - 1, 0, len(frame_t) - 1)
    pick_left = np.abs(query - frame_t[left]) <= np.abs(frame_t[right] - query)
    return np.where(pick_left, left, right).astype(np.int64)
