"""Numba kernels for the event cloud (private; the API is ``ev2hands.events.representations``).

Every window is aggregated in O(n) with a persistent per-sensor pixel→slot table that is reset after each
window (only the touched pixels are reset), its active pixels are put in raster order with a two-pass radix
sort, normalised, and (for the resampled output) drawn directly from the caller's ``np.random.Generator``
(numba shares the generator's state, so the stream equals ``rng.random((B, M))`` in NumPy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

NO_CLASS = 3
_LO_BITS = 9
_LO_SIZE = 1 << _LO_BITS


@njit(cache=True, nogil=True)
def _window_points(
    x, y, t, p, label, has_label, majority, s, e, width, height, grid, normalized_counts, use_t_window,
    t_lo, t_hi, scratch, feat, point_label,
):
    """Aggregate events ``[s, e)`` into ``feat[:K]`` (raster order, normalised) and ``point_label[:K]``."""
    sc_pid, sc_x, sc_y, acc, sc_lab, sc_mixed, sc_classes, sc_tmp, sc_order = scratch[:9]
    lo_hist, hi_hist = scratch[9], scratch[10]
    k = 0
    if e <= s:
        return 0
    t_ref = t[s]
    for i in range(s, e):
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        pid = yi * width + xi
        slot = grid[pid]
        if slot < 0:
            slot = k
            grid[pid] = k
            sc_pid[k] = pid
            sc_x[k] = xi
            sc_y[k] = yi
            acc[k, 0] = 0
            acc[k, 1] = 0
            acc[k, 2] = 0
            if has_label:
                sc_lab[k] = label[i]
                sc_mixed[k] = False
                if majority:
                    for c in range(4):
                        sc_classes[k, c] = 0
            k += 1
        acc[slot, 0] += 1
        acc[slot, 1] += t[i] - t_ref
        if p[i] > 0:
            acc[slot, 2] += 1
        if has_label:
            lab = label[i]
            if lab != sc_lab[slot]:
                sc_mixed[slot] = True
            if majority:
                sc_classes[slot, lab] += 1
    for j in range(k):
        grid[sc_pid[j]] = -1
    # raster order: LSD radix sort of the slots by pixel id (low 9 bits, then the rest)
    lo_hist[:] = 0
    for j in range(k):
        lo_hist[(sc_pid[j] & (_LO_SIZE - 1)) + 1] += 1
    for c in range(_LO_SIZE):
        lo_hist[c + 1] += lo_hist[c]
    for j in range(k):
        c = sc_pid[j] & (_LO_SIZE - 1)
        sc_tmp[lo_hist[c]] = j
        lo_hist[c] += 1
    num_hi = hi_hist.shape[0] - 1
    hi_hist[:] = 0
    for j in range(k):
        hi_hist[(sc_pid[j] >> _LO_BITS) + 1] += 1
    for c in range(num_hi):
        hi_hist[c + 1] += hi_hist[c]
    for j in range(k):
        slot = sc_tmp[j]
        c = sc_pid[slot] >> _LO_BITS
        sc_order[hi_hist[c]] = slot
        hi_hist[c] += 1
    # time normalisation: min-max of the per-pixel mean times, or the given window bounds
    if use_t_window:
        lo = np.float64(t_lo - t_ref)
        span = np.float64(t_hi - t_lo)
    else:
        lo = np.inf
        hi = -np.inf
        for j in range(k):
            m = acc[j, 1] / acc[j, 0]
            lo = min(lo, m)
            hi = max(hi, m)
        span = hi - lo
    t_scale = 2.0 / span if span > 0 else 0.0
    t_shift = -1.0 if span > 0 else 0.0
    sx = 2.0 / width
    sy = 2.0 / height
    for j in range(k):
        slot = sc_order[j]
        c_all = acc[slot, 0]
        npos = acc[slot, 2]
        m = acc[slot, 1] / c_all
        feat[j, 0] = sc_x[slot] * sx - 1.0
        feat[j, 1] = sc_y[slot] * sy - 1.0
        feat[j, 2] = (m - lo) * t_scale + t_shift
        if normalized_counts:
            feat[j, 3] = npos / c_all
            feat[j, 4] = (c_all - npos) / c_all
        else:
            feat[j, 3] = npos
            feat[j, 4] = c_all - npos
        if has_label:
            if majority:
                best = NO_CLASS
                for c in range(4):
                    if 2 * sc_classes[slot, c] > c_all:
                        best = c
                point_label[j] = best
            else:
                point_label[j] = NO_CLASS if sc_mixed[slot] else sc_lab[slot]
    return k


@njit(cache=True, nogil=True)
def _scratch(longest, majority, width, height):
    num_hi = ((width * height) >> _LO_BITS) + 1
    return (
        np.empty(longest, np.int64),  # pid
        np.empty(longest, np.int64),  # x
        np.empty(longest, np.int64),  # y
        np.empty((longest, 4), np.int64),  # count, time sum (µs from first event), ON count
        np.empty(longest, np.uint8),  # first label
        np.empty(longest, np.bool_),  # labels disagree
        np.empty((longest if majority else 1, 4), np.int64),  # class histogram
        np.empty(longest, np.int64),  # radix temp
        np.empty(longest, np.int64),  # raster order
        np.empty(_LO_SIZE + 1, np.int64),
        np.empty(num_hi + 1, np.int64),
    )


@njit(cache=True, nogil=True)
def ec_ragged(
    x, y, t, p, label, has_label, majority, starts, ends, width, height, grid, normalized_counts,
    use_t_window, t_lo, t_hi,
):
    """All active pixels of every window: ``(feat (R,5) float32, point_label (R,) uint8, offsets (B+1,))``.

    Rows ``offsets[b]:offsets[b+1]`` are window ``b``'s pixels in raster order. ``grid`` is a
    (width*height,) int32 table filled with -1 and is left that way.
    """
    num_windows = starts.shape[0]
    offsets = np.zeros(num_windows + 1, np.int64)
    longest = 0
    total = 0
    for b in range(num_windows):
        n = ends[b] - starts[b]
        total += n
        longest = max(longest, n)
    feat = np.empty((total, 5), np.float32)
    point_label = np.full(total if has_label else 0, NO_CLASS, np.uint8)
    sc = _scratch(longest, majority, width, height)
    row = 0
    for b in range(num_windows):
        k = _window_points(
            x, y, t, p, label, has_label, majority, starts[b], ends[b], width, height, grid,
            normalized_counts, use_t_window, t_lo[b], t_hi[b], sc, feat[row:],
            point_label[row:] if has_label else point_label,
        )
        row += k
        offsets[b + 1] = row
    return feat[:row], point_label[:row], offsets


@njit(cache=True, nogil=True)
def ec_sampled(
    x, y, t, p, label, has_label, majority, starts, ends, width, height, grid, normalized_counts,
    use_t_window, t_lo, t_hi, num_points, rng,
):
    """Every window resampled to ``num_points`` rows ``floor(u*K)`` (u from ``rng.random()``, in order).

    Returns ``(points (B,M,5) float32, labels (B,M) uint8, num_active (B,) int64)``; an empty window gives
    zeros and label 3 (and still consumes its ``M`` draws, so window ``b`` always uses draws
    ``b*M .. b*M + M - 1``).
    """
    num_windows = starts.shape[0]
    longest = 0
    for b in range(num_windows):
        longest = max(longest, ends[b] - starts[b])
    points = np.zeros((num_windows, num_points, 5), np.float32)
    labels = np.full((num_windows, num_points) if has_label else (0, 0), NO_CLASS, np.uint8)
    num_active = np.zeros(num_windows, np.int64)
    sc = _scratch(longest, majority, width, height)
    feat = np.empty((longest, 5), np.float32)
    point_label = np.empty(longest if has_label else 0, np.uint8)
    for b in range(num_windows):
        k = _window_points(
            x, y, t, p, label, has_label, majority, starts[b], ends[b], width, height, grid,
            normalized_counts, use_t_window, t_lo[b], t_hi[b], sc, feat, point_label,
        )
        num_active[b] = k
        if k == 0:
            for _ in range(num_points):
                rng.random()  # keep window b on row b of the random stream
            continue
        out = points[b]
        for j in range(num_points):
            i = np.int64(rng.random() * k)
            if i >= k:
                i = k - 1
            for c in range(5):
                out[j, c] = feat[i, c]
            if has_label:
                labels[b, j] = point_label[i]
    return points, labels, num_active
