"""Network inputs built from a window of events: event cloud (EC), raw points and LNES.

Normalisation shared by EC and raw points (see ``docs/event_representations.md``):
``x' = 2x/width - 1``, ``y' = 2y/height - 1`` (as the official code: divides by W, not W-1, so
``x' ∈ [-1, 1 - 2/width]``); ``t'`` min-max normalised to ``[-1, 1]`` over the window (EC: over the per-pixel
mean times; raw: over the event times), or ``2 (t - t0)/(t1 - t0) - 1`` when ``t_window=(t0, t1)`` is given;
if all times are equal, ``t' = 0``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ._ec_kernels import NO_CLASS, digit_bits, ec_ragged, ec_sampled_pcg, ec_sampled_rng

__all__ = [
    "NO_CLASS",
    "EventClouds",
    "check_t_window",
    "check_t_windows",
    "event_cloud",
    "event_clouds",
    "lnes",
    "raw_points",
]

SeedLike = int | np.random.Generator | None
_COUNTS = ("raw", "normalized")
_LABEL_RULES = ("unanimous", "majority")
_MASK64 = (1 << 64) - 1
_NO_LABELS = np.zeros(0, np.uint8)
_ONE_START = np.zeros(1, np.int64)


class EventClouds(NamedTuple):
    """Result of :func:`event_clouds`.

    points: ``(B, M, 5)`` float32 when resampled, else ``(R, 5)`` with window ``b`` in rows
        ``offsets[b]:offsets[b+1]``.
    labels: per-point labels aligned with ``points`` (``(B, M)`` or ``(R,)`` uint8), or ``None``.
    num_active: ``(B,)`` int64 active pixels per window; 0 marks an empty window (all-zero points, label 3).
    offsets: ``(B+1,)`` int64 row offsets of the unsampled per-pixel points.
    """

    points: np.ndarray
    labels: np.ndarray | None
    num_active: np.ndarray
    offsets: np.ndarray


def _rng(seed: SeedLike) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


@lru_cache(maxsize=4096)
def _seed_state(seed: int) -> tuple[int, int]:
    """PCG64 ``(state, inc)`` of ``np.random.default_rng(seed)`` (SeedSequence hashing costs ~10 µs)."""
    st = np.random.default_rng(seed).bit_generator.state["state"]
    return st["state"], st["inc"]


def _pcg_words(state: int, inc: int) -> np.ndarray:
    return np.array([state >> 64, state & _MASK64, inc >> 64, inc & _MASK64], np.uint64)


def _sample(args: tuple, num_points: int, seed: SeedLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the resampling kernel with the random stream of ``seed`` (a Generator advances by B*M draws)."""
    if isinstance(seed, np.random.Generator):
        bit_gen = seed.bit_generator
        if type(bit_gen) is not np.random.PCG64:
            return ec_sampled_rng(*args, num_points, seed)
        with bit_gen.lock:
            full = bit_gen.state
            words = _pcg_words(full["state"]["state"], full["state"]["inc"])
            res = ec_sampled_pcg(*args, num_points, words)
            full["state"]["state"] = (int(words[0]) << 64) | int(words[1])
            bit_gen.state = full
        return res
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        words = _pcg_words(*_seed_state(int(seed)))
    else:
        st = np.random.default_rng(seed).bit_generator.state["state"]
        words = _pcg_words(st["state"], st["inc"])
    return ec_sampled_pcg(*args, num_points, words)


def _check_range(x: np.ndarray, y: np.ndarray, width: int, height: int) -> None:
    for name, arr, bound in (("x", x, width), ("y", y, height)):
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= bound:
            raise ValueError(f"'{name}' must lie in [0, {bound}), got range [{lo}, {hi}]")


