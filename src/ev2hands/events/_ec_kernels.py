"""Numba kernels for the event cloud (private; the API is ``ev2hands.events.representations``).

Each window is aggregated without any full-sensor table: its events are put in raster order with a two-pass
LSD radix sort of packed ``(pixel id << 32) | event`` keys (two digits of at most ``ceil(bits/2)`` bits, all
in L1-sized scratch), and one linear scan folds each run of equal pixel ids into one point (count, ON count,
µs time sum, labels) kept in registers. Resampling draws ``u`` from NumPy's PCG64 stream reimplemented here
(bit-identical to ``Generator(PCG64).random()``), or from any other ``np.random.Generator`` through numba's
generator support, and writes straight into the ``(B, M, 5)`` output.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NO_CLASS = 3
_U32 = np.uint64(0xFFFFFFFF)
_S11 = np.uint64(11)
_S32 = np.uint64(32)
_S58 = np.uint64(58)
_S63 = np.uint64(63)
_S64 = np.uint64(64)
_MUL_HI = np.uint64(0x2360ED051FC65DA4)  # PCG64's 128-bit LCG multiplier
_MUL_LO = np.uint64(0x4385DF649FCCF645)
_TO_UNIT = 1.0 / 9007199254740992.0


def digit_bits(num_pixels: int) -> int:
    """Bits of the low radix digit for pixel ids ``0 .. num_pixels-1`` (the high digit gets the rest)."""
    return max(1, (int(num_pixels - 1).bit_length() + 1) // 2)


@njit(cache=True, nogil=True, inline="always")
def _mulhi64(a, b):
    a_lo = a & _U32
    a_hi = a >> _S32
    b_lo = b & _U32
    b_hi = b >> _S32
    lo_lo = a_lo * b_lo
    mid1 = a_hi * b_lo + (lo_lo >> _S32)
    mid2 = a_lo * b_hi + (mid1 & _U32)
    return a_hi * b_hi + (mid1 >> _S32) + (mid2 >> _S32)


@njit(cache=True, nogil=True, inline="always")
def _pcg64_step(s_hi, s_lo, inc_hi, inc_lo):
    """One PCG64 (XSL-RR 128/64) step: ``(new_hi, new_lo, uniform double in [0, 1))``."""
    lo = s_lo * _MUL_LO
    hi = _mulhi64(s_lo, _MUL_LO) + s_lo * _MUL_HI + s_hi * _MUL_LO
    new_lo = lo + inc_lo
    new_hi = hi + inc_hi
    if new_lo < lo:
        new_hi += np.uint64(1)
    xored = new_hi ^ new_lo
    rot = new_hi >> _S58
    out = (xored >> rot) | (xored << ((_S64 - rot) & _S63))
    return new_hi, new_lo, np.float64(out >> _S11) * _TO_UNIT


@njit(cache=True, nogil=True)
def pcg64_uniform(state, size):
    """``size`` doubles from the PCG64 ``state`` (uint64 [s_hi, s_lo, inc_hi, inc_lo], advanced in place)."""
    out = np.empty(size, np.float64)
    s_hi, s_lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    for j in range(size):
        s_hi, s_lo, out[j] = _pcg64_step(s_hi, s_lo, inc_hi, inc_lo)
    state[0] = s_hi
    state[1] = s_lo
    return out


@njit(cache=True, nogil=True)
def _scratch(longest, lo_bits, num_pixels):
    num_hi = ((num_pixels - 1) >> lo_bits) + 1
    return (
        np.empty(longest, np.uint64),  # keys
        np.empty(longest, np.uint64),  # radix temp
        np.empty((1 << lo_bits) + 1, np.int64),
        np.empty(num_hi + 1, np.int64),
        np.empty((longest, 4), np.int64),  # per pixel: events, ON events, µs time sum, labels disagree
        np.empty((longest, 4), np.int64),  # per pixel class histogram (label_rule="majority")
        np.empty(longest, np.int64),  # per pixel: one of its events
        np.empty(longest, np.float64),  # per pixel mean time (µs from the window's first event)
        np.empty(longest, np.uint8),  # per pixel last label
    )


@njit(cache=True, nogil=True)
def _window_points(
    x,
    y,
    t,
    p,
    label,
    has_label,
    majority,
    s,
    e,
    width,
    height,
    lo_bits,
    normalized_counts,
    use_t_window,
    t_lo,
    t_hi,
    scratch,
    feat,
    point_label,
):
    """Aggregate events ``[s, e)`` into ``feat[:K]`` (raster order, normalised) and ``point_label[:K]``.

    Returns K, or -1 when an event lies outside the ``width`` × ``height`` sensor.
    """
    keys, tmp, lo_hist, hi_hist, acc, classes, last, tmean, plab = scratch
    n = e - s
    if n <= 0:
        return 0
    lo_mask = (np.int64(1) << lo_bits) - 1
    num_lo = lo_hist.shape[0] - 1
    num_hi = hi_hist.shape[0] - 1
    lo_hist[:] = 0
    hi_hist[:] = 0
    for j in range(n):
        xi = np.int64(x[s + j])
        yi = np.int64(y[s + j])
        if xi < 0 or xi >= width or yi < 0 or yi >= height:
            return -1
        pid = yi * width + xi
        keys[j] = (np.uint64(pid) << _S32) | np.uint64(j)
        lo_hist[(pid & lo_mask) + 1] += 1
        hi_hist[(pid >> lo_bits) + 1] += 1
    for c in range(num_lo):
        lo_hist[c + 1] += lo_hist[c]
    for c in range(num_hi):
        hi_hist[c + 1] += hi_hist[c]
    for j in range(n):
        key = keys[j]
        c = np.int64(key >> _S32) & lo_mask
        tmp[lo_hist[c]] = key
        lo_hist[c] += 1
    for j in range(n):
        key = tmp[j]
        c = np.int64(key >> _S32) >> lo_bits
        keys[hi_hist[c]] = key
        hi_hist[c] += 1
    # runs of equal pixel ids → one slot each, branch-free (runs are short: a branch would mispredict);
    # the running sums live in registers and are stored to the run's slot after every event
    t_ref = t[s]
    k = -1
    prev_pid = np.int64(-1)
    prev_lab = np.uint8(0)
    c_all = np.int64(0)
    c_pos = np.int64(0)
    t_sum = np.int64(0)
    mixed = np.int64(0)
    n0 = np.int64(0)
    n1 = np.int64(0)
    n2 = np.int64(0)
    n3 = np.int64(0)
    for j in range(n):
        key = keys[j]
        pid = np.int64(key >> _S32)
        i = s + np.int64(key & _U32)
        new = np.int64(pid != prev_pid)
        keep = new - 1  # all ones within a run, 0 at its first event
        k += new
        prev_pid = pid
        c_all = (c_all & keep) + 1
        c_pos = (c_pos & keep) + np.int64(p[i] > 0)
        t_sum = (t_sum & keep) + (t[i] - t_ref)
        last[k] = i
        acc[k, 0] = c_all
        acc[k, 1] = c_pos
        acc[k, 2] = t_sum
        if has_label:
            lab = label[i]
            mixed = (mixed & keep) | (keep & np.int64(lab != prev_lab))
            prev_lab = lab
            acc[k, 3] = mixed
            plab[k] = lab
            if majority:
                n0 = (n0 & keep) + np.int64(lab == 0)
                n1 = (n1 & keep) + np.int64(lab == 1)
                n2 = (n2 & keep) + np.int64(lab == 2)
                n3 = (n3 & keep) + np.int64(lab == 3)
                classes[k, 0] = n0
                classes[k, 1] = n1
                classes[k, 2] = n2
                classes[k, 3] = n3
    k += 1
    sx = 2.0 / width
    sy = 2.0 / height
    lo_mean = np.inf
    hi_mean = -np.inf
    for j in range(k):
        c_all = acc[j, 0]
        c_pos = acc[j, 1]
        m = acc[j, 2] / c_all
        tmean[j] = m
        lo_mean = min(lo_mean, m)
        hi_mean = max(hi_mean, m)
        i = last[j]
        feat[j, 0] = x[i] * sx - 1.0
        feat[j, 1] = y[i] * sy - 1.0
        if normalized_counts:
            feat[j, 3] = c_pos / c_all
            feat[j, 4] = (c_all - c_pos) / c_all
        else:
            feat[j, 3] = c_pos
            feat[j, 4] = c_all - c_pos
        if has_label:
            if majority:
                best = NO_CLASS
                for c in range(4):
                    if 2 * classes[j, c] > c_all:
                        best = c
                point_label[j] = best
            else:
                point_label[j] = NO_CLASS if acc[j, 3] else plab[j]
    if use_t_window:
        lo = np.float64(t_lo - t_ref)
        span = np.float64(t_hi - t_lo)
    else:
        lo = lo_mean
        span = hi_mean - lo_mean
    t_scale = 2.0 / span if span > 0 else 0.0
    t_shift = -1.0 if span > 0 else 0.0
    for j in range(k):
        feat[j, 2] = (tmean[j] - lo) * t_scale + t_shift
    return k


@njit(cache=True, nogil=True)
def ec_ragged(
    x,
    y,
    t,
    p,
    label,
    has_label,
    majority,
    starts,
    ends,
    width,
    height,
    lo_bits,
    normalized_counts,
    use_t_window,
    t_lo,
    t_hi,
):
    """Every window's active pixels: ``(feat (R,5) float32, point_label (R,) uint8, offsets (B+1,), bad)``.

    Rows ``offsets[b]:offsets[b+1]`` are window ``b``'s pixels in raster order; ``bad`` is -1, or the first
    window with an event outside the sensor (the other outputs are then incomplete).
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
    sc = _scratch(longest, lo_bits, width * height)
    row = 0
    for b in range(num_windows):
        k = _window_points(
            x,
            y,
            t,
            p,
            label,
            has_label,
            majority,
            starts[b],
            ends[b],
            width,
            height,
            lo_bits,
            normalized_counts,
            use_t_window,
            t_lo[b],
            t_hi[b],
            sc,
            feat[row:],
            point_label[row:] if has_label else point_label,
        )
        if k < 0:
            return feat[:0], point_label[:0], offsets, b
        row += k
        offsets[b + 1] = row
    return feat[:row], point_label[:row], offsets, -1


