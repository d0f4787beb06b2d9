"""ESIM-style event simulator on log-intensity frames (numba kernel + numpy reference).

Model (per pixel, see ``docs/event_simulator.md``):

* The reference level ``r`` is initialised from the first frame; the first frame emits no events.
* For consecutive frames ``(t0, L0) → (t1, L1)`` the polarity is **the sign of ``L1 − L0``** (ESIM,
  ``rpg_esim``), not the sign of ``L1 − r`` (``esim_torch``). Levels ``c = r ± k·C`` are crossed while they
  lie in ``(L0, L1]`` (ON) or ``[L1, L0)`` (OFF); each crossing is one event stamped by linear interpolation
  ``t = t0 + (c − L0)(t1 − t0)/(L1 − L0)`` (float64, rounded half up to integer µs, clamped to
  ``[t0 + 1, t1]``), and ``r`` moves to ``c``. Several events per pixel and frame pair are normal.
* Refractory period: an event less than ``refractory_us`` after the pixel's last emitted event is dropped,
  **but the reference still moves** (as in ESIM).
* Threshold mismatch: ``C±`` per pixel ``= max(0.01, C± + σ·N(0, 1))``, a fixed pattern drawn once from
  ``seed`` (v2e style; independent draws for ON and OFF).
* Shot noise (``shot_noise_hz`` per pixel, ON/OFF with equal probability) and leak events
  (``leak_hz`` per pixel, ON) are Poisson processes, uniform in time over each frame interval. They bypass
  the refractory filter and do not move the reference (a leak drift of one ON step followed by its ON
  event leaves the reference where it was).
* Labels: an event at ``t`` in ``(t0, t1]`` gets its pixel's label from the frame nearer in time
  (``t0``'s map if ``2 (t − t0) <= t1 − t0``, else ``t1``'s).

Output: a structured array ``x`` uint16, ``y`` uint16, ``t`` int64 µs, ``p`` int8 (±1) and, with labels,
``label`` uint8, sorted by ``t`` (stable; ties ordered by pixel index ``y·W + x``, then signal before noise).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ev2hands.synth.sensor.noise import (
    draw_hot_pixels,
    flicker_log_gain,
    flicker_upsample,
    lowpass_frames,
    refractory_filter,
)

__all__ = [
    "EVENT_DTYPE",
    "LABELED_EVENT_DTYPE",
    "MIN_THRESHOLD",
    "EventSimulator",
    "draw_thresholds",
    "simulate_events",
    "simulate_events_reference",
]

EVENT_DTYPE = np.dtype([("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.int8)])
LABELED_EVENT_DTYPE = np.dtype(
    [("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.int8), ("label", np.uint8)]
)
MIN_THRESHOLD = 0.01
"""Lower clamp of per-pixel contrast thresholds (log units)."""
MAX_REFRACTORY_US = 100_000
"""Longest accepted refractory period (µs)."""

_NO_EVENT = np.iinfo(np.int64).min


def draw_thresholds(
    height: int, width: int, threshold_pos: float, threshold_neg: float, threshold_sigma: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel contrast thresholds ``(H·W,)`` float64 for ON and OFF (fixed pattern, clamped ≥ 0.01).

    With ``threshold_sigma == 0`` both are constant maps equal to the nominal thresholds.
    """
    npix = height * width
    if threshold_sigma == 0.0:
        return np.full(npix, float(threshold_pos)), np.full(npix, float(threshold_neg))
    rng = np.random.default_rng([int(seed), 0])
    c_pos = np.maximum(MIN_THRESHOLD, threshold_pos + threshold_sigma * rng.standard_normal(npix))
    c_neg = np.maximum(MIN_THRESHOLD, threshold_neg + threshold_sigma * rng.standard_normal(npix))
    return c_pos, c_neg


@njit(cache=True)
def _grow_scratch(xs, ys, offs, ps, labs, n, capacity):  # type: ignore[no-untyped-def]
    new_x = np.empty(capacity, dtype=np.uint16)
    new_y = np.empty(capacity, dtype=np.uint16)
    new_off = np.empty(capacity, dtype=np.int64)
    new_p = np.empty(capacity, dtype=np.int8)
    new_lab = np.empty(capacity, dtype=np.uint8)
    new_x[:n] = xs[:n]
    new_y[:n] = ys[:n]
    new_off[:n] = offs[:n]
    new_p[:n] = ps[:n]
    new_lab[:n] = labs[:n]
    return new_x, new_y, new_off, new_p, new_lab