def _check_events(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    labels: np.ndarray | None,
    check_range: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f"width and height must be positive, got {width} x {height}")
    arrays = {"x": np.asarray(x), "y": np.asarray(y), "t": np.asarray(t), "p": np.asarray(p)}
    if labels is not None:
        arrays["labels"] = np.asarray(labels)
    n = len(arrays["t"])
    for name, arr in arrays.items():
        if arr.ndim != 1 or len(arr) != n:
            raise ValueError(f"'{name}' must be 1-D with {n} entries like 't', got shape {arr.shape}")
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.array_equal(arr, np.round(arr)):
            arrays[name] = arr = arr.astype(np.int64)  # integer-valued floats (e.g. from np.loadtxt)
        if arr.dtype.kind not in "iub":
            raise ValueError(f"'{name}' must hold integers (or integer-valued floats), got dtype {arr.dtype}")
    if n and check_range:
        _check_range(arrays["x"], arrays["y"], width, height)
    t_arr = arrays["t"].astype(np.int64, copy=False)
    p_arr = arrays["p"]
    if p_arr.dtype.kind == "b":
        p_arr = p_arr.view(np.uint8)
    lab = arrays.get("labels")
    if lab is not None:
        lab = lab.astype(np.uint8, copy=False)
    return arrays["x"], arrays["y"], t_arr, p_arr, lab


#: Largest |t| accepted for window bounds (µs), as for event timestamps: room for window arithmetic in int64.
_TIME_LIMIT_US = 1 << 62


def check_t_windows(t_windows: object, num_windows: int | None = None, name: str = "t_windows") -> np.ndarray:
    """``(B, 2)`` int64 ``(t0, t1)`` µs window bounds: finite whole numbers, ``|t| < 2^62``, ``t0 < t1``.

    Raises ``ValueError`` naming ``name`` and the first bad window (NaN and infinity included).
    """
    arr = np.asarray(t_windows)
    if arr.dtype == np.bool_ or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold (t0, t1) times in µs, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2 or (num_windows is not None and len(arr) != num_windows):
        want = f"({'B' if num_windows is None else num_windows}, 2)"
        raise ValueError(f"{name} must have shape {want} (t0, t1) per window, got {arr.shape}")
    if arr.dtype.kind == "f":
        finite = np.isfinite(arr)
        bad = ~finite | (np.where(finite, np.abs(arr), 0.0) >= _TIME_LIMIT_US)
        bad |= np.where(finite, arr, 0.0) != np.round(np.where(finite, arr, 0.0))
    elif arr.dtype.kind == "u":
        bad = arr >= _TIME_LIMIT_US
    else:
        bad = (arr >= _TIME_LIMIT_US) | (arr <= -_TIME_LIMIT_US)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(
            f"{name} must hold finite whole µs times with |t| < 2^62, got (t0, t1) = "
            f"({arr[row, 0]}, {arr[row, 1]}) for window {row}"
        )
    out = arr.astype(np.int64)
    empty = np.flatnonzero(out[:, 1] <= out[:, 0])
    if len(empty):
        row = int(empty[0])
        raise ValueError(f"{name} must satisfy t0 < t1, got ({out[row, 0]}, {out[row, 1]}) for window {row}")
    return out


def check_t_window(t_window: object, name: str = "t_window") -> tuple[int, int]:
    """One ``(t0, t1)`` µs window as ints (rules of :func:`check_t_windows`)."""
    try:
        pair = np.asarray(t_window)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a (t0, t1) pair of times in µs, got {t_window!r}") from err
    if pair.shape != (2,):
        raise ValueError(f"{name} must be a (t0, t1) pair of times in µs, got {t_window!r}")
    if pair.dtype.kind in "iuf" and pair.dtype != np.bool_:
        finite = np.isfinite(pair) if pair.dtype.kind == "f" else np.ones(2, bool)
        if not finite.all():
            raise ValueError(f"{name} must hold finite times in µs, got {tuple(pair.tolist())}")
    t0, t1 = check_t_windows(pair[None], 1, name)[0]
    return int(t0), int(t1)


