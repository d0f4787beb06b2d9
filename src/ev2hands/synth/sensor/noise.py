"""DVS non-idealities around the ESIM core (see ``docs/event_simulator.md``, "Sensor model").

Everything here works on whole frames or whole event arrays (numba kernels, numpy), never per event in
Python. Order inside :class:`~ev2hands.synth.sensor.esim.EventSimulator.step_many`:

1. **Light flicker** (``flicker_hz`` > 0, mains 100/120 Hz): the scene's log intensity gains
   ``log(1 + m·sin(2π f t + φ))`` (``m = flicker_depth``); frame pairs further apart than 1/12 period are
   subdivided by linear interpolation of the log frames before the gain, so the flicker is resolved without
   rendering more sub-frames (:func:`flicker_upsample`).
2. **Photoreceptor low-pass** (``cutoff_hz`` > 0): a first-order filter on log intensity whose 3 dB
   bandwidth scales with the pixel's linear intensity, ``f(I) = cutoff_hz · clip(I, min_fraction, 1)``
   (v2e-style: dim pixels respond slower; ``I = 1`` is a white surface under the scene's full light),
   ``state += (1 − exp(−2π f Δt))·(L − state)`` per frame; settled pixels (within 1e-3 log units) take
   the input (:func:`lowpass_frames`).
3. ESIM signal events with threshold mismatch and asymmetric thresholds (``esim.py``).
4. **Noise**: shot noise (ON/OFF 50/50) and leak (ON) as Poisson processes per pixel, **hot pixels** (a
   fixed set of ``round(hot_pixel_fraction · H · W)`` pixels with log-uniform rates in
   ``[hot_pixel_rate_hz / 3, 3 · hot_pixel_rate_hz]``, ON/OFF 50/50) — drawn per frame pair from the
   simulator's seeded RNG.
5. With ``refractory_noise`` the **refractory period applies to every event** of a pixel, noise included
   (:func:`refractory_filter`): no two events of one pixel are closer than ``refractory_us``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "FLICKER_STEPS_PER_PERIOD",
    "draw_hot_pixels",
    "flicker_log_gain",
    "flicker_upsample",
    "lowpass_frames",
    "refractory_filter",
]

FLICKER_STEPS_PER_PERIOD = 12
"""Frame pairs are subdivided to at most 1/12 of the flicker period (µs rounding aside)."""

_NO_EVENT = np.iinfo(np.int64).min
LOWPASS_SNAP = 1e-3
"""A pixel whose filter state is within this many log units of its input takes the input (settled)."""


def flicker_log_gain(t_us: np.ndarray, flicker_hz: float, depth: float, phase: float) -> np.ndarray:
    """``log(1 + depth · sin(2π f t + phase))`` (float64, same shape as ``t_us``)."""
    return np.log1p(
        depth * np.sin(2.0 * np.pi * flicker_hz * np.asarray(t_us, dtype=np.float64) * 1e-6 + phase)
    )


def flicker_upsample(
    prev_raw: np.ndarray,
    t_prev: int,
    frames: np.ndarray,
    times: np.ndarray,
    labels: np.ndarray | None,
    prev_labels: np.ndarray | None,
    flicker_hz: float,
    depth: float,
    phase: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Subdivide frame pairs to ≤ 1/12 flicker period and add the flicker gain to every frame.

    Args:
        prev_raw: ``(N,)`` the last raw (flicker-free) log frame, at ``t_prev`` µs.
        frames: ``(K, N)`` raw log frames at strictly increasing ``times (K,)`` µs.
        labels / prev_labels: ``(K, N)`` / ``(N,)`` uint8 or None; inserted frames take the label of the
            nearer original frame (the simulator's rule: ``t0``'s map when ``2 (t − t0) ≤ t1 − t0``).

    Returns:
        ``(frames', times', labels')`` with the original frames at their times (gain added) and the
        inserted ones in between.
    """
    max_step = max(1, int(1e6 / flicker_hz / FLICKER_STEPS_PER_PERIOD))
    t_all = np.concatenate([[t_prev], times]).astype(np.int64)
    dts = np.diff(t_all)
    pieces = np.maximum(1, -(-dts // max_step))  # ceil
    total = int(pieces.sum())
    out = np.empty((total, frames.shape[1]), dtype=np.float64)
    t_new = np.empty(total, dtype=np.int64)
    _flicker_kernel(
        np.asarray(prev_raw, dtype=np.float64),
        np.ascontiguousarray(frames),
        t_all,
        pieces,
        float(flicker_hz),
        float(depth),
        float(phase),
        out,
        t_new,
    )
    lab_out = None
    if labels is not None:
        pair = np.repeat(np.arange(len(times)), pieces)
        lab_all = np.concatenate([prev_labels[None], labels])
        after = 2 * (t_new - t_all[pair]) > dts[pair]
        lab_out = np.where(after[:, None], lab_all[pair + 1], lab_all[pair])
    return out, t_new, lab_out


@njit(cache=True)
def _flicker_kernel(prev, frames, t_all, pieces, flicker_hz, depth, phase, out, t_new):  # type: ignore[no-untyped-def]
    """Sub-steps of every pair (linear in log between the frames) plus the flicker gain, one pass."""
    npix = frames.shape[1]
    j = 0
    for k in range(frames.shape[0]):
        t0 = t_all[k]
        dt = t_all[k + 1] - t0
        count = pieces[k]
        for s in range(1, count + 1):
            t = t0 + (s * dt) // count
            gain = np.log1p(depth * np.sin(2.0 * np.pi * flicker_hz * t * 1e-6 + phase))
            t_new[j] = t
            if s == count:  # the original frame exactly
                for i in range(npix):
                    out[j, i] = frames[k, i] + gain
            elif k == 0:
                f = (t - t0) / dt
                for i in range(npix):
                    out[j, i] = prev[i] * (1.0 - f) + frames[0, i] * f + gain
            else:
                f = (t - t0) / dt
                for i in range(npix):
                    out[j, i] = frames[k - 1, i] * (1.0 - f) + frames[k, i] * f + gain
            j += 1


@njit(cache=True)
def _lowpass_kernel(frames, times, state, t_prev, cutoff_hz, min_fraction, log_eps, snap, out):  # type: ignore[no-untyped-def]
    k_count, npix = frames.shape
    t0 = t_prev
    for k in range(k_count):
        rate = 2.0 * np.pi * cutoff_hz * (times[k] - t0) * 1e-6  # 2π f_c Δt
        t0 = times[k]
        for i in range(npix):
            level = frames[k, i]
            s = state[i]
            diff = level - s
            if -snap < diff < snap:  # settled pixel (most of the image): follow the input exactly
                s = level
            else:
                inten = min(max(np.exp(level) - log_eps, min_fraction), 1.0)
                s += (1.0 - np.exp(-rate * inten)) * diff
            state[i] = s
            out[k, i] = s


def lowpass_frames(
    frames: np.ndarray,
    times: np.ndarray,
    state: np.ndarray,
    t_prev: int,
    cutoff_hz: float,
    min_fraction: float,
    log_eps: float,
) -> np.ndarray:
    """Intensity-dependent first-order low-pass of log frames ``(K, N)``; updates ``state (N,)`` in place.

    The bandwidth of a pixel at a frame is ``cutoff_hz · clip(exp(L) − log_eps, min_fraction, 1)`` Hz (its
    own current input intensity). A pixel within :data:`LOWPASS_SNAP` (1e-3 log units, 1/200 of a
    threshold) of its input is settled and takes the input exactly (this skips the static background).
    Returns the filtered frames ``(K, N)`` float64.
    """
    out = np.empty(frames.shape, dtype=np.float64)
    _lowpass_kernel(
        np.ascontiguousarray(frames),
        np.asarray(times, dtype=np.int64),
        state,
        np.int64(t_prev),
        float(cutoff_hz),
        float(min_fraction),
        float(log_eps),
        LOWPASS_SNAP,
        out,
    )
    return out


@njit(cache=True)
def _refractory_kernel(x, y, t, width, refractory_us, last, keep):  # type: ignore[no-untyped-def]
    n_keep = 0
    for i in range(t.shape[0]):
        pix = np.int64(y[i]) * width + x[i]
        lt = last[pix]
        if lt == _NO_EVENT or t[i] - lt >= refractory_us:
            keep[i] = True
            last[pix] = t[i]
            n_keep += 1
        else:
            keep[i] = False
    return n_keep


def refractory_filter(events: np.ndarray, width: int, refractory_us: int, last_t: np.ndarray) -> np.ndarray:
    """Drop every event closer than ``refractory_us`` to the pixel's previous kept event (any kind).

    ``events`` is a time-sorted structured array (``x``, ``y``, ``t``, ...); ``last_t (H·W,)`` int64 holds
    each pixel's last kept time (``int64 min`` = none) and is updated, so consecutive calls chain.
    """
    if events.size == 0 or refractory_us <= 0:
        return events
    keep = np.empty(events.size, dtype=np.bool_)
    n = _refractory_kernel(
        events["x"], events["y"], events["t"], int(width), np.int64(refractory_us), last_t, keep
    )
    return events if n == events.size else events[keep]


def draw_hot_pixels(
    npix: int, hot_pixel_fraction: float, hot_pixel_rate_hz: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """The fixed hot-pixel set: ``(indices (M,) int64 sorted, rates (M,) float64 Hz)``.

    ``M = round(hot_pixel_fraction · npix)`` distinct pixels; rates log-uniform in
    ``[hot_pixel_rate_hz / 3, 3 · hot_pixel_rate_hz]`` (median ``hot_pixel_rate_hz``).
    """
    count = round(hot_pixel_fraction * npix)
    if count == 0 or hot_pixel_rate_hz <= 0.0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    rng = np.random.default_rng([int(seed), 2])
    idx = np.sort(rng.choice(npix, size=count, replace=False)).astype(np.int64)
    rates = hot_pixel_rate_hz * np.exp(rng.uniform(-np.log(3.0), np.log(3.0), count))
    return idx, rates
