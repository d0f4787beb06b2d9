"""Geometric training augmentation of an event window: a camera rotation and a horizontal mirror.

A rotation of a pinhole camera about its centre maps every ray by a rotation ``R``, so every pixel maps
exactly by the homography ``H = K A K⁻¹`` (``A = R``, or ``A = F R`` with the mirror
``F = diag(−1, 1, 1)``, which for a zero-skew ``K`` is ``u → 2 c_x − u``). Pixel convention as in
:mod:`ev2hands.synth.render.camera`: pixel ``(i, j)`` covers ``[i, i+1) × [j, j+1)``; an event at pixel
``(x, y)`` is taken at its centre ``(x + ½, y + ½)``, mapped by ``H`` and stored at the pixel that contains
the image (``floor``), as the ``uint16`` stream requires. That rounding moves an event by at most half a pixel
along each axis; a rotation by a non-multiple of 90° maps the integer grid onto itself unevenly, so some
target pixels receive the events of two source pixels and some none (docs/data.md, "Geometric
augmentation"). Events whose image leaves the sensor are dropped; times, polarities and labels stay with
their events, except that a mirror swaps the hand labels 1 (left) ↔ 2 (right).

The targets (joints, MANO parameters) move with the same :class:`GeometricTransform`; the datasets in
``ev2hands.data`` apply both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stream import EventStream

__all__ = ["GeometricAugmentation", "GeometricTransform", "camera_rotation", "warp_events"]

_MIRROR = np.diag([-1.0, 1.0, 1.0])
#: Event labels swapped by a mirror (0 background, 1 left, 2 right, 3 no class).
_MIRROR_LABELS = np.array([0, 2, 1, *range(3, 256)], dtype=np.uint8)


def camera_rotation(roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """``R = R_z(roll) · R_x(pitch) · R_y(yaw)`` ``(3, 3)``: a point's camera-frame coordinates after the
    camera turns (roll about the optical axis z, pitch about x, yaw about y; degrees)."""
    ca, sa = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    cb, sb = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    cc, sc = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    ry = np.array([[cc, 0.0, sc], [0.0, 1.0, 0.0], [-sc, 0.0, cc]])
    return rz @ rx @ ry


@dataclass(frozen=True, eq=False)
class GeometricTransform:
    """One drawn augmentation: camera-frame points map by ``X' = A X`` with ``A = F^mirror · rotation``.

    Attributes:
        rotation: ``(3, 3)`` proper rotation, applied first.
        mirror: then reflect ``x → −x`` (which also swaps the left and the right hand).
    """

    rotation: np.ndarray
    mirror: bool = False

    def __post_init__(self) -> None:
        rotation = np.asarray(self.rotation, dtype=np.float64)
        if rotation.shape != (3, 3) or np.abs(rotation @ rotation.T - np.eye(3)).max() > 1e-9:
            raise ValueError(f"rotation must be an orthonormal (3, 3) matrix, got {rotation.tolist()}")
        if np.linalg.det(rotation) < 0:
            raise ValueError("rotation must be a proper rotation (det +1); use mirror=True for a reflection")
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "mirror", bool(self.mirror))

    @classmethod
    def identity(cls) -> GeometricTransform:
        return cls(np.eye(3), False)

    @property
    def matrix(self) -> np.ndarray:
        """``A`` ``(3, 3)``: the whole map of camera-frame points (orthogonal; det −1 with the mirror)."""
        return _MIRROR @ self.rotation if self.mirror else self.rotation

    @property
    def is_identity(self) -> bool:
        return not self.mirror and bool(np.array_equal(self.rotation, np.eye(3)))

    def inverse(self) -> GeometricTransform:
        """The transform undoing this one (``A⁻¹ = Aᵀ``)."""
        if self.mirror:
            return GeometricTransform(_MIRROR @ self.rotation.T @ _MIRROR, True)
        return GeometricTransform(self.rotation.T, False)

    def homography(self, K: np.ndarray) -> np.ndarray:
        """``K A K⁻¹`` ``(3, 3)``: the exact map of continuous pixel coordinates for intrinsics ``K``."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        return K @ self.matrix @ np.linalg.inv(K)


def warp_events(events: EventStream, K: np.ndarray, transform: GeometricTransform) -> EventStream:
    """The window's events as seen by the transformed camera (a new stream, still time-sorted).

    Each event's pixel centre maps by :meth:`GeometricTransform.homography`; it lands in the pixel that
    contains its image, and is dropped if that is off the sensor (or behind the camera). A mirror swaps the
    hand labels 1 ↔ 2.
    """
    if transform.is_identity:
        return events[np.arange(len(events))]
    H = transform.homography(K)
    n = len(events)
    image = np.empty((3, n))
    image[0] = events.x
    image[1] = events.y
    image[:2] += 0.5  # pixel centres
    image[2] = 1.0
    image = H @ image  # (3, N) homogeneous
    front = image[2] > 0
    image[:2] *= np.divide(1.0, image[2], out=np.zeros(n), where=front)
    np.floor(image[:2], out=image[:2])
    x, y = image[0], image[1]
    keep = front & (x >= 0) & (x < events.width) & (y >= 0) & (y < events.height)
    label = events.label
    if label is not None:
        label = label[keep]
        if transform.mirror:
            label = _MIRROR_LABELS[label]
    return EventStream(
        x=x[keep].astype(np.uint16),
        y=y[keep].astype(np.uint16),
        t=events.t[keep],
        p=events.p[keep],
        width=events.width,
        height=events.height,
        label=label,
    )


@dataclass(frozen=True)
class GeometricAugmentation:
    """Random camera rotations and mirrors; all off (0) by default.

    Attributes:
        rotate_deg: camera roll about the optical axis, uniform in ``±rotate_deg`` degrees.
        tilt_deg: camera pitch and yaw, each uniform in ``±tilt_deg`` degrees.
        mirror_prob: probability of the horizontal mirror.
    """

    rotate_deg: float = 0.0
    tilt_deg: float = 0.0
    mirror_prob: float = 0.0

    def __post_init__(self) -> None:
        for name, high in (("rotate_deg", 180.0), ("tilt_deg", 45.0)):
            value = float(getattr(self, name))
            if not 0.0 <= value <= high:
                raise ValueError(f"{name} must lie in [0, {high:g}] degrees, got {getattr(self, name)}")
            object.__setattr__(self, name, value)
        if not 0.0 <= float(self.mirror_prob) <= 1.0:
            raise ValueError(f"mirror_prob must be a probability in [0, 1], got {self.mirror_prob}")
        object.__setattr__(self, "mirror_prob", float(self.mirror_prob))

    @property
    def enabled(self) -> bool:
        return self.rotate_deg > 0 or self.tilt_deg > 0 or self.mirror_prob > 0

    def sample(self, rng: np.random.Generator) -> GeometricTransform:
        """Draw one transform (always four uniform draws from ``rng``, whichever options are on)."""
        u = rng.random(4)
        roll = (2.0 * u[0] - 1.0) * self.rotate_deg
        pitch = (2.0 * u[1] - 1.0) * self.tilt_deg
        yaw = (2.0 * u[2] - 1.0) * self.tilt_deg
        return GeometricTransform(camera_rotation(roll, pitch, yaw), bool(u[3] < self.mirror_prob))
