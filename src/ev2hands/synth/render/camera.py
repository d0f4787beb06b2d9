"""Pinhole camera model (OpenCV frame: x right, y down, z forward; metres and pixels).

Pixel convention (used by :func:`ev2hands.synth.render.raster.rasterize` too): continuous image coordinates
``(u, v)`` put the *corner* of the image at ``(0, 0)``; pixel ``(col i, row j)`` covers
``[i, i+1) × [j, j+1)`` and its centre is ``(i + 0.5, j + 0.5)``. The principal point of a centred sensor
is therefore ``(width / 2, height / 2)`` (DAVIS346: ``(173, 130)``), as in OpenGL/pyrender, and the pixel
that contains a projected point is ``floor(u), floor(v)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PinholeCamera"]


@dataclass(frozen=True)
class PinholeCamera:
    """Ideal pinhole camera without distortion.

    Attributes:
        width, height: sensor size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (continuous coordinates, pixel centres at ``i + 0.5``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or int(value) <= 0:
                raise ValueError(f"PinholeCamera: '{name}' must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy", "cx", "cy"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"PinholeCamera: '{name}' must be finite, got {value!r}")
            if name in ("fx", "fy") and value <= 0:
                raise ValueError(f"PinholeCamera: '{name}' must be > 0 pixels, got {value!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_vfov(cls, width: int, height: int, vfov_deg: float) -> PinholeCamera:
        """Square-pixel camera with vertical field of view ``vfov_deg`` and a centred principal point."""
        vfov_deg = float(vfov_deg)
        if not 0.0 < vfov_deg < 180.0:
            raise ValueError(f"from_vfov: 'vfov_deg' must lie in (0, 180) degrees, got {vfov_deg}")
        if isinstance(height, bool) or int(height) != height or int(height) <= 0:
            raise ValueError(f"from_vfov: 'height' must be a positive integer, got {height!r}")
        focal = 0.5 * int(height) / math.tan(math.radians(vfov_deg) / 2.0)
        return cls(width, height, focal, focal, 0.5 * width, 0.5 * int(height))

    @classmethod
    def davis346(cls) -> PinholeCamera:
        """DAVIS346 as in Ev2Hands-S: 346×260 px, vertical FoV 30° (f ≈ 485.17 px, c = (173, 130))."""
        return cls.from_vfov(346, 260, 30.0)

    @classmethod
    def davis240(cls) -> PinholeCamera:
        """DAVIS240: 240×180 px with the same 30° vertical FoV (f ≈ 335.89 px, c = (120, 90))."""
        return cls.from_vfov(240, 180, 30.0)

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix ``(3, 3)`` float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    def project(
        self, points: np.ndarray, return_depth: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points ``(N, 3)`` metres to pixels ``(N, 2)`` (u right, v down).

        Points with ``z <= 0`` (at or behind the camera) project to NaN. With ``return_depth`` also returns
        the depth ``z`` ``(N,)`` in metres.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"project: 'points' must have shape (N, 3), got {pts.shape}")
        z = pts[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = np.where(z > 0, 1.0 / np.where(z > 0, z, 1.0), np.nan)
        uv = np.empty((len(pts), 2), dtype=np.float64)
        uv[:, 0] = self.fx * pts[:, 0] * inv_z + self.cx
        uv[:, 1] = self.fy * pts[:, 1] * inv_z + self.cy
        if return_depth:
            return uv, z.copy()
        return uv

    def pixel_rays(self) -> np.ndarray:
        """Ray directions ``(H, W, 3)`` through the pixel centres, scaled so that ``z = 1``."""
        u = (np.arange(self.width) + 0.5 - self.cx) / self.fx
        v = (np.arange(self.height) + 0.5 - self.cy) / self.fy
        rays = np.ones((self.height, self.width, 3))
        rays[:, :, 0] = u[None, :]
        rays[:, :, 1] = v[:, None]
        return rays

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask ``(N,)``: which pixel coordinates ``(N, 2)`` fall inside the sensor."""
        uv = np.asarray(uv, dtype=np.float64)
        return (uv[:, 0] >= 0) & (uv[:, 0] < self.width) & (uv[:, 1] >= 0) & (uv[:, 1] < self.height)
