"""Coll%: the collision percentage of predicted two-hand meshes over frames where the hands are close.

Per frame, both predicted hands are fused into one mesh (F = 2 × 1538 faces) and every intersecting face
pair is found exactly (``ev2hands.hands.find_collisions``; self-intersections count, as in the paper and
the official code). ``Coll% = pairs / F × 100`` (``"pairs"``, the paper's number) or distinct faces in a
pair ``/ F × 100`` (``"triangles"``). Coll% is the mean over the frames whose hands are **close**: both
hands present and the minimum vertex–vertex distance of the *predicted* meshes below 50 mm (the paper's
rule, ``ev2hands.hands.collision_percentage``). Frames with a missing hand are not evaluated. nan when no
frame is close.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from ev2hands.hands import collision_percentage, load_hand_model

from .pose import as_numpy

__all__ = ["coll_pct", "collision_frame_stats", "hand_faces"]


@lru_cache(maxsize=4)
def _faces_cached(model_path: str | None) -> tuple[torch.Tensor, torch.Tensor]:
    left = load_hand_model("left", model_path=model_path).faces.detach().cpu().clone()
    right = load_hand_model("right", model_path=model_path).faces.detach().cpu().clone()
    return left, right


def hand_faces(model_path: str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Faces ``(1538, 3)`` int64 of the left and right hand model (``load_hand_model(side, model_path)``)."""
    return _faces_cached(None if model_path is None else str(model_path))


def collision_frame_stats(
    vertices: Any,
    present: Any = None,
    faces: tuple[Any, Any] | None = None,
    max_hand_distance_m: float = 0.05,
    hand_model_path: str | None = None,
) -> dict[str, np.ndarray]:
    """Per-frame collision statistics of predicted meshes ``vertices (N, 2, V, 3)`` metres [left, right].

    Returns ``pairs_percent``, ``triangles_percent`` ``(N,)`` float64 and ``close (N,)`` bool (both hands
    present and closer than ``max_hand_distance_m``); frames with a missing hand have 0 and ``close=False``.
    """
    if isinstance(vertices, torch.Tensor):
        verts = vertices.detach()
    else:
        verts = torch.from_numpy(as_numpy(vertices, "vertices"))
    if verts.ndim != 4 or verts.shape[1] != 2 or verts.shape[-1] != 3:
        raise ValueError(
            f"vertices: expected shape (N, 2, V, 3) metres [left, right], got {tuple(verts.shape)}"
        )
    num = verts.shape[0]
    if present is None:
        both = np.ones(num, dtype=bool)
    else:
        mask = as_numpy(present, "present")
        if mask.shape != (num, 2):
            raise ValueError(f"present: expected shape ({num}, 2) bool, got {mask.shape}")
        both = (mask != 0).all(axis=1)
    left_faces, right_faces = hand_faces(hand_model_path) if faces is None else faces
    pairs = np.zeros(num)
    triangles = np.zeros(num)
    close = np.zeros(num, dtype=bool)
    rows = np.flatnonzero(both)
    if rows.size:
        idx = torch.as_tensor(rows, device=verts.device)
        sub = verts.index_select(0, idx)
        stats = collision_percentage(sub[:, 0], sub[:, 1], left_faces, right_faces, max_hand_distance_m)
        pairs[rows] = stats.pairs_percent
        triangles[rows] = stats.triangles_percent
        close[rows] = stats.close
    return {"pairs_percent": pairs, "triangles_percent": triangles, "close": close}


def coll_pct(
    vertices: Any,
    present: Any = None,
    faces: tuple[Any, Any] | None = None,
    max_hand_distance_m: float = 0.05,
    kind: str = "pairs",
    hand_model_path: str | None = None,
) -> float:
    """Coll% (``kind="pairs"``: colliding pairs / F × 100, or ``"triangles"``) averaged over close frames.

    Args:
        vertices: predicted meshes ``(N, 2, V, 3)`` metres, [left, right].
        present: ``(N, 2)`` bool; frames without both hands are not evaluated. Default: all present.
        faces: ``(left_faces, right_faces)``; default the hand model's (``hand_model_path``).
    """
    if kind not in ("pairs", "triangles"):
        raise ValueError(f"kind: expected 'pairs' or 'triangles', got {kind!r}")
    stats = collision_frame_stats(vertices, present, faces, max_hand_distance_m, hand_model_path)
    close = stats["close"]
    if not close.any():
        return math.nan
    return float(stats[f"{kind}_percent"][close].mean())