def _check_whole(value: object, name: str, positive: bool = False) -> int:
    """``value`` as an int: a finite whole number (positive if asked), else ``ValueError`` naming ``name``."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool | np.bool_)
    if ok:
        ok = bool(np.isfinite(value)) and float(value) == round(float(value)) and abs(value) < _TIME_LIMIT_US
    if not ok or (positive and value <= 0):
        what = "a positive integer" if positive else "a finite whole number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def event_clouds(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    width: int,
    height: int,
    num_points: int | None = 2048,
    counts: str = "raw",
    seed: SeedLike = 0,
    labels: np.ndarray | None = None,
    t_windows: np.ndarray | None = None,
    label_rule: str = "unanimous",
) -> EventClouds:
    """Event clouds of many windows ``[starts[b], ends[b])`` of one event stream in one call.

    Args:
        x, y: (N,) integer pixel coordinates; t: (N,) int64 µs, sorted within each window is not required;
            p: (N,) polarity, ``p > 0`` counts as positive (±1 or 0/1).
        starts, ends: (B,) int64 index bounds (e.g. from ``window_bounds``).
        num_points: M; ``None`` keeps every active pixel once (raster order, ragged ``(R, 5)`` output).
        counts: ``"raw"`` (P, N are event counts, as the official code) or ``"normalized"`` (divided by the
            pixel's event count, as the paper's text).
        seed: int, ``None`` or a ``np.random.Generator``; window ``b`` takes row ``b`` of
            ``rng.random((B, M))`` and picks point ``floor(u*K_b)`` of its ``K_b`` raster-ordered pixels
            (resampling with replacement).
        labels: optional (N,) per-event uint8 classes → per-point labels (see ``label_rule``).
        t_windows: optional (B, 2) int64 ``(t0, t1)`` per window for the time normalisation.
        label_rule: ``"unanimous"`` (a pixel whose events disagree in any label gets class 3, else their
            common label) or ``"majority"`` (the label of more than half of the pixel's events, else 3;
            labels must be < 4).

    Raises:
        ValueError: on malformed input, e.g. an event of a window outside the ``width`` × ``height`` sensor
            (only the events inside the windows are read and checked).
    """
    starts_a = np.asarray(starts)
    ends_a = np.asarray(ends)
    if starts_a.ndim != 1 or starts_a.shape != ends_a.shape:
        raise ValueError(f"starts and ends must be 1-D of equal length, got {starts_a.shape}, {ends_a.shape}")
    starts_a = starts_a.astype(np.int64, copy=False)
    ends_a = ends_a.astype(np.int64, copy=False)
    n = len(np.asarray(t))
    if len(starts_a) and (starts_a.min() < 0 or ends_a.max() > n or np.any(ends_a < starts_a)):
        raise ValueError(f"window bounds must satisfy 0 <= starts <= ends <= {n} (number of events)")
    if len(starts_a) and int(ends_a.max() - starts_a.min()) < n:
        lo, hi = int(starts_a.min()), int(ends_a.max())  # convert / check only the events the windows use
        x, y, t, p = (np.asarray(a)[lo:hi] for a in (x, y, t, p))
        labels = None if labels is None else np.asarray(labels)[lo:hi]
        starts_a, ends_a = starts_a - lo, ends_a - lo
    return _clouds(
        x, y, t, p, starts_a, ends_a, width, height, num_points, counts, seed, labels, t_windows, label_rule
    )


def _clouds(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    width: int,
    height: int,
    num_points: int | None,
    counts: str,
    seed: SeedLike,
    labels: np.ndarray | None,
    t_windows: np.ndarray | None,
    label_rule: str,
) -> EventClouds:
    """:func:`event_clouds` for valid int64 window bounds (coordinates are checked by the kernel)."""
    if counts not in _COUNTS:
        raise ValueError(f"counts must be one of {_COUNTS}, got {counts!r}")
    if label_rule not in _LABEL_RULES:
        raise ValueError(f"label_rule must be one of {_LABEL_RULES}, got {label_rule!r}")
    if num_points is not None and (int(num_points) != num_points or num_points <= 0):
        raise ValueError(f"num_points must be a positive integer or None, got {num_points!r}")
    width, height = int(width), int(height)
    x, y, t_arr, p_arr, lab = _check_events(x, y, t, p, width, height, labels, check_range=False)
    has_label = lab is not None
    majority = label_rule == "majority"
    if has_label and majority and len(lab) and int(lab.max()) > NO_CLASS:  # type: ignore[arg-type]
        raise ValueError(f"label_rule='majority' needs labels in 0..3, got max {int(lab.max())}")  # type: ignore[arg-type]
    if t_windows is not None:
        tw = check_t_windows(t_windows, len(starts))
        t_lo, t_hi = np.ascontiguousarray(tw[:, 0]), np.ascontiguousarray(tw[:, 1])
    else:
        t_lo = t_hi = starts
    args = (
        x,
        y,
        t_arr,
        p_arr,
        lab if has_label else _NO_LABELS,
        has_label,
        majority,
        starts,
        ends,
        width,
        height,
        digit_bits(width * height),
        counts == "normalized",
        t_windows is not None,
        t_lo,
        t_hi,
    )
    if num_points is None:
        feat, point_label, offsets, bad = ec_ragged(*args)
    else:
        points, point_labels, num_active, bad = _sample(args, int(num_points), seed)
    if bad >= 0:
        s, e = int(starts[bad]), int(ends[bad])
        _check_range(x[s:e], y[s:e], width, height)
        raise AssertionError("kernel reported out-of-sensor events that the range check did not find")
    if num_points is None:
        return EventClouds(feat, point_label if has_label else None, np.diff(offsets), offsets)
    offsets = np.zeros(len(num_active) + 1, np.int64)
    np.cumsum(num_active, out=offsets[1:])
    return EventClouds(points, point_labels if has_label else None, num_active, offsets)


def event_cloud(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    num_points: int | None = 2048,
    counts: str = "raw",
    seed: SeedLike = 0,
    labels: np.ndarray | None = None,
    t_window: tuple[int, int] | None = None,
    label_rule: str = "unanimous",
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The event cloud of one window: ``(num_points, 5)`` float32 rows ``(x', y', t', P, N)``.

    Per active pixel: mean time of its events, P/N = number of positive/negative events (``counts="raw"``)
    or those numbers divided by the pixel's event count (``counts="normalized"``). Normalised as in the
    module docstring (``t'`` over the per-pixel mean times, or ``t_window=(t0, t1)``). The K active pixels
    are in raster order (``y*width + x``); ``num_points=M`` resamples M of them with replacement
    (``floor(u*K)``, ``u = default_rng(seed).random(M)``; also when K > M), ``num_points=None`` returns all
    K once. With ``labels`` (N,) per-event classes, returns ``(cloud, point_labels (M,) uint8)`` aligned
    with the rows (``label_rule`` as in :func:`event_clouds`; default: any disagreement → class 3).

    Raises:
        ValueError: on an empty window (no events) and on malformed input.
    """
    n = len(np.asarray(t))
    if n == 0:
        raise ValueError("event_cloud: the window holds no events (skip empty windows, e.g. skip_empty=True)")
    tw = None if t_window is None else np.asarray([check_t_window(t_window)], np.int64)
    res = _clouds(
        x,
        y,
        t,
        p,
        _ONE_START,
        np.full(1, n, np.int64),
        width,
        height,
        num_points,
        counts,
        seed,
        labels,
        tw,
        label_rule,
    )
    cloud = res.points if num_points is None else res.points[0]
    if labels is None:
        return cloud
    assert res.labels is not None
    return cloud, (res.labels if num_points is None else res.labels[0])


