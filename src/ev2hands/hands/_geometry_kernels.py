"""Numba kernels for triangle–triangle collision detection (uniform-grid broad phase + 17-axis SAT).

All kernels work in float64 on one mesh: `vertices (V,3)`, `faces (F,3)` int64.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Projection intervals closer than REL_TOL * |axis| * (local coordinate scale) count as "touching".
REL_TOL = 1e-10


@njit(cache=True, inline="always")
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _separated_on_axis(
    ax: float, ay: float, az: float, p: np.ndarray, q: np.ndarray, scale: float, touching_collides: bool
) -> bool:
    """Whether the axis separates triangles `p (3,3)` and `q (3,3)` (local coordinates).

    A zero-length axis (parallel edges, degenerate triangle) never separates.
    """
    norm2 = ax * ax + ay * ay + az * az
    if norm2 <= 0.0:
        return False
    p0 = ax * p[0, 0] + ay * p[0, 1] + az * p[0, 2]
    p1 = ax * p[1, 0] + ay * p[1, 1] + az * p[1, 2]
    p2 = ax * p[2, 0] + ay * p[2, 1] + az * p[2, 2]
    q0 = ax * q[0, 0] + ay * q[0, 1] + az * q[0, 2]
    q1 = ax * q[1, 0] + ay * q[1, 1] + az * q[1, 2]
    q2 = ax * q[2, 0] + ay * q[2, 1] + az * q[2, 2]
    pmin = min(p0, min(p1, p2))
    pmax = max(p0, max(p1, p2))
    qmin = min(q0, min(q1, q2))
    qmax = max(q0, max(q1, q2))
    eps = REL_TOL * np.sqrt(norm2) * scale
    if touching_collides:
        return pmax < qmin - eps or qmax < pmin - eps
    return pmax <= qmin + eps or qmax <= pmin + eps


@njit(cache=True)
def triangles_intersect(p: np.ndarray, q: np.ndarray, touching_collides: bool) -> bool:
    """Exact separating-axis test of two triangles `p (3,3)`, `q (3,3)` in float64.

    Axes: both normals, the 9 edge×edge cross products, and the 6 in-plane edge normals (n×e) that decide
    the coplanar / parallel-plane case. `touching_collides` decides projections that only touch.
    """
    scratch = np.empty((4, 3, 3))
    return _triangles_intersect(p, q, touching_collides, scratch)


@njit(cache=True)
def _triangles_intersect(p: np.ndarray, q: np.ndarray, touching_collides: bool, scratch: np.ndarray) -> bool:
    """`triangles_intersect` with a caller-provided `(4,3,3)` scratch buffer (no allocation)."""
    lp = scratch[0]
    lq = scratch[1]
    ep = scratch[2]
    eq = scratch[3]
    scale = 0.0
    for r in range(3):
        for c in range(3):
            lp[r, c] = p[r, c] - p[0, c]
            lq[r, c] = q[r, c] - p[0, c]
            scale = max(scale, abs(lp[r, c]), abs(lq[r, c]))
    for k in range(3):
        for c in range(3):
            ep[k, c] = lp[(k + 1) % 3, c] - lp[k, c]
            eq[k, c] = lq[(k + 1) % 3, c] - lq[k, c]
    np_x, np_y, np_z = _cross(ep[0, 0], ep[0, 1], ep[0, 2], -ep[2, 0], -ep[2, 1], -ep[2, 2])
    if _separated_on_axis(np_x, np_y, np_z, lp, lq, scale, touching_collides):
        return False
    nq_x, nq_y, nq_z = _cross(eq[0, 0], eq[0, 1], eq[0, 2], -eq[2, 0], -eq[2, 1], -eq[2, 2])
    if _separated_on_axis(nq_x, nq_y, nq_z, lp, lq, scale, touching_collides):
        return False
    for a in range(3):
        for b in range(3):
            cx, cy, cz = _cross(ep[a, 0], ep[a, 1], ep[a, 2], eq[b, 0], eq[b, 1], eq[b, 2])
            # Near-parallel edges give a cross product dominated by rounding: treat it as no axis.
            len_a = ep[a, 0] ** 2 + ep[a, 1] ** 2 + ep[a, 2] ** 2
            len_b = eq[b, 0] ** 2 + eq[b, 1] ** 2 + eq[b, 2] ** 2
            if cx * cx + cy * cy + cz * cz <= 1e-24 * len_a * len_b:
                continue
            if _separated_on_axis(cx, cy, cz, lp, lq, scale, touching_collides):
                return False
    for k in range(3):
        cx, cy, cz = _cross(np_x, np_y, np_z, ep[k, 0], ep[k, 1], ep[k, 2])
        if _separated_on_axis(cx, cy, cz, lp, lq, scale, touching_collides):
            return False
        cx, cy, cz = _cross(nq_x, nq_y, nq_z, eq[k, 0], eq[k, 1], eq[k, 2])
        if _separated_on_axis(cx, cy, cz, lp, lq, scale, touching_collides):
            return False
    return True


@njit(cache=True)
def _share_vertex(faces: np.ndarray, i: int, j: int) -> bool:
    for a in range(3):
        for b in range(3):
            if faces[i, a] == faces[j, b]:
                return True
    return False


@njit(cache=True)
def _face_aabbs(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle AABBs `lo, hi (F,3)`, padded by `1e-9 × max |coordinate|` so touching boxes overlap."""
    num_faces = faces.shape[0]
    lo = np.empty((num_faces, 3))
    hi = np.empty((num_faces, 3))
    scene = 0.0
    for f in range(num_faces):
        for c in range(3):
            a = vertices[faces[f, 0], c]
            b = vertices[faces[f, 1], c]
            d = vertices[faces[f, 2], c]
            lo[f, c] = min(a, min(b, d))
            hi[f, c] = max(a, max(b, d))
            scene = max(scene, abs(lo[f, c]), abs(hi[f, c]))
    pad = 1e-9 * scene
    for f in range(num_faces):
        for c in range(3):
            lo[f, c] -= pad
            hi[f, c] += pad
    return lo, hi