@njit(cache=True, nogil=True)
def _sampled(
    x,
    y,
    t,
    p,
    label,
    has_label,
    majority,
    starts,
    ends,
    width,
    height,
    lo_bits,
    normalized_counts,
    use_t_window,
    t_lo,
    t_hi,
    num_points,
    pcg_state,
    rng,
):
    num_windows = starts.shape[0]
    longest = 0
    for b in range(num_windows):
        longest = max(longest, ends[b] - starts[b])
    points = np.empty((num_windows, num_points, 5), np.float32)
    labels = np.empty((num_windows, num_points) if has_label else (0, 0), np.uint8)
    num_active = np.zeros(num_windows, np.int64)
    sc = _scratch(longest, lo_bits, width * height)
    feat = np.empty((longest, 5), np.float32)
    point_label = np.empty(longest if has_label else 0, np.uint8)
    s_hi = pcg_state[0]
    s_lo = pcg_state[1]
    inc_hi = pcg_state[2]
    inc_lo = pcg_state[3]
    for b in range(num_windows):
        k = _window_points(
            x,
            y,
            t,
            p,
            label,
            has_label,
            majority,
            starts[b],
            ends[b],
            width,
            height,
            lo_bits,
            normalized_counts,
            use_t_window,
            t_lo[b],
            t_hi[b],
            sc,
            feat,
            point_label,
        )
        if k < 0:
            return points, labels, num_active, b
        num_active[b] = k
        out = points[b]
        if k == 0:
            out[:, :] = 0.0
            if has_label:
                labels[b, :] = NO_CLASS
        for j in range(num_points):
            if rng is None:
                s_hi, s_lo, u = _pcg64_step(s_hi, s_lo, inc_hi, inc_lo)
            else:
                u = rng.random()
            if k == 0:
                continue  # keep window b on row b of the random stream
            i = np.int64(u * k)
            if i >= k:
                i = k - 1
            out[j, 0] = feat[i, 0]
            out[j, 1] = feat[i, 1]
            out[j, 2] = feat[i, 2]
            out[j, 3] = feat[i, 3]
            out[j, 4] = feat[i, 4]
            if has_label:
                labels[b, j] = point_label[i]
    pcg_state[0] = s_hi
    pcg_state[1] = s_lo
    return points, labels, num_active, -1


