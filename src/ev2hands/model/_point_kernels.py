"""Numba kernels of the CPU point ops (FPS, ball query, 3-NN), exactly equal to the torch ones.

Every squared distance is ``(dx·dx + dy·dy) + dz·dz`` in float32 with separate multiplies and adds (numba
without ``fastmath`` does not contract them into fused multiply-adds), the same IEEE operations as
:func:`ev2hands.model.pointnet2.square_distance`, so the kernels return the same indices bit for bit. Each
kernel works on a range of its output rows and releases the GIL; :func:`run_split` spreads the ranges over
a thread pool (``torch.get_num_threads()`` workers).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()


def run_split(kernel: Callable[[int, int], None], total: int, workers: int, min_rows: int = 1) -> None:
    """Call ``kernel(r0, r1)`` on up to ``workers`` contiguous ranges covering ``0..total`` in parallel."""
    parts = max(1, min(workers, total // max(1, min_rows)))
    if parts == 1:
        kernel(0, total)
        return
    bounds = [total * i // parts for i in range(parts + 1)]
    pool = _pool(parts)
    futures = [pool.submit(kernel, bounds[i], bounds[i + 1]) for i in range(1, parts)]
    kernel(bounds[0], bounds[1])
    for future in futures:
        future.result()


def _forget_pool() -> None:
    """In a forked child the pool's threads are gone: start a new pool there on first use."""
    global _POOL, _POOL_SIZE, _POOL_LOCK
    _POOL, _POOL_SIZE, _POOL_LOCK = None, 0, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _pool(parts: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE < parts - 1:
            if _POOL is not None:
                _POOL.shutdown(wait=False)
            _POOL = ThreadPoolExecutor(max_workers=parts - 1, thread_name_prefix="ev2hands-points")
            _POOL_SIZE = parts - 1
        return _POOL


@njit(cache=True, nogil=True, inline="always")
def _distance_row(
    px: np.ndarray, py: np.ndarray, pz: np.ndarray, cx: float, cy: float, cz: float, out: np.ndarray
) -> None:
    """``out[n] = (dx·dx + dy·dy) + dz·dz`` of ``p[n] − c`` (float32, no fused multiply-add)."""
    for n in range(px.shape[0]):
        dx = px[n] - cx
        dy = py[n] - cy
        dz = pz[n] - cz
        out[n] = (dx * dx + dy * dy) + dz * dz


@njit(cache=True, nogil=True, inline="always")
def _query_distances(points: np.ndarray, queries: np.ndarray, q: int, out: np.ndarray) -> tuple[int, int]:
    """Squared distances from query ``q`` (flat ``b·M + m`` of ``queries (3, B, M)``) to every point of its
    cloud in ``points (3, B, N)`` into ``out (N,)``; returns ``(b, m)``."""
    b = q // queries.shape[2]
    m = q - b * queries.shape[2]
    _distance_row(
        points[0, b], points[1, b], points[2, b], queries[0, b, m], queries[1, b, m], queries[2, b, m], out
    )
    return b, m


@njit(cache=True, nogil=True)
def farthest_point_rows(planar: np.ndarray, npoint: int, out: np.ndarray, b0: int, b1: int) -> None:
    """FPS of clouds ``b0:b1`` of ``planar (3, B, N)`` float32 into ``out (B, npoint)`` int64, from index 0.

    Step ``i`` updates ``dist = min(dist, d)`` and picks the first index of the maximum (like ``torch.max``).
    """
    num = planar.shape[2]
    dist = np.empty(num, dtype=np.float32)
    bits = dist.view(np.int32)  # non-negative floats order like their bit patterns: a vectorisable max
    for b in range(b0, b1):
        px, py, pz = planar[0, b], planar[1, b], planar[2, b]
        dist[:] = np.float32(1e10)
        far = 0
        for i in range(npoint):
            out[b, i] = far
            if i == npoint - 1:
                break
            cx, cy, cz = px[far], py[far], pz[far]
            for n in range(num):
                dx = px[n] - cx
                dy = py[n] - cy
                dz = pz[n] - cz
                d = (dx * dx + dy * dy) + dz * dz
                v = dist[n]
                dist[n] = d if d < v else v
            best = np.int32(-1)
            for n in range(num):
                w = bits[n]
                best = w if w > best else best
            far = 0
            for n in range(num):
                if bits[n] == best:
                    far = n
                    break


@njit(cache=True, nogil=True)
def ball_query_rows(
    planar: np.ndarray,
    centroids: np.ndarray,
    radii_sq: np.ndarray,
    nsamples: np.ndarray,
    rows: np.ndarray,
    offsets: np.ndarray,
    out: np.ndarray,
    q0: int,
    q1: int,
) -> None:
    """Ball queries of centroids ``q0:q1`` (flat ``b·S + s``) of ``centroids (3, B, S)`` in ``planar (3, B,
    N)``, all radii in one pass.

    Query ``r`` (squared radius ``radii_sq[r]`` float32, ``nsamples[r]`` slots, the first ``rows[r]``
    centroids) writes its ``(B, rows[r], nsamples[r])`` indices at ``out[offsets[r]:]``: the first in-ball
    points (``d² ≤ r²``) in index order, padded with the first one (0 for an empty ball).
    """
    num = planar.shape[2]
    nq = radii_sq.shape[0]
    dist = np.empty(num, dtype=np.float32)
    count = np.zeros(nq, dtype=np.int64)
    base = np.zeros(nq, dtype=np.int64)
    for q in range(q0, q1):
        b, s = _query_distances(planar, centroids, q, dist)
        widest = np.float32(-1.0)
        open_queries = 0
        for r in range(nq):
            count[r] = 0
            if s < rows[r]:
                base[r] = offsets[r] + (b * rows[r] + s) * nsamples[r]
                open_queries += 1
                if radii_sq[r] > widest:
                    widest = radii_sq[r]
            else:
                count[r] = nsamples[r]  # this centroid is not queried at this radius
        for n in range(num):
            d = dist[n]
            if d <= widest:
                for r in range(nq):
                    if count[r] < nsamples[r] and d <= radii_sq[r]:
                        out[base[r] + count[r]] = n
                        count[r] += 1
                        if count[r] == nsamples[r]:
                            open_queries -= 1
                if open_queries == 0:
                    break
        for r in range(nq):
            if s < rows[r]:
                k = count[r]
                first = out[base[r]] if k > 0 else 0
                for j in range(k, nsamples[r]):
                    out[base[r] + j] = first


@njit(cache=True, nogil=True)
def three_nn_rows(
    fine: np.ndarray, coarse: np.ndarray, k: int, dist_out: np.ndarray, idx_out: np.ndarray, q0: int, q1: int
) -> None:
    """The ``k ≤ 3`` nearest of ``coarse (3, B, S)`` for fine points ``q0:q1`` (flat ``b·N + n``) of ``fine
    (3, B, N)``: squared distances and indices ``(B·N, k)``, nearest first, lowest index first on ties."""
    cols = coarse.shape[2]
    dist = np.empty(cols, dtype=np.float32)
    for q in range(q0, q1):
        _query_distances(coarse, fine, q, dist)
        d0 = d1 = d2 = np.float32(np.inf)
        i0 = i1 = i2 = 0
        for j in range(cols):
            d = dist[j]
            if d < d2:
                if d < d1:
                    d2, i2 = d1, i1
                    if d < d0:
                        d1, i1 = d0, i0
                        d0, i0 = d, j
                    else:
                        d1, i1 = d, j
                else:
                    d2, i2 = d, j
        dist_out[q, 0] = d0
        idx_out[q, 0] = i0
        if k > 1:
            dist_out[q, 1] = d1
            idx_out[q, 1] = i1
        if k > 2:
            dist_out[q, 2] = d2
            idx_out[q, 2] = i2