def raw_points(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    num_points: int = 2048,
    seed: SeedLike = 0,
    labels: np.ndarray | None = None,
    t_window: tuple[int, int] | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The window's raw events as ``(num_points, 4)`` float32 rows ``(x', y', t', p)``, ``p`` = ±1.

    Sampling: with ``N >= M`` events, M distinct events (without replacement); with ``N < M``, every event
    once plus ``M - N`` duplicates drawn with replacement. Rows are in event order (sorted sample indices).
    ``t'`` is min-max over the window's events or from ``t_window``. With ``labels``, also returns the (M,)
    labels of the chosen events.

    Raises:
        ValueError: on an empty window and on malformed input.
    """
    if int(num_points) != num_points or num_points <= 0:
        raise ValueError(f"num_points must be a positive integer, got {num_points!r}")
    x, y, t_arr, p_arr, lab = _check_events(x, y, t, p, width, height, labels)
    n = len(t_arr)
    if n == 0:
        raise ValueError("raw_points: the window holds no events")
    rng = _rng(seed)
    m = int(num_points)
    if n >= m:
        idx = np.sort(rng.choice(n, size=m, replace=False))
    else:
        idx = np.sort(np.concatenate([np.arange(n), rng.integers(0, n, size=m - n)]))
    ts = t_arr[idx]
    if t_window is not None:
        t0, t1 = check_t_window(t_window)
        span = float(t1 - t0)
    else:
        t0, span = int(t_arr.min()), float(int(t_arr.max()) - int(t_arr.min()))
    out = np.empty((m, 4), np.float32)
    out[:, 0] = x[idx] * (2.0 / width) - 1.0
    out[:, 1] = y[idx] * (2.0 / height) - 1.0
    out[:, 2] = 2.0 * (ts - t0) / span - 1.0 if span > 0 else 0.0
    out[:, 3] = np.where(p_arr[idx] > 0, 1.0, -1.0)
    if lab is None:
        return out
    return out, lab[idx]


def lnes(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    window_us: int = 100_000,
    t_now_us: int | None = None,
    num_bins: int | None = None,
) -> np.ndarray:
    """Locally-normalised event surface (EventHands): ``(2, height, width)`` float32.

    Channel 0 = positive (ON, ``p > 0``) events, channel 1 = negative (OFF). Over the window
    ``[t_now - T, t_now)`` (``T = window_us``, default ``t_now_us = max(t) + 1``), each pixel holds
    ``(t_last - (t_now - T)) / T`` ∈ [0, 1) for its latest event of that polarity, 0 where there is none
    (an event exactly at ``t_now - T`` also gives 0, as in EventHands). The latest event wins whatever the
    input order (``np.maximum.at``). ``num_bins`` (e.g. 100 for 1 ms bins over 100 ms) quantises the value to
    ``floor(v * num_bins) / num_bins`` like EventHands' pre-binned training input.
    """
    window_us = _check_whole(window_us, "window_us", positive=True)
    if num_bins is not None:
        num_bins = _check_whole(num_bins, "num_bins", positive=True)
    x, y, t_arr, p_arr, _ = _check_events(x, y, t, p, width, height, None)
    width, height = int(width), int(height)
    out = np.zeros((2, height, width), np.float32)
    if len(t_arr) == 0:
        return out
    t_now = int(t_arr.max()) + 1 if t_now_us is None else _check_whole(t_now_us, "t_now_us")
    t_from = t_now - int(window_us)
    keep = (t_arr >= t_from) & (t_arr < t_now)
    if not keep.any():
        return out
    channel = (p_arr[keep] <= 0).astype(np.int64)
    flat = (channel * height + y[keep].astype(np.int64)) * width + x[keep].astype(np.int64)
    latest = np.full(2 * height * width, -1, np.int64)
    np.maximum.at(latest, flat, t_arr[keep] - t_from)
    hit = latest >= 0
    values = latest[hit] / float(window_us)
    if num_bins is not None:
        values = np.floor(values * num_bins) / num_bins
    out.reshape(-1)[hit] = values
    return out
