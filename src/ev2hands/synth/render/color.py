"""Colour-DAVIS intensity model: sRGB gamma undo, RGGB Bayer mosaic, log intensity.

Follows the Ev2Hands ColorESIM recipe: ``linear = rgb ** 2.2`` on [0, 1], an RGGB mosaic (R at (even row,
even col), G at (even, odd) and (odd, even), B at (odd, odd)), then ``L = log(I + 1e-4)``.
All functions accept a leading batch: images are ``(..., H, W, 3)``, mosaics ``(..., H, W)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_LOG_EPS",
    "bayer_channel_index",
    "bayer_mosaic_rggb",
    "log_intensity",
    "rgb_to_log_bayer",
    "srgb_to_linear",
]

DEFAULT_GAMMA = 2.2
DEFAULT_LOG_EPS = 1e-4


def srgb_to_linear(rgb: np.ndarray, gamma: float = DEFAULT_GAMMA) -> np.ndarray:
    """Undo the display gamma: ``clip(rgb, 0, 1) ** gamma`` (float32 stays float32, else float64).

    ``uint8`` input is scaled by 1/255 first.
    """
    arr = np.asarray(rgb)
    if arr.dtype == np.uint8:
        arr = arr.astype(np.float32) / np.float32(255.0)
    elif not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"srgb_to_linear: 'rgb' must be float in [0, 1] or uint8, got dtype {arr.dtype}")
    if not gamma > 0:
        raise ValueError(f"srgb_to_linear: 'gamma' must be > 0, got {gamma}")
    return np.power(np.clip(arr, 0.0, 1.0), arr.dtype.type(gamma))


def bayer_channel_index(height: int, width: int) -> np.ndarray:
    """``(H, W)`` int8 colour channel seen by each pixel of an RGGB sensor (0 R, 1 G, 2 B)."""
    rows = np.arange(height)[:, None] % 2
    cols = np.arange(width)[None, :] % 2
    return (rows + cols).astype(np.int8)


def bayer_mosaic_rggb(linear_rgb: np.ndarray) -> np.ndarray:
    """Sample a linear RGB image ``(..., H, W, 3)`` through an RGGB colour filter array → ``(..., H, W)``."""
    img = np.asarray(linear_rgb)
    if img.ndim < 3 or img.shape[-1] != 3:
        raise ValueError(f"bayer_mosaic_rggb: 'linear_rgb' must have shape (..., H, W, 3), got {img.shape}")
    out = np.empty(img.shape[:-1], dtype=img.dtype)
    out[..., 0::2, 0::2] = img[..., 0::2, 0::2, 0]
    out[..., 0::2, 1::2] = img[..., 0::2, 1::2, 1]
    out[..., 1::2, 0::2] = img[..., 1::2, 0::2, 1]
    out[..., 1::2, 1::2] = img[..., 1::2, 1::2, 2]
    return out


def log_intensity(linear: np.ndarray, eps: float = DEFAULT_LOG_EPS) -> np.ndarray:
    """``log(I + eps)`` of a linear intensity image (negative values are clipped to 0 first)."""
    arr = np.asarray(linear)
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    if not eps > 0:
        raise ValueError(f"log_intensity: 'eps' must be > 0, got {eps}")
    return np.log(np.maximum(arr, 0) + arr.dtype.type(eps))


def rgb_to_log_bayer(
    rgb: np.ndarray, gamma: float = DEFAULT_GAMMA, eps: float = DEFAULT_LOG_EPS
) -> np.ndarray:
    """sRGB image ``(..., H, W, 3)`` → log intensity of the RGGB mosaic ``(..., H, W)`` (the ESIM input)."""
    return log_intensity(bayer_mosaic_rggb(srgb_to_linear(rgb, gamma)), eps)