@njit(cache=True, error_model="numpy")
def _pair_signal(
    l0_frame,
    l1_frame,
    width,
    t0,
    dt,
    reference,
    last_t,
    c_pos,
    c_neg,
    per_pixel,
    refractory_us,
    labels_before,
    labels_after,
    use_labels,
    xs,
    ys,
    offs,
    ps,
    labs,
    pixel_start,
    n,
):  # type: ignore[no-untyped-def]
    """Signal events of one frame pair, in pixel order, from pixel ``pixel_start`` on, into the scratch
    arrays at ``n``. Stops before a pixel whose events might not fit: returns ``(n, next_pixel)``.
    """
    npix = l1_frame.shape[0]
    capacity = xs.shape[0]
    dtf = float(dt)
    step_pos = c_pos[0]
    step_neg = c_neg[0]
    y = pixel_start // width
    x = pixel_start - y * width - 1
    for i in range(pixel_start, npix):
        x += 1
        if x == width:
            x = 0
            y += 1
        l0 = float(l0_frame[i])
        l1 = float(l1_frame[i])
        if l1 == l0:
            continue
        d = l1 - l0
        r = reference[i]
        if d > 0.0:
            step = c_pos[i] if per_pixel else step_pos
            pol = 1
            c = r + step
            if c > l1 or c <= l0:
                continue
            if n + (l1 - c) / step + 2.0 > capacity:
                return n, i
        else:
            step = -(c_neg[i] if per_pixel else step_neg)
            pol = -1
            c = r + step
            if c < l1 or c >= l0:
                continue
            if n + (l1 - c) / step + 2.0 > capacity:
                return n, i
        while True:
            off = np.int64(np.floor((c - l0) * dtf / d + 0.5))
            if off < 1:
                off = 1
            elif off > dt:
                off = dt
            te = t0 + off
            last = last_t[i]
            if last == _NO_EVENT or te - last >= refractory_us:
                xs[n] = x
                ys[n] = y
                offs[n] = off
                ps[n] = pol
                if use_labels:
                    labs[n] = labels_before[i] if 2 * off <= dt else labels_after[i]
                n += 1
                last_t[i] = te
            r = c
            c = r + step
            if (c > l1 or c <= l0) if pol > 0 else (c < l1 or c >= l0):
                break
        reference[i] = r
    return n, npix


@njit(cache=True)
def _simulate_pair(
    l0_frame,
    l1_frame,
    width,
    t0,
    dt,
    reference,
    last_t,
    c_pos,
    c_neg,
    per_pixel,
    refractory_us,
    labels_before,
    labels_after,
    use_labels,
    scratch,
):  # type: ignore[no-untyped-def]
    """All signal events of one frame pair into ``scratch`` (grown as needed): ``(count, scratch)``."""
    xs, ys, offs, ps, labs = scratch
    npix = l1_frame.shape[0]
    n = 0
    pixel = 0
    while True:
        n, pixel = _pair_signal(
            l0_frame,
            l1_frame,
            width,
            t0,
            dt,
            reference,
            last_t,
            c_pos,
            c_neg,
            per_pixel,
            refractory_us,
            labels_before,
            labels_after,
            use_labels,
            xs,
            ys,
            offs,
            ps,
            labs,
            pixel,
            n,
        )
        if pixel == npix:
            break
        l0 = float(l0_frame[pixel])
        l1 = float(l1_frame[pixel])
        bound = abs(l1 - l0) / min(c_pos[pixel if per_pixel else 0], c_neg[pixel if per_pixel else 0])
        xs, ys, offs, ps, labs = _grow_scratch(xs, ys, offs, ps, labs, n, 2 * xs.shape[0] + int(bound) + 4096)
    return n, (xs, ys, offs, ps, labs)


@njit(cache=True)
def _emit_pair(
    scratch,
    count,
    t0,
    dt,
    width,
    noise_x,
    noise_y,
    noise_t,
    noise_p,
    noise_lo,
    noise_hi,
    labels_before,
    labels_after,
    use_labels,
    bins,
    order,
    out_x,
    out_y,
    out_t,
    out_p,
    out_lab,
    n_out,
    noise_label,
):  # type: ignore[no-untyped-def]
    """Sort one pair's signal events by t (stable) and merge its noise events (sorted by t, then pixel).

    Ties: signal before noise at the same (t, pixel). Writes to ``out_*[n_out:]``; returns (n_out, bins,
    order) with the work buffers possibly grown.
    """
    xs, ys, offs, ps, labs = scratch
    if order.shape[0] < count:
        order = np.empty(2 * count + 1024, dtype=np.int64)
    if count > 1 and dt <= 8 * count + 65536:
        if bins.shape[0] < dt + 2:
            bins = np.empty(dt + 2 + 1024, dtype=np.int64)
        for b in range(dt + 2):
            bins[b] = 0
        for i in range(count):
            bins[offs[i] + 1] += 1
        for b in range(1, dt + 2):
            bins[b] += bins[b - 1]
        for i in range(count):
            off = offs[i]
            order[bins[off]] = i
            bins[off] += 1
    elif count > 1:
        order[:count] = np.argsort(offs[:count], kind="mergesort")
    elif count == 1:
        order[0] = 0
    n = n_out
    j = noise_lo
    for s in range(count):
        i = order[s]
        te = t0 + offs[i]
        pix = np.int64(ys[i]) * width + xs[i]
        while j < noise_hi and (
            noise_t[j] < te or (noise_t[j] == te and np.int64(noise_y[j]) * width + noise_x[j] < pix)
        ):
            n = _emit_noise(
                j,
                t0,
                dt,
                width,
                noise_x,
                noise_y,
                noise_t,
                noise_p,
                labels_before,
                labels_after,
                use_labels,
                out_x,
                out_y,
                out_t,
                out_p,
                out_lab,
                n,
                noise_label,
            )
            j += 1
        out_x[n] = xs[i]
        out_y[n] = ys[i]
        out_t[n] = te
        out_p[n] = ps[i]
        if use_labels:
            out_lab[n] = labs[i]
        n += 1
    while j < noise_hi:
        n = _emit_noise(
            j,
            t0,
            dt,
            width,
            noise_x,
            noise_y,
            noise_t,
            noise_p,
            labels_before,
            labels_after,
            use_labels,
            out_x,
            out_y,
            out_t,
            out_p,
            out_lab,
            n,
            noise_label,
        )
        j += 1
    return n, bins, order