@njit(cache=True, nogil=True)
def ec_sampled_pcg(
    x,
    y,
    t,
    p,
    label,
    has_label,
    majority,
    starts,
    ends,
    width,
    height,
    lo_bits,
    normalized_counts,
    use_t_window,
    t_lo,
    t_hi,
    num_points,
    pcg_state,
):
    """Every window resampled to ``num_points`` rows ``floor(u*K)``, ``u`` from the PCG64 ``pcg_state``.

    ``pcg_state`` = uint64 ``[state_hi, state_lo, inc_hi, inc_lo]`` of a NumPy ``PCG64`` (advanced in place
    by ``B*M`` draws, exactly as ``Generator.random((B, M))``). Returns ``(points (B,M,5) float32, labels
    (B,M) uint8, num_active (B,) int64, bad)``; an empty window gives zeros and label 3 and still consumes
    its ``M`` draws, so window ``b`` always uses draws ``b*M .. b*M + M - 1``. ``bad`` as in
    :func:`ec_ragged`.
    """
    return _sampled(
        x,
        y,
        t,
        p,
        label,
        has_label,
        majority,
        starts,
        ends,
        width,
        height,
        lo_bits,
        normalized_counts,
        use_t_window,
        t_lo,
        t_hi,
        num_points,
        pcg_state,
        None,
    )


@njit(cache=True, nogil=True)
def ec_sampled_rng(
    x,
    y,
    t,
    p,
    label,
    has_label,
    majority,
    starts,
    ends,
    width,
    height,
    lo_bits,
    normalized_counts,
    use_t_window,
    t_lo,
    t_hi,
    num_points,
    rng,
):
    """As :func:`ec_sampled_pcg`, with ``u`` from ``rng.random()`` (any ``np.random.Generator``)."""
    return _sampled(
        x,
        y,
        t,
        p,
        label,
        has_label,
        majority,
        starts,
        ends,
        width,
        height,
        lo_bits,
        normalized_counts,
        use_t_window,
        t_lo,
        t_hi,
        num_points,
        np.zeros(4, np.uint64),
        rng,
    )