@njit(cache=True)
def _append_pair(out: np.ndarray, count: int, fa: int, fb: int) -> np.ndarray:
    """Write `(min, max)` of the pair at row `count`, doubling `out (capacity,2)` when full."""
    if count == out.shape[0]:
        grown = np.empty((2 * out.shape[0], 2), dtype=np.int64)
        grown[:count] = out[:count]
        out = grown
    out[count, 0] = min(fa, fb)
    out[count, 1] = max(fa, fb)
    return out


@njit(cache=True)
def _sorted_pairs(out: np.ndarray, count: int, num_faces: int) -> np.ndarray:
    """The first `count` rows of `out`, sorted by `(i, j)`."""
    result = out[:count]
    keys = result[:, 0] * num_faces + result[:, 1]
    return result[np.argsort(keys)].copy()


@njit(cache=True, nogil=True)
def collide_mesh(vertices: np.ndarray, faces: np.ndarray, touching_collides: bool) -> np.ndarray:
    """All intersecting face pairs of one mesh: `(K,2)` int64, `i < j`, sorted, shared-vertex pairs excluded.

    Broad phase: sort-and-sweep of the triangle AABBs along the axis of largest centroid spread.
    """
    num_faces = faces.shape[0]
    if num_faces == 0:
        return np.empty((0, 2), dtype=np.int64)
    lo, hi = _face_aabbs(vertices, faces)
    best_axis = 0
    best_spread = -1.0
    for c in range(3):
        mean = 0.0
        for f in range(num_faces):
            mean += lo[f, c] + hi[f, c]
        mean /= 2.0 * num_faces
        var = 0.0
        for f in range(num_faces):
            d = 0.5 * (lo[f, c] + hi[f, c]) - mean
            var += d * d
        if var > best_spread:
            best_spread = var
            best_axis = c

    order = np.argsort(lo[:, best_axis])
    # Sorted, contiguous copies: the sweep axis first, then the two others.
    ax1 = (best_axis + 1) % 3
    ax2 = (best_axis + 2) % 3
    s_lo0 = np.empty(num_faces)
    s_hi0 = np.empty(num_faces)
    s_lo1 = np.empty(num_faces)
    s_hi1 = np.empty(num_faces)
    s_lo2 = np.empty(num_faces)
    s_hi2 = np.empty(num_faces)
    for k in range(num_faces):
        f = order[k]
        s_lo0[k] = lo[f, best_axis]
        s_hi0[k] = hi[f, best_axis]
        s_lo1[k] = lo[f, ax1]
        s_hi1[k] = hi[f, ax1]
        s_lo2[k] = lo[f, ax2]
        s_hi2[k] = hi[f, ax2]

    out = np.empty((1024, 2), dtype=np.int64)
    count = 0
    p = np.empty((3, 3))
    q = np.empty((3, 3))
    scratch = np.empty((4, 3, 3))
    for a in range(num_faces):
        hi0 = s_hi0[a]
        for b in range(a + 1, num_faces):
            if s_lo0[b] > hi0:
                break
            if s_lo1[b] > s_hi1[a] or s_lo1[a] > s_hi1[b] or s_lo2[b] > s_hi2[a] or s_lo2[a] > s_hi2[b]:
                continue
            fa = order[a]
            fb = order[b]
            if _share_vertex(faces, fa, fb):
                continue
            for r in range(3):
                for c in range(3):
                    p[r, c] = vertices[faces[fa, r], c]
                    q[r, c] = vertices[faces[fb, r], c]
            if not _triangles_intersect(p, q, touching_collides, scratch):
                continue
            out = _append_pair(out, count, fa, fb)
            count += 1
    return _sorted_pairs(out, count, num_faces)


