"""Fixtures for the hand-model tests: stand-in pickles written to temporary folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ev2hands.hands.standin import write_standin_pickle


@pytest.fixture(scope="session")
def plain_mano_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder with plain-numpy MANO_RIGHT.pkl / MANO_LEFT.pkl copies of the stand-in."""
    folder = tmp_path_factory.mktemp("mano_plain")
    for side in ("right", "left"):
        write_standin_pickle(folder, side, chumpy_style=False)
    return folder


@pytest.fixture(scope="session")
def chumpy_mano_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder with chumpy-style pickles (left file carries MANO's shapedirs bug)."""
    folder = tmp_path_factory.mktemp("mano_chumpy")
    for side in ("right", "left"):
        write_standin_pickle(folder, side, chumpy_style=True, left_shapedirs_bug=True)
    return folder


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EV2HANDS_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("EV2HANDS_MANO_DIR", raising=False)


def edge_triangle_crossings(verts: np.ndarray, faces: np.ndarray) -> int:
    """Number of (edge, triangle) pairs where a mesh edge pierces a triangle that shares none of its
    endpoints (exact self-intersection test for generic meshes)."""
    edges = np.unique(
        np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0
    )
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    e1, e2 = b - a, c - a
    count = 0
    for start in range(0, len(edges), 256):
        ed = edges[start : start + 256]
        q0 = verts[ed[:, 0]][:, None]
        d = verts[ed[:, 1]][:, None] - q0
        h = np.cross(d, e2)
        det = np.einsum("ijk,jk->ij", h, e1)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = q0 - a
        u = np.einsum("ijk,ijk->ij", s, h) * inv
        q = np.cross(s, e1)
        v = np.einsum("ijk,ijk->ij", d, q) * inv
        t = np.einsum("ijk,jk->ij", q, e2) * inv
        hit = ok & (u > 0) & (v > 0) & (u + v < 1) & (t > 0) & (t < 1)
        shared = (ed[:, None, :, None] == faces[None, :, None, :]).any(axis=(2, 3))
        count += int((hit & ~shared).sum())
    return count
