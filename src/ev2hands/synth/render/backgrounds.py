"""Static background images (linear RGB, float32 (H,W,3) in [0,1]): procedural textures or photos.

Procedural kinds: ``noise`` (multi-octave smooth value noise), ``stripes`` (soft oriented stripes),
``gradient`` (linear two-colour ramp), ``blobs`` (soft random discs on a base colour). Photos are read with
Pillow from a folder (``.png``/``.jpg``/``.jpeg``/``.bmp``), resized to the camera resolution and linearised
with gamma 2.2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage

__all__ = ["PROCEDURAL_KINDS", "list_photos", "load_photo", "make_background", "procedural_background"]

PROCEDURAL_KINDS = ("noise", "stripes", "gradient", "blobs")
_PHOTO_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp"}


def _colours(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    return rng.uniform(lo, hi, size=(n, 3))


def _smooth_noise(height: int, width: int, rng: np.random.Generator, octaves: int = 4) -> np.ndarray:
    """(H,W) value noise in [0,1]: sum of bilinearly upsampled random grids at halving cell sizes."""
    out = np.zeros((height, width))
    amp, total = 1.0, 0.0
    cell = max(height, width) / 3.0
    for _ in range(octaves):
        gh, gw = int(np.ceil(height / cell)) + 2, int(np.ceil(width / cell)) + 2
        grid = rng.uniform(0.0, 1.0, size=(gh, gw))
        ys = np.arange(height) / cell
        xs = np.arange(width) / cell
        yy, xx = np.meshgrid(ys, xs, indexing="ij")
        out += amp * ndimage.map_coordinates(grid, [yy, xx], order=1, mode="nearest")
        total += amp
        amp *= 0.5
        cell = max(cell / 2.0, 2.0)
    return out / total


def procedural_background(kind: str, height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """A procedural texture of the given kind (see module docstring) as float32 (H,W,3) linear RGB."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    if kind == "noise":
        base, tint = _colours(rng, 2, 0.03, 0.45)
        n = _smooth_noise(height, width, rng)[..., None]
        img = base * (1 - n) + tint * n
    elif kind == "stripes":
        c0, c1 = _colours(rng, 2, 0.03, 0.5)
        theta = rng.uniform(0, np.pi)
        period = rng.uniform(12.0, 60.0)
        phase = rng.uniform(0, 2 * np.pi)
        s = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * np.cos(theta) + yy * np.sin(theta)) / period + phase)
        s = np.clip((s - 0.5) * rng.uniform(1.0, 4.0) + 0.5, 0, 1)[..., None]
        img = c0 * (1 - s) + c1 * s
    elif kind == "gradient":
        c0, c1 = _colours(rng, 2, 0.02, 0.5)
        theta = rng.uniform(0, 2 * np.pi)
        u = xx * np.cos(theta) + yy * np.sin(theta)
        u = ((u - u.min()) / max(np.ptp(u), 1e-9))[..., None]
        img = c0 * (1 - u) + c1 * u
    elif kind == "blobs":
        img = np.broadcast_to(_colours(rng, 1, 0.03, 0.35)[0], (height, width, 3)).copy()
        for _ in range(int(rng.integers(4, 12))):
            cy, cx = rng.uniform(0, height), rng.uniform(0, width)
            radius = rng.uniform(8, 0.35 * max(height, width))
            w = np.clip(1.0 - np.hypot(yy - cy, xx - cx) / radius, 0, 1)[..., None] ** 2
            img = img * (1 - w) + _colours(rng, 1, 0.03, 0.5)[0] * w
    else:
        raise ValueError(f"background kind must be one of {PROCEDURAL_KINDS}, got {kind!r}")
    return np.ascontiguousarray(img, dtype=np.float32)


def list_photos(photo_dir: str | Path) -> list[Path]:
    """Sorted image files in ``photo_dir``; ValueError if the folder is missing or holds no image."""
    folder = Path(photo_dir)
    if not folder.is_dir():
        raise ValueError(f"background photo_dir {folder} is not a directory")
    photos = sorted(p for p in folder.iterdir() if p.suffix.lower() in _PHOTO_SUFFIXES)
    if not photos:
        raise ValueError(f"background photo_dir {folder} contains no {sorted(_PHOTO_SUFFIXES)} images")
    return photos


def load_photo(path: str | Path, height: int, width: int) -> np.ndarray:
    """Photo resized to (H,W) and linearised (sRGB-ish gamma 2.2) → float32 (H,W,3) in [0,1]."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            rgb = im.convert("RGB").resize((width, height), Image.Resampling.BILINEAR)
            arr = np.asarray(rgb, dtype=np.float32) / 255.0
    except OSError as exc:
        raise ValueError(f"background photo {path} could not be read: {exc}") from exc
    return np.ascontiguousarray(arr**2.2, dtype=np.float32)


def make_background(
    height: int,
    width: int,
    rng: np.random.Generator,
    kinds: tuple[str, ...] | list[str] = PROCEDURAL_KINDS,
    photo_dir: str | Path | None = None,
    photo_probability: float = 0.5,
) -> tuple[np.ndarray, str]:
    """One background for a sequence: ``(image (H,W,3) float32 linear RGB, description)``."""
    if photo_dir is not None and rng.uniform() < photo_probability:
        photos = list_photos(photo_dir)
        path = photos[int(rng.integers(len(photos)))]
        return load_photo(path, height, width), f"photo:{path.name}"
    if not kinds:
        raise ValueError("background kinds must not be empty")
    kind = str(kinds[int(rng.integers(len(kinds)))])
    return procedural_background(kind, height, width, rng), kind