@njit(cache=True, inline="always")
def _emit_noise(
    j,
    t0,
    dt,
    width,
    noise_x,
    noise_y,
    noise_t,
    noise_p,
    labels_before,
    labels_after,
    use_labels,
    out_x,
    out_y,
    out_t,
    out_p,
    out_lab,
    n,
    noise_label,
):  # type: ignore[no-untyped-def]
    out_x[n] = noise_x[j]
    out_y[n] = noise_y[j]
    out_t[n] = noise_t[j]
    out_p[n] = noise_p[j]
    if use_labels and noise_label >= 0:
        out_lab[n] = noise_label
    elif use_labels:
        pix = np.int64(noise_y[j]) * width + noise_x[j]
        out_lab[n] = labels_before[pix] if 2 * (noise_t[j] - t0) <= dt else labels_after[pix]
    return n + 1


@njit(cache=True)
def _esim_kernel(
    frames,
    t_us,
    k_start,
    prev,
    t_prev,
    reference,
    last_t,
    c_pos,
    c_neg,
    per_pixel,
    refractory_us,
    labels,
    prev_labels,
    use_labels,
    width,
    noise_x,
    noise_y,
    noise_t,
    noise_p,
    noise_start,
    scratch,
    bins,
    order,
    out_x,
    out_y,
    out_t,
    out_p,
    out_lab,
    n_out,
    noise_label,
):  # type: ignore[no-untyped-def]
    """Simulate frame pairs ``k_start..K-1`` straight into the output fields ``out_*`` (from ``n_out`` on).

    frames (K, N) float, t_us (K,) int64; ``prev`` (N,) is the frame before frames[0], at ``t_prev``.
    Updates ``reference`` and ``last_t`` in place (not ``prev`` / ``prev_labels``: the caller does that).
    Stops early when the output is full: returns ``(k, pending, n_out, scratch, bins, order)`` where pair
    ``k`` has been simulated into ``scratch`` (``pending`` signal events) but not written; ``k == K`` when
    all pairs were written.
    """
    num_pairs = frames.shape[0]
    for k in range(k_start, num_pairs):
        t0 = t_prev if k == 0 else t_us[k - 1]
        dt = t_us[k] - t0
        lab_before = prev_labels if (k == 0 or not use_labels) else labels[k - 1]
        lab_after = labels[k] if use_labels else prev_labels
        if k == 0:
            count, scratch = _simulate_pair(
                prev,
                frames[0],
                width,
                t0,
                dt,
                reference,
                last_t,
                c_pos,
                c_neg,
                per_pixel,
                refractory_us,
                lab_before,
                lab_after,
                use_labels,
                scratch,
            )
        else:
            count, scratch = _simulate_pair(
                frames[k - 1],
                frames[k],
                width,
                t0,
                dt,
                reference,
                last_t,
                c_pos,
                c_neg,
                per_pixel,
                refractory_us,
                lab_before,
                lab_after,
                use_labels,
                scratch,
            )
        if n_out + count + noise_start[k + 1] - noise_start[k] > out_t.shape[0]:
            return k, count, n_out, scratch, bins, order
        n_out, bins, order = _emit_pair(
            scratch,
            count,
            t0,
            dt,
            width,
            noise_x,
            noise_y,
            noise_t,
            noise_p,
            noise_start[k],
            noise_start[k + 1],
            lab_before,
            lab_after,
            use_labels,
            bins,
            order,
            out_x,
            out_y,
            out_t,
            out_p,
            out_lab,
            n_out,
            noise_label,
        )
    return num_pairs, 0, n_out, scratch, bins, order


