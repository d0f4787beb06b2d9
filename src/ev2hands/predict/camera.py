"""The recording's camera and how its events are mapped onto the camera the network was trained on.

Rule (see ``docs/tracking.md``): an event at recording pixel ``(i, j)`` is taken at its pixel centre
``(i + 0.5, j + 0.5)``, turned into a viewing ray with the recording's intrinsics ``K_r`` and projected with
the training intrinsics ``K_t``: ``u_t = K_t · K_r⁻¹ · (u_r, v_r, 1)``; the training pixel is
``floor(u_t)``. The ray, hence the 3D geometry, is unchanged, so predicted 3D joints are in the
**recording's** camera frame and ``joints_2d`` are projected with ``K_r`` (recording pixels). Events whose
ray falls outside the training sensor are dropped (counted); a smaller or lower-resolution recording leaves
part of the training sensor empty; several recording pixels can land on one training pixel (their events
are counted together, as the event cloud does for one pixel). Lens distortion is not modelled here
(undistort first, e.g. ``read_ev2hands_r(undistort=True)``).

Unknown recording intrinsics: the recording is assumed to have the training camera's **vertical field of
view** with a centred principal point (``f_r = f_t · H_r / H_t``, ``c_r = (W_r/2, H_r/2)``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CameraMapping", "CameraSpec", "camera_from_config"]


@dataclass(frozen=True)
class CameraSpec:
    """Sensor size (pixels) and pinhole intrinsics ``K (3,3)`` (pixel centres at ``i + 0.5``)."""

    width: int
    height: int
    K: np.ndarray

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or int(value) <= 0:
                raise ValueError(f"camera: '{name}' must be a positive integer (pixels), got {value!r}")
            object.__setattr__(self, name, int(value))
        K = np.asarray(self.K, np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"camera: 'K' must be a finite 3x3 intrinsic matrix with fx, fy > 0, got {K!r}")
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
            raise ValueError(
                f"camera: 'K' must be upper triangular with last row (0, 0, 1), got {K.tolist()}"
            )
        object.__setattr__(self, "K", K)

    @classmethod
    def same_vfov(cls, training: CameraSpec, width: int, height: int) -> CameraSpec:
        """A ``width × height`` camera with ``training``'s vertical field of view, principal point centred."""
        scale = int(height) / training.height
        fx, fy = training.K[0, 0] * scale, training.K[1, 1] * scale
        return cls(width, height, np.array([[fx, 0, width / 2], [0, fy, height / 2], [0, 0, 1.0]]))

    def as_dict(self) -> dict[str, Any]:
        """``{"width", "height", "K"}`` with ``K`` as nested lists (JSON/YAML friendly)."""
        return {"width": self.width, "height": self.height, "K": self.K.tolist()}

    def project(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points ``(..., 3)`` metres → pixels ``(..., 2)``; NaN where ``z <= 0``."""
        pts = np.asarray(points, np.float64)
        z = pts[..., 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pts[..., :2] / np.where(z > 0, z, np.nan)
        K = self.K
        u = K[0, 0] * uv[..., 0] + K[0, 1] * uv[..., 1] + K[0, 2]
        v = K[1, 1] * uv[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)


def camera_from_config(
    cfg: Mapping[str, Any] | CameraSpec | None,
    training: CameraSpec,
    file_size: tuple[int, int] | None = None,
    file_K: np.ndarray | None = None,
) -> CameraSpec:
    """The recording's camera: ``cfg`` (``width``, ``height``, optional ``K`` 3×3 or ``fx, fy, cx, cy``)
    overrides what the file says (``file_size = (width, height)``, ``file_K``); missing intrinsics follow
    the same-vertical-FoV rule of the module docstring; nothing at all → the training camera."""
    if isinstance(cfg, CameraSpec):
        return cfg
    cfg = dict(cfg or {})
    unknown = set(cfg) - {"name", "width", "height", "K", "fx", "fy", "cx", "cy"}
    if unknown:
        raise ValueError(
            f"camera: unknown key(s) {sorted(unknown)}; expected width, height, K or fx/fy/cx/cy"
        )
    width = cfg.get("width") or (file_size[0] if file_size else None)
    height = cfg.get("height") or (file_size[1] if file_size else None)
    if width is None or height is None:
        width, height = training.width, training.height
    K = cfg.get("K")
    if K is None and all(cfg.get(k) is not None for k in ("fx", "fy", "cx", "cy")):
        K = [[cfg["fx"], 0, cfg["cx"]], [0, cfg["fy"], cfg["cy"]], [0, 0, 1]]
    if K is None and file_K is not None and (cfg.get("width") is None or file_size == (width, height)):
        K = file_K
    if K is None:
        if (int(width), int(height)) == (training.width, training.height):
            return CameraSpec(int(width), int(height), training.K)
        return CameraSpec.same_vfov(training, int(width), int(height))
    return CameraSpec(int(width), int(height), np.asarray(K, np.float64))


class CameraMapping:
    """Vectorised recording-pixel → training-pixel lookup (the rule of the module docstring).

    ``map(x, y)`` returns ``(x_t, y_t, keep)``: uint16 training coordinates of the kept events and the
    boolean mask ``keep (N,)`` of events whose ray lands on the training sensor. ``identity`` is True when
    both cameras are equal (events pass unchanged).
    """

    def __init__(self, recording: CameraSpec, training: CameraSpec) -> None:
        self.recording, self.training = recording, training
        self.identity = (
            recording.width == training.width
            and recording.height == training.height
            and np.allclose(recording.K, training.K)
        )
        self.num_dropped = 0
        if self.identity:
            self._lut = None
            return
        M = training.K @ np.linalg.inv(recording.K)
        u = np.arange(recording.width) + 0.5
        v = np.arange(recording.height) + 0.5
        uu, vv = np.meshgrid(u, v)  # (H_r, W_r)
        ut = M[0, 0] * uu + M[0, 1] * vv + M[0, 2]
        vt = M[1, 1] * vv + M[1, 2]
        xi, yi = np.floor(ut), np.floor(vt)
        inside = (xi >= 0) & (xi < training.width) & (yi >= 0) & (yi < training.height)
        lut = np.where(inside, yi * training.width + xi, -1).astype(np.int64)
        self._lut = lut.reshape(-1)
        self.coverage = float(inside.mean())  # share of recording pixels that land on the training sensor

    def map(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Map event coordinates; ``keep`` is None when nothing is dropped (identity mapping)."""
        if self._lut is None:
            return x, y, None
        if len(x) and (int(x.max()) >= self.recording.width or int(y.max()) >= self.recording.height):
            raise ValueError(
                f"events at x up to {int(x.max())}, y up to {int(y.max())} do not fit the recording camera "
                f"{self.recording.width}x{self.recording.height} (set camera.width/height)"
            )
        idx = self._lut[y.astype(np.int64) * self.recording.width + x.astype(np.int64)]
        keep = idx >= 0
        idx = idx[keep]
        self.num_dropped += int(len(keep) - len(idx))
        w = self.training.width
        return (idx % w).astype(np.uint16), (idx // w).astype(np.uint16), keep
