"""Brown–Conrady (OpenCV) lens distortion: forward model, iterative inverse, and event undistortion.

Distortion coefficients follow OpenCV's order ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]])``
(4, 5, 8 or 12 values). For normalised coordinates ``(x, y)``, ``r² = x² + y²``:

    radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
    x_d = x·radial + 2 p1 x y + p2 (r² + 2x²) + s1 r² + s2 r⁴
    y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y + s3 r² + s4 r⁴

The inverse is the fixed-point iteration ``x ← (x_d − Δx(x)) / radial(x)`` started at ``x = x_d`` (as in
``cv2.undistortPoints``), run for a fixed number of iterations, vectorised over all points.
"""

from __future__ import annotations

import numpy as np

from ..stream import EventStream

__all__ = ["distort_points", "undistort_events", "undistort_map", "undistort_points"]


def _coefficients(dist: np.ndarray | list[float]) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    if len(d) not in (4, 5, 8, 12):
        raise ValueError(f"dist must have 4, 5, 8 or 12 coefficients (OpenCV order), got {len(d)}")
    out = np.zeros(12)
    out[: len(d)] = d
    return out


def _check_k(camera_matrix: np.ndarray) -> np.ndarray:
    K = np.asarray(camera_matrix, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"camera_matrix must be a 3x3 intrinsic matrix with fx, fy > 0, got {K.tolist()}")
    return K


def _distort_normalised(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
    return xd, yd


def distort_points(
    points: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray | list[float]
) -> np.ndarray:
    """Ideal pixel coordinates (N, 2) → distorted pixel coordinates (N, 2) (forward OpenCV model)."""
    K = _check_k(camera_matrix)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x = (pts[:, 0] - K[0, 2] - K[0, 1] * (pts[:, 1] - K[1, 2]) / K[1, 1]) / K[0, 0]
    y = (pts[:, 1] - K[1, 2]) / K[1, 1]
    xd, yd = _distort_normalised(x, y, _coefficients(dist))
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def undistort_points(
    points: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray | list[float], iterations: int = 20
) -> np.ndarray:
    """Distorted pixel coordinates (N, 2) → undistorted pixel coordinates (N, 2), re-projected with the
    same ``camera_matrix`` (``cv2.undistortPoints(..., P=K)`` semantics)."""
    K = _check_k(camera_matrix)
    d = _coefficients(dist)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    yd = (pts[:, 1] - K[1, 2]) / K[1, 1]
    xd = (pts[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        inv_radial = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
        x = (xd - dx) * inv_radial
        y = (yd - dy) * inv_radial
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=1)


def undistort_map(
    width: int, height: int, camera_matrix: np.ndarray, dist: np.ndarray | list[float]
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel lookup: undistorted, rounded ``(x, y)`` of every sensor pixel, as (H, W) int64 arrays;
    ``-1`` where the pixel maps outside the sensor."""
    ys, xs = np.mgrid[0:height, 0:width]
    und = undistort_points(np.stack([xs.ravel(), ys.ravel()], axis=1), camera_matrix, dist)
    ux = np.rint(und[:, 0]).astype(np.int64)
    uy = np.rint(und[:, 1]).astype(np.int64)
    inside = (ux >= 0) & (ux < width) & (uy >= 0) & (uy < height) & np.isfinite(und).all(axis=1)
    ux[~inside] = -1
    uy[~inside] = -1
    return ux.reshape(height, width), uy.reshape(height, width)


def undistort_events(
    stream: EventStream, camera_matrix: np.ndarray, dist: np.ndarray | list[float]
) -> tuple[EventStream, np.ndarray]:
    """Undistort event coordinates (rounded to the nearest pixel) and drop events that land outside the
    sensor. Returns ``(stream, kept)`` with ``kept`` the boolean mask over the input events."""
    ux, uy = undistort_map(stream.width, stream.height, camera_matrix, dist)
    new_x = ux[stream.y, stream.x]
    new_y = uy[stream.y, stream.x]
    kept = new_x >= 0
    return (
        EventStream(
            x=new_x[kept].astype(np.uint16),
            y=new_y[kept].astype(np.uint16),
            t=stream.t[kept],
            p=stream.p[kept],
            width=stream.width,
            height=stream.height,
            label=None if stream.label is None else stream.label[kept],
        ),
        kept,
    )