def _noise_for_pair(
    rng: np.random.Generator,
    npix: int,
    t0: int,
    t1: int,
    shot_noise_hz: float,
    leak_hz: float,
    hot_pixels: np.ndarray | None = None,
    hot_rates: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shot + leak (+ hot-pixel) events of one frame interval (t0, t1]: (pix int64, t int64, p int8)."""
    dt = t1 - t0
    seconds = dt * 1e-6
    pix, times, pols = [], [], []
    if shot_noise_hz > 0.0:
        count = int(rng.poisson(shot_noise_hz * npix * seconds))
        pix.append(rng.integers(0, npix, count))
        times.append(t0 + rng.integers(1, dt + 1, count))
        pols.append((2 * rng.integers(0, 2, count) - 1).astype(np.int8))
    if leak_hz > 0.0:
        count = int(rng.poisson(leak_hz * npix * seconds))
        pix.append(rng.integers(0, npix, count))
        times.append(t0 + rng.integers(1, dt + 1, count))
        pols.append(np.ones(count, dtype=np.int8))
    if hot_pixels is not None and hot_pixels.size:
        counts = rng.poisson(hot_rates * seconds)
        count = int(counts.sum())
        pix.append(np.repeat(hot_pixels, counts))
        times.append(t0 + rng.integers(1, dt + 1, count))
        pols.append((2 * rng.integers(0, 2, count) - 1).astype(np.int8))
    if not pix:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int8)
    return np.concatenate(pix), np.concatenate(times), np.concatenate(pols)


def _pack(pix: np.ndarray, t: np.ndarray, p: np.ndarray, lab: np.ndarray | None, width: int) -> np.ndarray:
    out = np.empty(len(t), dtype=EVENT_DTYPE if lab is None else LABELED_EVENT_DTYPE)
    out["x"] = pix % width
    out["y"] = pix // width
    out["t"] = t
    out["p"] = p
    if lab is not None:
        out["label"] = lab
    return out


def _check_params(
    threshold_pos: float,
    threshold_neg: float,
    refractory_us: int,
    threshold_sigma: float,
    shot_noise_hz: float,
    leak_hz: float,
) -> None:
    for name, value in (("threshold_pos", threshold_pos), ("threshold_neg", threshold_neg)):
        if not (np.isfinite(value) and value >= MIN_THRESHOLD):
            raise ValueError(f"'{name}' must be a finite contrast threshold >= {MIN_THRESHOLD}, got {value}")
    for name, value in (
        ("threshold_sigma", threshold_sigma),
        ("shot_noise_hz", shot_noise_hz),
        ("leak_hz", leak_hz),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"'{name}' must be finite and >= 0, got {value}")
    if int(refractory_us) != refractory_us or refractory_us < 0:
        raise ValueError(f"'refractory_us' must be a non-negative integer (µs), got {refractory_us}")
    if refractory_us > MAX_REFRACTORY_US:
        raise ValueError(
            f"'refractory_us' = {refractory_us} µs is longer than {MAX_REFRACTORY_US} µs: a pixel could fire "
            "at most a few events per second (DVS refractory periods are 0.01-10 ms)"
        )


def _check_sensor_params(
    cutoff_hz: float,
    cutoff_min_fraction: float,
    flicker_hz: float,
    flicker_depth: float,
    hot_pixel_fraction: float,
    hot_pixel_rate_hz: float,
    noise_label: int | None,
    log_eps: float,
) -> None:
    for name, value in (
        ("cutoff_hz", cutoff_hz),
        ("flicker_hz", flicker_hz),
        ("hot_pixel_rate_hz", hot_pixel_rate_hz),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"'{name}' must be finite and >= 0 (Hz), got {value}")
    if not (np.isfinite(cutoff_min_fraction) and 0 < cutoff_min_fraction <= 1):
        raise ValueError(f"'cutoff_min_fraction' must lie in (0, 1], got {cutoff_min_fraction}")
    if not (np.isfinite(flicker_depth) and 0 <= flicker_depth < 1):
        raise ValueError(f"'flicker_depth' must lie in [0, 1) (modulation depth), got {flicker_depth}")
    if not (np.isfinite(hot_pixel_fraction) and 0 <= hot_pixel_fraction <= 1):
        raise ValueError(
            f"'hot_pixel_fraction' must lie in [0, 1] (share of pixels), got {hot_pixel_fraction}"
        )
    if noise_label is not None and not (int(noise_label) == noise_label and 0 <= noise_label <= 255):
        raise ValueError(f"'noise_label' must be None or a uint8 class id, got {noise_label}")
    if not (np.isfinite(log_eps) and log_eps > 0):
        raise ValueError(f"'log_eps' must be finite and > 0, got {log_eps}")


class EventSimulator:
    """Stateful, incremental ESIM simulator for an ``H × W`` sensor (memory bounded by one frame).

    Usage: ``sim.reset(L0, t0)``, then ``events = sim.step(L1, t1)`` (or ``step_many``) for each new frame;
    the events of interval ``(t_prev, t]`` come back sorted by time. Label maps, if given at ``reset``,
    must be given with every later frame and add a ``label`` field. Parameters as in :func:`simulate_events`,
    plus the sensor model (keyword-only; all off by default, which is the plain ESIM):

    * ``cutoff_hz`` (Hz, 0 = off) and ``cutoff_min_fraction``: photoreceptor low-pass bandwidth at full
      intensity and the lowest intensity fraction it scales down to (dim pixels respond slower).
    * ``flicker_hz`` (Hz; 100/120 for 50/60 Hz mains), ``flicker_depth`` (0..1), ``flicker_phase`` (rad).
    * ``hot_pixel_fraction`` (share of pixels) and ``hot_pixel_rate_hz`` (median rate, Hz).
    * ``refractory_noise``: the refractory period also applies to noise events (and to signal events after
      them).
    * ``noise_label``: label of shot/leak/hot-pixel events (None: the pixel's label map; 3 = "no class").
    * ``log_eps``: ε of the frames' ``log(I + ε)`` (to recover ``I`` for the bandwidth).
    """

    def __init__(
        self,
        height: int,
        width: int,
        threshold_pos: float = 0.4,
        threshold_neg: float = 0.4,
        refractory_us: int = 0,
        threshold_sigma: float = 0.0,
        shot_noise_hz: float = 0.0,
        leak_hz: float = 0.0,
        seed: int = 0,
        *,
        cutoff_hz: float = 0.0,
        cutoff_min_fraction: float = 0.05,
        flicker_hz: float = 0.0,
        flicker_depth: float = 0.0,
        flicker_phase: float = 0.0,
        hot_pixel_fraction: float = 0.0,
        hot_pixel_rate_hz: float = 0.0,
        refractory_noise: bool = False,
        noise_label: int | None = None,
        log_eps: float = 1e-4,
    ) -> None:
        if int(height) != height or int(width) != width or height <= 0 or width <= 0:
            raise ValueError(
                f"EventSimulator: 'height'/'width' must be positive integers, got {height}x{width}"
            )
        _check_params(threshold_pos, threshold_neg, refractory_us, threshold_sigma, shot_noise_hz, leak_hz)
        _check_sensor_params(
            cutoff_hz,
            cutoff_min_fraction,
            flicker_hz,
            flicker_depth,
            hot_pixel_fraction,
            hot_pixel_rate_hz,
            noise_label,
            log_eps,
        )
        self.height, self.width = int(height), int(width)
        self.threshold_pos, self.threshold_neg = float(threshold_pos), float(threshold_neg)
        self.refractory_us = int(refractory_us)
        self.threshold_sigma = float(threshold_sigma)
        self.shot_noise_hz, self.leak_hz = float(shot_noise_hz), float(leak_hz)
        self.seed = int(seed)
        self.c_pos, self.c_neg = draw_thresholds(
            self.height, self.width, self.threshold_pos, self.threshold_neg, self.threshold_sigma, self.seed
        )
        self.cutoff_hz, self.cutoff_min_fraction = float(cutoff_hz), float(cutoff_min_fraction)
        self.flicker_hz, self.flicker_depth = float(flicker_hz), float(flicker_depth)
        self.flicker_phase = float(flicker_phase)
        self.refractory_noise = bool(refractory_noise)
        self.noise_label = None if noise_label is None else int(noise_label)
        self._noise_label = -1 if noise_label is None else int(noise_label)
        self.log_eps = float(log_eps)
        self.hot_pixels, self.hot_rates = draw_hot_pixels(
            self.height * self.width, float(hot_pixel_fraction), float(hot_pixel_rate_hz), self.seed
        )
        self._flicker = self.flicker_hz > 0.0 and self.flicker_depth > 0.0
        self._lowpass = self.cutoff_hz > 0.0
        self._per_pixel = self.threshold_sigma > 0.0
        self._noise = self.shot_noise_hz > 0.0 or self.leak_hz > 0.0 or self.hot_pixels.size > 0
        self._post_refractory = self.refractory_noise and self._noise and self.refractory_us > 0
        self._events_per_pair = 4096.0
        self._scratch = (
            np.empty(4096, np.uint16),
            np.empty(4096, np.uint16),
            np.empty(4096, np.int64),
            np.empty(4096, np.int8),
            np.empty(4096, np.uint8),
        )
        self._bins = np.empty(0, dtype=np.int64)
        self._order = np.empty(0, dtype=np.int64)
        self._no_labels = np.zeros(1, dtype=np.uint8)
        self._no_label_maps = np.zeros((1, 1), dtype=np.uint8)
        self._no_noise = (
            np.zeros(0, np.uint16),
            np.zeros(0, np.uint16),
            np.zeros(0, np.int64),
            np.zeros(0, np.int8),
        )
        self._prev: np.ndarray | None = None
        self._prev_raw: np.ndarray | None = None
        self._lp_state = np.zeros(0)
        self._last_any = np.zeros(0, dtype=np.int64)
        self._t_prev = 0
        self._reference = np.zeros(0)
        self._last_t = np.zeros(0, dtype=np.int64)
        self._prev_labels: np.ndarray | None = None
        self._rng = np.random.default_rng([self.seed, 1])

    @property
    def time_us(self) -> int:
        """Timestamp of the last frame fed (µs)."""
        self._require_reset()
        return self._t_prev

    @property
    def reference(self) -> np.ndarray:
        """Copy of the per-pixel reference levels ``(H, W)`` float64."""
        self._require_reset()
        return self._reference.reshape(self.height, self.width).copy()

    @property
    def with_labels(self) -> bool:
        return self._prev_labels is not None

    def _require_reset(self) -> None:
        if self._prev is None:
            raise ValueError("EventSimulator: call reset(log_frame, t_us) before step()")

    def _check_frames(self, frames: np.ndarray, name: str) -> np.ndarray:
        arr = np.asarray(frames)
        if arr.ndim != 3 or arr.shape[1:] != (self.height, self.width):
            raise ValueError(f"'{name}' must have shape (T, {self.height}, {self.width}), got {arr.shape}")
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"'{name}' must be a float array of log intensities, got dtype {arr.dtype}")
        if arr.dtype not in (np.float32, np.float64):
            arr = arr.astype(np.float64)
        # any NaN/inf makes the sum non-finite; only then (or on overflow) look at every value
        if arr.size and not np.isfinite(np.sum(arr)) and not np.all(np.isfinite(arr)):
            raise ValueError(f"'{name}' contains NaN or inf")
        return np.ascontiguousarray(arr).reshape(arr.shape[0], self.height * self.width)

    def _check_labels(self, labels: np.ndarray | None, count: int) -> np.ndarray | None:
        if labels is None:
            return None
        lab = np.asarray(labels)
        if lab.shape != (count, self.height, self.width):
            raise ValueError(
                f"'labels' must have shape ({count}, {self.height}, {self.width}), got {lab.shape}"
            )
        if lab.dtype != np.uint8:
            if not np.issubdtype(lab.dtype, np.integer) or lab.min() < 0 or lab.max() > 255:
                raise ValueError(f"'labels' must be uint8 class ids, got dtype {lab.dtype}")
            lab = lab.astype(np.uint8)
        return np.ascontiguousarray(lab).reshape(count, -1)

    def reset(
        self,
        log_frame: np.ndarray,
        t_us: int,
        labels: np.ndarray | None = None,
        reference: np.ndarray | None = None,
    ) -> None:
        """Start a sequence: the reference levels become ``log_frame`` ``(H, W)`` (or ``reference`` if given).

        No events are emitted for this frame. ``labels`` ``(H, W)`` uint8 switches label output on.
        The threshold pattern is kept; the noise random stream restarts from ``seed``.
        """
        frame = self._check_frames(np.asarray(log_frame)[None], "log_frame")[0]
        self._prev_raw = frame.astype(np.float64)
        self._prev = self._prev_raw.copy()
        if self._flicker:
            self._prev += flicker_log_gain(
                np.int64(t_us), self.flicker_hz, self.flicker_depth, self.flicker_phase
            )
        self._lp_state = self._prev.copy()
        self._last_any = np.full(self.height * self.width, _NO_EVENT, dtype=np.int64)
        if reference is None:
            self._reference = self._prev.copy()
        else:
            ref = self._check_frames(np.asarray(reference)[None], "reference")[0]
            self._reference = ref.astype(np.float64)
        self._t_prev = int(t_us)
        self._last_t = np.full(self.height * self.width, _NO_EVENT, dtype=np.int64)
        lab = self._check_labels(None if labels is None else np.asarray(labels)[None], 1)
        self._prev_labels = None if lab is None else lab[0].copy()
        self._rng = np.random.default_rng([self.seed, 1])

    def step(self, log_frame: np.ndarray, t_us: int, labels: np.ndarray | None = None) -> np.ndarray:
        """Feed one frame ``(H, W)`` at ``t_us``; returns the events in ``(previous t, t_us]``."""
        return self.step_many(
            np.asarray(log_frame)[None],
            np.asarray([t_us]),
            None if labels is None else np.asarray(labels)[None],
        )

    def step_many(
        self, log_frames: np.ndarray, t_us: np.ndarray, labels: np.ndarray | None = None
    ) -> np.ndarray:
        """Feed frames ``(K, H, W)`` at strictly increasing ``t_us`` ``(K,)``; returns their events."""
        self._require_reset()
        frames = self._check_frames(log_frames, "log_intensity")
        times = np.asarray(t_us)
        if times.shape != (frames.shape[0],) or not np.issubdtype(times.dtype, np.integer):
            raise ValueError(
                f"'t_us' must be an integer array of shape ({frames.shape[0]},), got "
                f"{times.shape} {times.dtype}"
            )
        times = times.astype(np.int64)
        if len(times) == 0:
            return self._empty()
        if times[0] <= self._t_prev or np.any(np.diff(times) <= 0):
            raise ValueError(
                f"'t_us' must be strictly increasing and after the previous frame "
                f"({self._t_prev} µs), got {times[:5].tolist()}..."
            )
        lab = self._check_labels(labels, frames.shape[0])
        if (lab is None) != (self._prev_labels is None):
            raise ValueError("'labels' must be given with every frame if and only if given at reset()")
        if not (self._flicker or self._lowpass or self._post_refractory):
            return self._simulate(frames, times, lab)
        raw_last = frames[-1].astype(np.float64)
        if self._flicker:
            frames, times, lab = flicker_upsample(
                self._prev_raw,
                self._t_prev,
                frames,
                times,
                lab,
                self._prev_labels,
                self.flicker_hz,
                self.flicker_depth,
                self.flicker_phase,
            )
        if self._lowpass:
            frames = lowpass_frames(
                frames,
                times,
                self._lp_state,
                self._t_prev,
                self.cutoff_hz,
                self.cutoff_min_fraction,
                self.log_eps,
            )
        self._prev_raw = raw_last
        events = self._simulate(frames, times, lab)
        if self._post_refractory:
            events = refractory_filter(events, self.width, self.refractory_us, self._last_any)
        return events

    def _empty(self) -> np.ndarray:
        return np.zeros(0, dtype=LABELED_EVENT_DTYPE if self.with_labels else EVENT_DTYPE)

    def _draw_noise(self, times: np.ndarray) -> tuple[np.ndarray, ...]:
        """Shot + leak events of each interval, sorted by (t, pixel): (x, y, t, p, start (K+1,))."""
        npix = self.height * self.width
        parts_pix, parts_t, parts_p = [], [], []
        t0 = self._t_prev
        for t1 in times.tolist():
            n_pix, n_t, n_p = _noise_for_pair(
                self._rng, npix, t0, t1, self.shot_noise_hz, self.leak_hz, self.hot_pixels, self.hot_rates
            )
            parts_pix.append(n_pix)
            parts_t.append(n_t)
            parts_p.append(n_p)
            t0 = t1
        pix, t, p = np.concatenate(parts_pix), np.concatenate(parts_t), np.concatenate(parts_p)
        order = np.lexsort((pix, t))  # stable: same (t, pixel) keeps the draw order
        pix, t, p = pix[order], t[order], p[order]
        start = np.zeros(len(times) + 1, dtype=np.int64)
        start[1:] = np.searchsorted(t, times, side="right")
        x = (pix % self.width).astype(np.uint16)
        y = (pix // self.width).astype(np.uint16)
        return x, y, t, p, start

    def _simulate(self, frames: np.ndarray, times: np.ndarray, lab: np.ndarray | None) -> np.ndarray:
        num_pairs = len(times)
        use_labels = lab is not None
        prev_labels = self._prev_labels if use_labels else self._no_labels
        labels = lab if use_labels else self._no_label_maps
        if self._noise:
            noise_x, noise_y, noise_t, noise_p, noise_start = self._draw_noise(times)
        else:
            noise_x, noise_y, noise_t, noise_p = self._no_noise
            noise_start = np.zeros(num_pairs + 1, dtype=np.int64)
        dtype = LABELED_EVENT_DTYPE if use_labels else EVENT_DTYPE
        capacity = int(num_pairs * self._events_per_pair) + len(noise_t) + 1024
        out = np.empty(capacity, dtype=dtype)
        n_out, k = 0, 0
        t_prev = np.int64(self._t_prev)
        while True:
            k, pending, n_out, self._scratch, self._bins, self._order = _esim_kernel(
                frames,
                times,
                k,
                self._prev,
                t_prev,
                self._reference,
                self._last_t,
                self.c_pos,
                self.c_neg,
                self._per_pixel,
                np.int64(self.refractory_us),
                labels,
                prev_labels,
                use_labels,
                self.width,
                noise_x,
                noise_y,
                noise_t,
                noise_p,
                noise_start,
                self._scratch,
                self._bins,
                self._order,
                out["x"],
                out["y"],
                out["t"],
                out["p"],
                out["label"] if use_labels else self._no_labels,
                n_out,
                self._noise_label,
            )
            if k == num_pairs:
                break
            # output full: grow it, write the pending pair k, go on with k + 1
            need = n_out + pending + int(noise_start[k + 1] - noise_start[k])
            per_pair = need / (k + 1)
            grown = np.empty(max(2 * capacity, need + int(per_pair * (num_pairs - k)) + 1024), dtype=dtype)
            grown[:n_out] = out[:n_out]
            out, capacity = grown, len(grown)
            t0 = t_prev if k == 0 else times[k - 1]
            n_out, self._bins, self._order = _emit_pair(
                self._scratch,
                pending,
                np.int64(t0),
                np.int64(times[k] - t0),
                self.width,
                noise_x,
                noise_y,
                noise_t,
                noise_p,
                noise_start[k],
                noise_start[k + 1],
                prev_labels if (k == 0 or not use_labels) else labels[k - 1],
                labels[k] if use_labels else prev_labels,
                use_labels,
                self._bins,
                self._order,
                out["x"],
                out["y"],
                out["t"],
                out["p"],
                out["label"] if use_labels else self._no_labels,
                n_out,
                self._noise_label,
            )
            k += 1
            if k == num_pairs:
                break
        self._prev[:] = frames[-1]
        if use_labels:
            self._prev_labels[:] = lab[-1]
        self._t_prev = int(times[-1])
        self._events_per_pair = max(self._events_per_pair, 1.25 * n_out / num_pairs)
        return out[:n_out] if capacity <= 2 * n_out + 4096 else out[:n_out].copy()


def _check_video(log_intensity: np.ndarray, t_us: np.ndarray, labels: np.ndarray | None):  # type: ignore[no-untyped-def]
    video = np.asarray(log_intensity)
    if video.ndim != 3 or min(video.shape) < 1:
        raise ValueError(f"'log_intensity' must have shape (T, H, W) with T >= 1, got {video.shape}")
    times = np.asarray(t_us)
    if times.shape != (video.shape[0],) or not np.issubdtype(times.dtype, np.integer):
        raise ValueError(
            f"'t_us' must be an integer array of shape ({video.shape[0]},), got {times.shape} {times.dtype}"
        )
    if labels is not None and np.asarray(labels).shape != video.shape:
        raise ValueError(
            f"'labels' must have the shape of 'log_intensity' {video.shape}, got {np.asarray(labels).shape}"
        )
    return video, times.astype(np.int64)


def simulate_events(
    log_intensity: np.ndarray,
    t_us: np.ndarray,
    threshold_pos: float = 0.4,
    threshold_neg: float = 0.4,
    refractory_us: int = 0,
    threshold_sigma: float = 0.0,
    shot_noise_hz: float = 0.0,
    leak_hz: float = 0.0,
    labels: np.ndarray | None = None,
    seed: int = 0,
    **sensor: Any,
) -> np.ndarray:
    """Simulate a DVS on a log-intensity video (numba kernel).

    Args:
        log_intensity: ``(T, H, W)`` float32/float64 log intensity, e.g. from ``color.log_intensity``.
        t_us: ``(T,)`` int64 strictly increasing frame timestamps in µs.
        threshold_pos, threshold_neg: nominal ON / OFF contrast thresholds (log units).
        refractory_us: refractory period in µs (0 = off).
        threshold_sigma: std of the fixed per-pixel threshold pattern (0 = off).
        shot_noise_hz, leak_hz: per-pixel noise event rates (0 = off).
        labels: optional ``(T, H, W)`` uint8 label maps; adds the ``label`` field.
        seed: seeds the threshold pattern and the noise.
        sensor: the keyword-only sensor-model parameters of :class:`EventSimulator` (``cutoff_hz``,
            ``cutoff_min_fraction``, ``flicker_hz``, ``flicker_depth``, ``flicker_phase``,
            ``hot_pixel_fraction``, ``hot_pixel_rate_hz``, ``refractory_noise``, ``noise_label``,
            ``log_eps``; see :mod:`ev2hands.synth.sensor.noise`).

    Returns:
        Structured array (:data:`EVENT_DTYPE` or :data:`LABELED_EVENT_DTYPE`) sorted by ``t``.
    """
    video, times = _check_video(log_intensity, t_us, labels)
    sim = EventSimulator(
        video.shape[1],
        video.shape[2],
        threshold_pos,
        threshold_neg,
        refractory_us,
        threshold_sigma,
        shot_noise_hz,
        leak_hz,
        seed,
        **sensor,
    )
    lab = None if labels is None else np.asarray(labels)
    sim.reset(video[0], int(times[0]), None if lab is None else lab[0])
    if video.shape[0] == 1:
        return sim._empty()
    return sim.step_many(video[1:], times[1:], None if lab is None else lab[1:])


def simulate_events_reference(
    log_intensity: np.ndarray,
    t_us: np.ndarray,
    threshold_pos: float = 0.4,
    threshold_neg: float = 0.4,
    refractory_us: int = 0,
    threshold_sigma: float = 0.0,
    shot_noise_hz: float = 0.0,
    leak_hz: float = 0.0,
    labels: np.ndarray | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Slow, plain numpy implementation of :func:`simulate_events` (same semantics and output), for tests.

    Loops over frame pairs and crossing index; vectorised over pixels only.
    """
    _check_params(threshold_pos, threshold_neg, refractory_us, threshold_sigma, shot_noise_hz, leak_hz)
    video, times = _check_video(log_intensity, t_us, labels)
    num_frames, height, width = video.shape
    if np.any(np.diff(times) <= 0):
        raise ValueError("'t_us' must be strictly increasing")
    npix = height * width
    frames = video.reshape(num_frames, npix).astype(np.float64)
    label_maps = None if labels is None else np.asarray(labels).reshape(num_frames, npix).astype(np.uint8)
    c_pos, c_neg = draw_thresholds(height, width, threshold_pos, threshold_neg, threshold_sigma, seed)
    rng = np.random.default_rng([int(seed), 1])
    reference = frames[0].copy()
    last_t = np.full(npix, _NO_EVENT, dtype=np.int64)
    pixel_index = np.arange(npix)
    all_pix, all_t, all_p, all_lab, all_src = [], [], [], [], []
    for k in range(1, num_frames):
        t0, t1 = int(times[k - 1]), int(times[k])
        dt = t1 - t0
        l0, l1 = frames[k - 1], frames[k]
        d = l1 - l0
        rising = d > 0
        step = np.where(rising, c_pos, -c_neg)
        active = d != 0
        crossing = reference + step
        while True:
            in_range = np.where(
                rising, (crossing > l0) & (crossing <= l1), (crossing < l0) & (crossing >= l1)
            )
            active &= in_range
            if not active.any():
                break
            idx = pixel_index[active]
            c = crossing[idx]
            with np.errstate(divide="ignore", invalid="ignore"):
                off = np.floor((c - l0[idx]) * float(dt) / d[idx] + 0.5).astype(np.int64)
            off = np.clip(off, 1, dt)
            te = t0 + off
            last = last_t[idx]
            emit = (last == _NO_EVENT) | (te - last >= refractory_us)
            idx_e, te_e = idx[emit], te[emit]
            last_t[idx_e] = te_e
            all_pix.append(idx_e)
            all_t.append(te_e)
            all_p.append(np.where(rising[idx_e], 1, -1).astype(np.int8))
            all_src.append(np.zeros(len(idx_e), np.int8))
            if label_maps is not None:
                near_prev = 2 * off[emit] <= dt
                all_lab.append(np.where(near_prev, label_maps[k - 1][idx_e], label_maps[k][idx_e]))
            reference[idx] = c
            crossing[idx] = c + step[idx]
        if shot_noise_hz > 0.0 or leak_hz > 0.0:
            n_pix, n_t, n_p = _noise_for_pair(rng, npix, t0, t1, shot_noise_hz, leak_hz)
            all_pix.append(n_pix)
            all_t.append(n_t)
            all_p.append(n_p)
            all_src.append(np.ones(len(n_t), np.int8))
            if label_maps is not None:
                all_lab.append(np.where(2 * (n_t - t0) <= dt, label_maps[k - 1][n_pix], label_maps[k][n_pix]))
    if not all_t:
        return _pack(
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, np.int8),
            None if label_maps is None else np.zeros(0, np.uint8),
            width,
        )
    pix = np.concatenate(all_pix)
    t = np.concatenate(all_t)
    src = np.concatenate(all_src)
    order = np.lexsort((src, pix, t))
    lab = None if label_maps is None else np.concatenate(all_lab).astype(np.uint8)[order]
    return _pack(pix[order], t[order], np.concatenate(all_p)[order], lab, width)