@njit(cache=True, nogil=True)
def collide_mesh_grid(
    vertices: np.ndarray, faces: np.ndarray, touching_collides: bool, cell_factor: float = 1.5
) -> np.ndarray:
    """Same result as `collide_mesh`, with a uniform-grid broad phase.

    Each triangle AABB is binned into the cells it overlaps (cell edge = `cell_factor` × mean AABB edge,
    grown until the grid has at most `8 F + 64` cells); a pair is tested only in the cell that holds the
    minimum corner of its AABB intersection, so each pair is tested once.
    """
    num_faces = faces.shape[0]
    if num_faces == 0:
        return np.empty((0, 2), dtype=np.int64)
    lo, hi = _face_aabbs(vertices, faces)
    scene_lo = np.full(3, np.inf)
    scene_hi = np.full(3, -np.inf)
    mean_edge = 0.0
    for f in range(num_faces):
        edge = 0.0
        for c in range(3):
            scene_lo[c] = min(scene_lo[c], lo[f, c])
            scene_hi[c] = max(scene_hi[c], hi[f, c])
            edge = max(edge, hi[f, c] - lo[f, c])
        mean_edge += edge
    mean_edge /= num_faces
    span = scene_hi - scene_lo
    cell = max(cell_factor * mean_edge, 1e-12 * max(span[0], max(span[1], span[2])) + 1e-300)
    max_cells = 8 * num_faces + 64
    # Size the grid in floating point first: far-apart meshes would overflow an int64 cell count.
    while (np.floor(span[0] / cell) + 1.0) * (np.floor(span[1] / cell) + 1.0) * (
        np.floor(span[2] / cell) + 1.0
    ) > max_cells:
        cell *= 1.25
    dims = np.empty(3, dtype=np.int64)
    total = 1
    for c in range(3):
        dims[c] = int(span[c] / cell) + 1
        total *= dims[c]
    inv_cell = 1.0 / cell

    cell_lo = np.empty((num_faces, 3), dtype=np.int64)
    cell_hi = np.empty((num_faces, 3), dtype=np.int64)
    counts = np.zeros(total + 1, dtype=np.int64)
    for f in range(num_faces):
        for c in range(3):
            cell_lo[f, c] = min(int((lo[f, c] - scene_lo[c]) * inv_cell), dims[c] - 1)
            cell_hi[f, c] = min(int((hi[f, c] - scene_lo[c]) * inv_cell), dims[c] - 1)
        for ix in range(cell_lo[f, 0], cell_hi[f, 0] + 1):
            for iy in range(cell_lo[f, 1], cell_hi[f, 1] + 1):
                for iz in range(cell_lo[f, 2], cell_hi[f, 2] + 1):
                    counts[(ix * dims[1] + iy) * dims[2] + iz + 1] += 1
    for k in range(total):
        counts[k + 1] += counts[k]
    cursor = counts[:-1].copy()
    entries = np.empty(counts[total], dtype=np.int64)
    for f in range(num_faces):
        for ix in range(cell_lo[f, 0], cell_hi[f, 0] + 1):
            for iy in range(cell_lo[f, 1], cell_hi[f, 1] + 1):
                for iz in range(cell_lo[f, 2], cell_hi[f, 2] + 1):
                    key = (ix * dims[1] + iy) * dims[2] + iz
                    entries[cursor[key]] = f
                    cursor[key] += 1

    out = np.empty((1024, 2), dtype=np.int64)
    count = 0
    p = np.empty((3, 3))
    q = np.empty((3, 3))
    scratch = np.empty((4, 3, 3))
    for key in range(total):
        start = counts[key]
        stop = counts[key + 1]
        if stop - start < 2:
            continue
        kz = key % dims[2]
        ky = (key // dims[2]) % dims[1]
        kx = key // (dims[1] * dims[2])
        for u in range(start, stop):
            fa = entries[u]
            for w in range(u + 1, stop):
                fb = entries[w]
                if (
                    lo[fb, 0] > hi[fa, 0]
                    or lo[fa, 0] > hi[fb, 0]
                    or lo[fb, 1] > hi[fa, 1]
                    or lo[fa, 1] > hi[fb, 1]
                    or lo[fb, 2] > hi[fa, 2]
                    or lo[fa, 2] > hi[fb, 2]
                ):
                    continue
                # Test the pair only in the cell of the minimum corner of the AABB intersection.
                if (
                    max(cell_lo[fa, 0], cell_lo[fb, 0]) != kx
                    or max(cell_lo[fa, 1], cell_lo[fb, 1]) != ky
                    or max(cell_lo[fa, 2], cell_lo[fb, 2]) != kz
                ):
                    continue
                # Narrow phase written out here, not in a helper: numba runs it ~1.7x slower as a call.
                if _share_vertex(faces, fa, fb):
                    continue
                for r in range(3):
                    for c in range(3):
                        p[r, c] = vertices[faces[fa, r], c]
                        q[r, c] = vertices[faces[fb, r], c]
                if not _triangles_intersect(p, q, touching_collides, scratch):
                    continue
                out = _append_pair(out, count, fa, fb)
                count += 1
    return _sorted_pairs(out, count, num_faces)
