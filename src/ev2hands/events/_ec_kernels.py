"""Numba kernels for the event cloud (private; the API is ``ev2hands.events.representations``).

Every window is aggregated in O(n) with a persistent per-sensor pixel→slot table that is reset after each
window (only the touched pixels), and its active pixels are put in raster order with a two-pass radix sort.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NO_CLASS = 3
_LO_BITS = 9
_LO_SIZE = 1 << _LO_BITS


@njit(cache=True, nogil=True)
def ec_aggregate(
    x, y, t, p, label, has_label, majority, starts, ends, width, height, grid, normalized_counts,
    use_t_window, t_lo, t_hi,
):
    """Per-pixel features of every window ``[starts[b], ends[b])``.

    Returns ``(feat (R,5) float32, point_label (R,) uint8, offsets (B+1,) int64)``: rows ``offsets[b]:
    offsets[b+1]`` are window ``b``'s active pixels in raster order (``y*width + x`` ascending) with
    ``(x', y', t', P, N)`` already normalised. ``grid`` is a (width*height,) int32 table filled with -1; it is
    left filled with -1.
    """
    num_windows = starts.shape[0]
    offsets = np.zeros(num_windows + 1, np.int64)
    longest = 0
    total = 0
    for b in range(num_windows):
        n = ends[b] - starts[b]
        total += n
        if n > longest:
            longest = n
    feat = np.empty((total, 5), np.float32)
    point_label = np.empty(total, np.uint8)
    slot_pid = np.empty(longest, np.int64)
    cnt = np.empty(longest, np.int64)
    tsum = np.empty(longest, np.int64)
    npos = np.empty(longest, np.int64)
    first_label = np.empty(longest, np.uint8)
    mixed = np.empty(longest, np.bool_)
    class_counts = np.empty((longest, 4), np.int64) if majority else np.empty((1, 4), np.int64)
    tmp = np.empty(longest, np.int64)
    order = np.empty(longest, np.int64)
    num_hi = ((width * height) >> _LO_BITS) + 1
    lo_hist = np.empty(_LO_SIZE + 1, np.int64)
    hi_hist = np.empty(num_hi + 1, np.int64)
    inv_w = 2.0 / width
    inv_h = 2.0 / height
    row = 0
    for b in range(num_windows):
        s = starts[b]
        e = ends[b]
        k = 0
        if e > s:
            t_ref = t[s]
            for i in range(s, e):
                pid = np.int64(y[i]) * width + np.int64(x[i])
                slot = grid[pid]
                if slot < 0:
                    slot = k
                    grid[pid] = k
                    slot_pid[k] = pid
                    cnt[k] = 0
                    tsum[k] = 0
                    npos[k] = 0
                    if has_label:
                        first_label[k] = label[i]
                        mixed[k] = False
                        if majority:
                            for c in range(4):
                                class_counts[k, c] = 0
                    k += 1
                cnt[slot] += 1
                tsum[slot] += t[i] - t_ref
                if p[i] > 0:
                    npos[slot] += 1
                if has_label:
                    lab = label[i]
                    if lab != first_label[slot]:
                        mixed[slot] = True
                    if majority:
                        class_counts[slot, lab] += 1
            for j in range(k):
                grid[slot_pid[j]] = -1
            # raster order: LSD radix sort of the slots by pixel id (low 9 bits, then the rest)
            lo_hist[:] = 0
            for j in range(k):
                lo_hist[(slot_pid[j] & (_LO_SIZE - 1)) + 1] += 1
            for c in range(_LO_SIZE):
                lo_hist[c + 1] += lo_hist[c]
            for j in range(k):
                c = slot_pid[j] & (_LO_SIZE - 1)
                tmp[lo_hist[c]] = j
                lo_hist[c] += 1
            hi_hist[:] = 0
            for j in range(k):
                hi_hist[(slot_pid[j] >> _LO_BITS) + 1] += 1
            for c in range(num_hi):
                hi_hist[c + 1] += hi_hist[c]
            for j in range(k):
                slot = tmp[j]
                c = slot_pid[slot] >> _LO_BITS
                order[hi_hist[c]] = slot
                hi_hist[c] += 1
            # time normalisation: min-max of the per-pixel mean times, or the given window bounds
            if use_t_window:
                lo = np.float64(t_lo[b] - t_ref)
                span = np.float64(t_hi[b] - t_lo[b])
            else:
                lo = 1e300
                hi = -1e300
                for j in range(k):
                    m = tsum[j] / cnt[j]
                    if m < lo:
                        lo = m
                    if m > hi:
                        hi = m
                span = hi - lo
            for j in range(k):
                slot = order[j]
                pid = slot_pid[slot]
                c_all = cnt[slot]
                m = tsum[slot] / c_all
                r = row + j
                feat[r, 0] = (pid % width) * inv_w - 1.0
                feat[r, 1] = (pid // width) * inv_h - 1.0
                feat[r, 2] = 2.0 * (m - lo) / span - 1.0 if span > 0 else 0.0
                if normalized_counts:
                    feat[r, 3] = npos[slot] / c_all
                    feat[r, 4] = (c_all - npos[slot]) / c_all
                else:
                    feat[r, 3] = npos[slot]
                    feat[r, 4] = c_all - npos[slot]
                if has_label:
                    if majority:
                        best = NO_CLASS
                        for c in range(4):
                            if 2 * class_counts[slot, c] > c_all:
                                best = c
                        point_label[r] = best
                    else:
                        point_label[r] = NO_CLASS if mixed[slot] else first_label[slot]
        row += k
        offsets[b + 1] = row
    return feat[:row], point_label[:row], offsets


@njit(cache=True, nogil=True)
def ec_gather(feat, point_label, offsets, uniform, has_label):
    """Resample every window to ``M = uniform.shape[1]`` points: row ``floor(u * K)`` of its ``K`` points.

    Returns ``(points (B,M,5) float32, labels (B,M) uint8)``; an empty window gives zeros and label 3.
    """
    num_windows, m = uniform.shape
    points = np.zeros((num_windows, m, 5), np.float32)
    labels = np.full((num_windows, m) if has_label else (0, 0), NO_CLASS, np.uint8)
    for b in range(num_windows):
        base = offsets[b]
        k = offsets[b + 1] - base
        if k == 0:
            continue
        for j in range(m):
            i = np.int64(uniform[b, j] * k)
            if i >= k:
                i = k - 1
            r = base + i
            for c in range(5):
                points[b, j, c] = feat[r, c]
            if has_label:
                labels[b, j] = point_label[r]
    return points, labels
