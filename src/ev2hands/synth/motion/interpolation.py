"""Keyframe interpolation: per-joint quaternion slerp, cubic splines, and splitting frame runs at gaps."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

__all__ = ["CubicTrack", "SlerpTrack", "split_at_gaps"]


def split_at_gaps(values: np.ndarray, max_step: float) -> list[np.ndarray]:
    """Split sorted ``values (N,)`` into index runs whose consecutive differences are ``≤ max_step``."""
    values = np.asarray(values)
    if values.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(values) > max_step) + 1
    return np.split(np.arange(values.size), breaks)


def _segments(key_t: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index ``i`` (key_t[i] ≤ t ≤ key_t[i+1]) and fraction in [0, 1] for each ``t``."""
    index = np.clip(np.searchsorted(key_t, t, side="right") - 1, 0, len(key_t) - 2)
    span = key_t[index + 1] - key_t[index]
    fraction = np.clip((t - key_t[index]) / span, 0.0, 1.0)
    return index, fraction


class SlerpTrack:
    """Spherical linear interpolation of ``J`` rotations per keyframe (all joints at once).

    ``key_t (K,)`` strictly increasing (any unit), ``rotvecs (K, J, 3)`` axis-angle. ``__call__(t (T,))``
    returns axis-angles ``(T, J, 3)`` (principal branch, angle ≤ π). With one keyframe it is constant.
    """

    def __init__(self, key_t: np.ndarray, rotvecs: np.ndarray) -> None:
        self.key_t = np.asarray(key_t, dtype=np.float64)
        rotvecs = np.asarray(rotvecs, dtype=np.float64)
        if rotvecs.ndim != 3 or rotvecs.shape[0] != self.key_t.size or rotvecs.shape[2] != 3:
            raise ValueError(f"rotvecs: expected shape ({self.key_t.size}, J, 3), got {rotvecs.shape}")
        if self.key_t.size > 1 and np.any(np.diff(self.key_t) <= 0):
            raise ValueError("key_t: keyframe times must be strictly increasing")
        num_keys, num_joints = rotvecs.shape[:2]
        quats = Rotation.from_rotvec(rotvecs.reshape(-1, 3)).as_quat().reshape(num_keys, num_joints, 4)
        # Same hemisphere as the previous keyframe, so each segment takes the short arc.
        for k in range(1, num_keys):
            flip = np.sum(quats[k] * quats[k - 1], axis=-1) < 0
            quats[k, flip] *= -1
        self.quats = quats

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if self.key_t.size == 1:
            out = np.broadcast_to(self.quats[0], (t.size, *self.quats.shape[1:]))
        else:
            index, fraction = _segments(self.key_t, t)
            q0, q1 = self.quats[index], self.quats[index + 1]
            cos = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
            omega = np.arccos(cos)
            sin = np.sin(omega)
            w = fraction[:, None, None]
            near = sin < 1e-8
            safe = np.where(near, 1.0, sin)
            w0 = np.where(near, 1.0 - w, np.sin((1.0 - w) * omega) / safe)
            w1 = np.where(near, w, np.sin(w * omega) / safe)
            out = w0 * q0 + w1 * q1
            out /= np.linalg.norm(out, axis=-1, keepdims=True)
        shape = out.shape
        return Rotation.from_quat(out.reshape(-1, 4)).as_rotvec().reshape((*shape[:-1], 3))


class CubicTrack:
    """C2 cubic spline (not-a-knot) through keyframe values ``(K, D)``; linear for 2, constant for 1."""

    def __init__(self, key_t: np.ndarray, values: np.ndarray) -> None:
        self.key_t = np.asarray(key_t, dtype=np.float64)
        self.values = np.asarray(values, dtype=np.float64)
        if self.values.ndim != 2 or self.values.shape[0] != self.key_t.size:
            raise ValueError(f"values: expected shape ({self.key_t.size}, D), got {self.values.shape}")
        self._spline = CubicSpline(self.key_t, self.values, axis=0) if self.key_t.size >= 2 else None

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if self._spline is None:
            return np.broadcast_to(self.values[0], (t.size, self.values.shape[1])).copy()
        return self._spline(np.clip(t, self.key_t[0], self.key_t[-1]))
