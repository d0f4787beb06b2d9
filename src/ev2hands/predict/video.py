"""Visualisation video/GIF of a tracked recording, software-rendered (no OpenGL).

Panels, all in the **training camera's** pixels (where the network saw the events): event frame (ON red,
OFF blue) with the projected skeletons of the present hands (left green, right blue; real recordings have
no ground truth, so this is where to see whether the hands sit on the events) | predicted segmentation
(background grey, left green, right blue, undecided white — the official colours) | predicted hand meshes
shaded over the events | optionally the ground truth (its joints as a skeleton over the events,
prediction's skeleton dashed beside it). A timestamp overlay shows the recording time and the presence of
each hand.

Output: ``.gif`` through imageio's pillow plugin (always available); ``.mp4`` needs an ffmpeg backend for
imageio (``imageio-ffmpeg`` or ``av``); without one the video falls back to a GIF next to it with a
warning (:func:`video_backends` says what is installed).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .camera import CameraSpec
from .outputs import atomic_file

__all__ = ["render_panels", "video_backends", "write_video"]

SEG_COLOURS = np.array([[90, 90, 90], [0, 200, 0], [0, 90, 255], [255, 255, 255]], np.uint8)
SKIN = np.array([0.85, 0.62, 0.5])
HAND_RGB = ((60, 220, 60), (60, 140, 255))
# OpenPose bones: wrist to each finger's first joint, then along the finger
BONES = [(0, 1), (1, 2), (2, 3), (3, 4)] + [
    (0 if k % 4 == 0 else 4 * f + k, 4 * f + k + 1) for f in range(1, 5) for k in range(4)
]


def video_backends() -> dict[str, bool]:
    """Which writers imageio has here: ``gif`` (pillow) and ``mp4`` (imageio-ffmpeg or PyAV)."""
    mp4 = False
    for mod in ("imageio_ffmpeg", "av"):
        try:
            __import__(mod)
            mp4 = True
        except ImportError:
            pass
    return {"gif": True, "mp4": mp4}


def _event_frame(points: np.ndarray | None, W: int, H: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    if points is None or not len(points):
        return img
    x, y, pol = points[:, 0], points[:, 1], points[:, 2]
    img[y[pol > 0], x[pol > 0]] = (255, 60, 60)
    img[y[pol <= 0], x[pol <= 0]] = (60, 120, 255)
    return img


def _seg_frame(points: np.ndarray | None, W: int, H: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    if points is None or not len(points):
        return img
    cls = points[:, 3]
    ok = cls >= 0
    img[points[ok, 1], points[ok, 0]] = SEG_COLOURS[np.clip(cls[ok], 0, 3)]
    return img


def _mesh_frame(
    base: np.ndarray, vertices: np.ndarray | None, present: np.ndarray, camera: CameraSpec, faces: np.ndarray
) -> np.ndarray:
    from ev2hands.synth import PinholeCamera, interpolate, rasterize

    img = base.astype(np.float64) / 255.0 * 0.6
    if vertices is None:
        return (img * 255).astype(np.uint8)
    K = camera.K
    cam = PinholeCamera(camera.width, camera.height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    hands = [vertices[h] for h in range(2) if present[h] and np.all(np.isfinite(vertices[h]))]
    if not hands:
        return (img * 255).astype(np.uint8)
    V = vertices.shape[1]
    verts = np.concatenate(hands).astype(np.float64)
    tris = np.concatenate([faces + k * V for k in range(len(hands))])
    if np.any(verts[:, 2] <= 0.01):
        return (img * 255).astype(np.uint8)
    frag = rasterize(verts, tris, cam)
    e1, e2 = verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]]
    fn = np.cross(e1, e2)
    fn /= np.linalg.norm(fn, axis=1, keepdims=True) + 1e-12
    mask = frag.face_id >= 0
    pts = interpolate(frag, tris, verts)
    n = fn[np.maximum(frag.face_id, 0)]
    view = -pts / (np.linalg.norm(pts, axis=-1, keepdims=True) + 1e-12)
    shade = 0.3 + 0.7 * np.abs(np.sum(n * view, axis=-1))
    img = np.where(mask[..., None], 0.25 * img + 0.75 * shade[..., None] * SKIN, img)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _draw_skeleton(draw: Any, uv: np.ndarray, colour: tuple[int, int, int], width: int = 1) -> None:
    """Bones of joints ``uv (21, 2)`` px (nothing when a joint is non-finite; far-off joints are clipped to
    ±10⁵ px, so a wild prediction draws its lines across the image, not an overflow)."""
    if not np.all(np.isfinite(uv)):
        return
    uv = np.clip(uv, -1e5, 1e5)
    for a, b in BONES:
        draw.line([tuple(uv[a]), tuple(uv[b])], fill=colour, width=width)


def render_panels(
    t_us: int,
    points: np.ndarray | None,
    vertices: np.ndarray | None,
    present: np.ndarray,
    camera: CameraSpec,
    faces: np.ndarray,
    joints: np.ndarray | None = None,
    gt_joints: np.ndarray | None = None,
    gt_present: np.ndarray | None = None,
    valid: bool = True,
    t_offset_us: int = 0,
) -> np.ndarray:
    """One video frame ``(H, k·W, 3)`` uint8 (k = 3, or 4 with ground truth) for step ``t_us``.

    ``points`` (N,4) int32 ``(x, y, polarity, class)`` in training-camera pixels (from the tracker),
    ``vertices (2,V,3)`` m, ``present (2,)``, ``joints``/``gt_joints`` ``(2,21,3)`` m in the camera frame;
    the overlay shows ``t_us - t_offset_us`` in seconds (time since the recording's start).
    """
    from PIL import Image, ImageDraw

    W, H = camera.width, camera.height
    ev = _event_frame(points, W, H)
    panels = [ev, _seg_frame(points, W, H), _mesh_frame(ev, vertices, present, camera, faces)]
    if gt_joints is not None:
        panels.append(ev.copy() // 2)
    if joints is not None and valid and np.any(present):  # present hands' skeletons over the event frame
        ev_img = Image.fromarray(ev)  # drawn on its own so that lines stay inside the panel
        ev_draw = ImageDraw.Draw(ev_img)
        for h in range(2):
            if present[h]:
                _draw_skeleton(ev_draw, camera.project(joints[h]), HAND_RGB[h], 1)
        panels[0] = np.asarray(ev_img)
    frame = Image.fromarray(np.concatenate(panels, axis=1))
    draw = ImageDraw.Draw(frame)
    if gt_joints is not None:
        for h in range(2):
            if gt_present is None or gt_present[h]:
                _draw_skeleton(draw, camera.project(gt_joints[h]) + np.array([3 * W, 0]), HAND_RGB[h], 2)
            if joints is not None and present[h]:
                _draw_skeleton(draw, camera.project(joints[h]) + np.array([3 * W, 0]), (255, 255, 0), 1)
        draw.text((3 * W + 4, H - 14), "ground truth (pred. yellow)", fill=(255, 255, 255))
    status = (
        "no data" if not valid else f"L {'on' if present[0] else 'off'}  R {'on' if present[1] else 'off'}"
    )
    draw.text((4, 4), f"t = {(t_us - t_offset_us) / 1e6:8.4f} s   {status}", fill=(255, 255, 255))
    for k, label in enumerate(("events", "segmentation", "meshes")):
        draw.text((k * W + 4, H - 14), label, fill=(255, 255, 255))
    return np.asarray(frame)


def write_video(path: str | os.PathLike[str], frames: Sequence[np.ndarray], fps: float = 25.0) -> Path:
    """Write ``frames`` (each ``(H,W,3)`` uint8) atomically as GIF or MP4 (see the module docstring).
    Returns the path written (``.gif`` when an MP4 was asked for but no ffmpeg backend exists)."""
    import imageio.v3 as iio

    path = Path(path)
    if not frames:
        raise ValueError(f"{path}: no frames to write (the recording gave no window with events)")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: video must end in .gif or .mp4")
    if suffix == ".mp4" and not video_backends()["mp4"]:
        warnings.warn(
            f"{path}: no ffmpeg backend for imageio (install imageio-ffmpeg or av); writing a GIF instead",
            stacklevel=2,
        )
        path, suffix = path.with_suffix(".gif"), ".gif"
    stack = np.stack(frames)
    if suffix == ".gif":
        return atomic_file(
            path, lambda tmp: iio.imwrite(tmp, stack, extension=".gif", duration=1000.0 / fps, loop=0)
        )
    return atomic_file(path, lambda tmp: iio.imwrite(tmp, stack, extension=".mp4", fps=fps))
