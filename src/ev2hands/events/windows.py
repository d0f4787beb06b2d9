"""Event windows by time or by count, as index bounds (vectorised) or as a lazy iterator of streams.

Conventions (see ``docs/event_representations.md``):

* A window is a half-open index range ``[start_idx, end_idx)`` into a time-sorted stream and carries the
  timestamp it predicts, ``t_end_us``; every event of the window has ``t < t_end_us``.
* Time windows: window ``k`` covers ``[t_end_k - window_us, t_end_k)`` with
  ``t_end_k = t_start_us + window_us + k * stride_us``.
* ``min_events`` (the Ev2Hands-R rule, 2048): a window holding fewer events is **extended backwards**, to
  earlier events, until it holds ``min_events`` (or reaches the first event); its end, the time it predicts,
  never moves. Extending forwards (as the official evaluation loader does) would make the window contain
  events from after the time it predicts and shift the prediction time by a data-dependent amount.
* Count windows: ``count`` consecutive events, ``t_end_us = t[end_idx - 1] + 1`` (one µs after the last
  event, so the ``t < t_end_us`` rule holds for both kinds).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from .stream import EventStream

__all__ = [
    "Window",
    "count_window_bounds",
    "iter_windows",
    "iter_windows_from_chunks",
    "time_window_ends",
    "window_bounds",
]

DEFAULT_CHUNK_EVENTS = 1 << 20
#: Most windows :func:`window_bounds` materialises at once (about 28 h at a 1 ms stride).
MAX_WINDOWS = 100_000_000


@dataclass(frozen=True)
class Window:
    """One window: its events (a view of the stream when built in memory), predicted time and index ``k``."""

    events: EventStream
    t_end_us: int
    index: int


def _as_time_array(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t)
    if t.ndim != 1:
        raise ValueError(f"t must be a 1-D array of int64 µs timestamps, got shape {t.shape}")
    if t.dtype.kind not in "iu":
        raise ValueError(f"t must hold integer µs timestamps, got dtype {t.dtype}")
    return t.astype(np.int64, copy=False)


def _check_positive(name: str, value: int) -> int:
    if int(value) != value or int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def time_window_ends(t_start_us: int, t_end_us: int, window_us: int, stride_us: int) -> np.ndarray:
    """Predicted times ``t_end_k`` of all time windows that fit in ``[t_start_us, t_end_us]`` (int64 µs).

    ``t_end_k = t_start_us + window_us + k * stride_us`` for every ``k >= 0`` with ``t_end_k <= t_end_us``;
    empty when the span is shorter than one window.
    """
    span = int(t_end_us) - int(t_start_us) - int(window_us)
    if span < 0:
        return np.zeros(0, np.int64)
    num = span // int(stride_us) + 1
    if num > MAX_WINDOWS:
        raise ValueError(
            f"a time span of {int(t_end_us) - int(t_start_us)} µs gives {num:,} windows of stride "
            f"{stride_us} "
            f"µs (more than {MAX_WINDOWS:,}): the timestamps look corrupt (an outlier far from the others?); "
            "iter_windows(..., skip_empty=True) walks such a stream lazily"
        )
    return int(t_start_us) + int(window_us) + np.arange(num, dtype=np.int64) * int(stride_us)


def window_bounds(
    t: np.ndarray,
    window_us: int = 2000,
    stride_us: int = 1000,
    min_events: int | None = None,
    t_start_us: int | None = None,
    t_end_us: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time windows over sorted timestamps ``t`` (N,) int64 µs, vectorised with ``searchsorted``.

    Window ``k`` covers ``[t_end_k - window_us, t_end_k)`` with
    ``t_end_k = t_start_us + window_us + k*stride_us``,
    for all ``k`` with ``t_end_k <= t_end_us``. Defaults: ``t_start_us = t[0]``, ``t_end_us = t[-1] + 1``
    (so the last event can fall in the last window). With ``min_events`` a window holding fewer events starts
    earlier: ``start = min(start, max(end - min_events, 0))`` (extended backwards, end kept); windows near the
    start of the stream may still hold fewer than ``min_events`` when not enough earlier events exist.

    Returns:
        ``(start_idx, end_idx, t_end_us)``, three (K,) int64 arrays; window ``k`` is ``t[start_idx[k]:
        end_idx[k]]``. Empty windows have ``start_idx == end_idx``; an empty ``t`` without explicit bounds, or
        a span shorter than one window, gives K = 0.
    """
    t = _as_time_array(t)
    window_us = _check_positive("window_us", window_us)
    stride_us = _check_positive("stride_us", stride_us)
    if min_events is not None:
        min_events = _check_positive("min_events", min_events)
    if len(t) == 0 and (t_start_us is None or t_end_us is None):
        empty = np.zeros(0, np.int64)
        return empty, empty.copy(), empty.copy()
    t0 = int(t[0]) if t_start_us is None else int(t_start_us)
    t1 = int(t[-1]) + 1 if t_end_us is None else int(t_end_us)
    ends_t = time_window_ends(t0, t1, window_us, stride_us)
    start_idx = np.searchsorted(t, ends_t - window_us, side="left").astype(np.int64)
    end_idx = np.searchsorted(t, ends_t, side="left").astype(np.int64)
    if min_events is not None:
        start_idx = np.minimum(start_idx, np.maximum(end_idx - min_events, 0))
    return start_idx, end_idx, ends_t


def count_window_bounds(
    t_or_n: np.ndarray | int, count: int = 2048, stride: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Windows of ``count`` consecutive events, ``stride`` events apart (default ``count // 2``, 50% overlap).

    ``t_or_n`` is the sorted timestamp array (N,) int64 µs, or just the number of events N. Only full windows
    are returned: ``start_idx = k * stride`` for ``start_idx + count <= N``.

    Returns:
        ``(start_idx, end_idx, t_end_us)`` (K,) int64; ``t_end_us = t[end_idx - 1] + 1`` (the µs after the
        window's last event), or ``-1`` everywhere when only N was given.
    """
    count = _check_positive("count", count)
    stride = max(count // 2, 1) if stride is None else _check_positive("stride", stride)
    if np.ndim(t_or_n) == 0:
        n = int(t_or_n)
        if n < 0:
            raise ValueError(f"number of events must be >= 0, got {n}")
        t = None
    else:
        t = _as_time_array(t_or_n)  # type: ignore[arg-type]
        n = len(t)
    num = (n - count) // stride + 1 if n >= count else 0
    start_idx = np.arange(num, dtype=np.int64) * stride
    end_idx = start_idx + count
    ends_t = t[end_idx - 1] + 1 if t is not None else np.full(num, -1, np.int64)
    return start_idx, end_idx, ends_t.astype(np.int64, copy=False)


def _check_window_args(
    window_us: int, stride_us: int, min_events: int | None, count: int | None, count_stride: int | None
) -> tuple[int, int, int | None, int | None, int | None]:
    return (
        _check_positive("window_us", window_us),
        _check_positive("stride_us", stride_us),
        None if min_events is None else _check_positive("min_events", min_events),
        None if count is None else _check_positive("count", count),
        None if count_stride is None else _check_positive("count_stride", count_stride),
    )


#: Windows computed per vectorised step of the lazy in-memory iterator.
_WINDOW_BLOCK = 4096


def _nonempty_window_runs(t: np.ndarray, t0: int, window_us: int, stride_us: int, k_max: int) -> np.ndarray:
    """(R, 2) int64 runs ``[k_a, k_b]`` of time-window indices holding at least one event (sorted, merged).

    Event ``t`` lies in window ``k`` iff ``t0 + k·stride <= t < t0 + window + k·stride``, i.e.
    ``k_lo = floor((t - t0 - window) / stride) + 1 <= k <= k_hi = floor((t - t0) / stride)``; cost O(N).
    """
    rel = t - t0
    k_lo = np.maximum(np.floor_divide(rel - window_us, stride_us) + 1, 0)
    k_hi = np.minimum(np.floor_divide(rel, stride_us), k_max)
    keep = k_lo <= k_hi
    k_lo, k_hi = k_lo[keep], k_hi[keep]
    if not len(k_lo):
        return np.zeros((0, 2), np.int64)
    # t sorted → k_lo and k_hi non-decreasing; a new run starts where k_lo passes the running end + 1
    run_end = np.maximum.accumulate(k_hi)
    starts = np.flatnonzero(np.r_[True, k_lo[1:] > run_end[:-1] + 1])
    ends = np.r_[starts[1:] - 1, len(k_lo) - 1]
    return np.stack([k_lo[starts], run_end[ends]], axis=1)


def _windows_in_memory(
    stream: EventStream,
    window_us: int,
    stride_us: int,
    min_events: int | None,
    count: int | None,
    count_stride: int | None,
    skip_empty: bool,
) -> Iterator[Window]:
    if count is not None:
        starts, ends, t_ends = count_window_bounds(stream.t, count, count_stride)
        for k in range(len(starts)):
            yield Window(stream[int(starts[k]) : int(ends[k])], int(t_ends[k]), k)
        return
    t = _as_time_array(stream.t)
    if not len(t):
        return
    # Lazy: window ends are computed a block at a time (never one array per µs of span), and with
    # skip_empty only the runs of windows that hold events are visited (time ∝ events, not span).
    t0, t1 = int(t[0]), int(t[-1]) + 1
    if t1 - t0 < window_us:
        return
    k_max = (t1 - t0 - window_us) // stride_us
    if skip_empty and min_events is None:
        runs = _nonempty_window_runs(t, t0, window_us, stride_us, k_max)
    else:
        runs = np.array([[0, k_max]], dtype=np.int64)
    for k_a, k_b in runs.tolist():
        for k0 in range(k_a, k_b + 1, _WINDOW_BLOCK):
            ks = np.arange(k0, min(k0 + _WINDOW_BLOCK, k_b + 1), dtype=np.int64)
            ends_t = t0 + window_us + ks * stride_us
            start_idx = np.searchsorted(t, ends_t - window_us, side="left")
            end_idx = np.searchsorted(t, ends_t, side="left")
            if min_events is not None:
                start_idx = np.minimum(start_idx, np.maximum(end_idx - min_events, 0))
            for j in range(len(ks)):
                s, e = int(start_idx[j]), int(end_idx[j])
                if skip_empty and e == s:
                    continue
                yield Window(stream[s:e], int(ends_t[j]), int(ks[j]))


class _Buffer:
    """Growing tail of a stream: the events a future window can still need, plus their global offset."""

    def __init__(self) -> None:
        self.parts: list[EventStream] = []
        self.stream: EventStream | None = None
        self.offset = 0  # global index of self.stream[0]

    def append(self, chunk: EventStream) -> None:
        if self.stream is not None and len(self.stream) and len(chunk) and chunk.t[0] < self.stream.t[-1]:
            raise ValueError(
                f"event timestamps must be non-decreasing across chunks: {int(chunk.t[0])} µs follows "
                f"{int(self.stream.t[-1])} µs"
            )
        self.stream = (
            chunk
            if self.stream is None or not len(self.stream)
            else (EventStream.concatenate([self.stream, chunk]))
        )

    def drop_before(self, global_index: int) -> None:
        assert self.stream is not None
        k = global_index - self.offset
        if k > 0:
            self.stream = self.stream[k:]
            self.offset = global_index


def _windows_streamed(
    chunks: Iterable[EventStream],
    window_us: int,
    stride_us: int,
    min_events: int | None,
    count: int | None,
    count_stride: int | None,
    skip_empty: bool,
    stats: dict[str, int] | None = None,
) -> Iterator[Window]:
    buf = _Buffer()
    k = 0
    t_first: int | None = None
    keep_before = 0 if min_events is None else int(min_events)
    n_seen = 0
    exhausted = False
    it = iter(chunks)
    while not exhausted:
        chunk = next(it, None)
        if chunk is None:
            exhausted = True
        elif len(chunk):
            buf.append(chunk)
            n_seen += len(chunk)
            if t_first is None:
                t_first = int(chunk.t[0])
        if buf.stream is None or t_first is None:
            continue
        s = buf.stream
        if stats is not None:
            stats["max_buffered"] = max(stats.get("max_buffered", 0), len(s))
        if count is not None:
            stride = max(count // 2, 1) if count_stride is None else count_stride
            while k * stride + count <= n_seen:
                g0 = k * stride
                w = s[g0 - buf.offset : g0 - buf.offset + count]
                yield Window(w, int(w.t[-1]) + 1, k)
                k += 1
            buf.drop_before(min(k * stride, n_seen))
            continue
        # Time windows: window k is complete once an event at t >= t_end_k arrived (or the stream ended);
        # at the end, windows with t_end_k <= t_last + 1 exist (as in window_bounds).
        t_last = int(s.t[-1]) if len(s) else None
        while True:
            t_end_k = t_first + window_us + k * stride_us
            if t_last is None:
                break
            complete = t_end_k <= t_last if not exhausted else t_end_k <= t_last + 1
            if not complete:
                break
            i0 = int(np.searchsorted(s.t, t_end_k - window_us, side="left"))
            i1 = int(np.searchsorted(s.t, t_end_k, side="left"))
            if min_events is not None:
                g1 = i1 + buf.offset
                i0 = min(i0, max(g1 - min_events, 0) - buf.offset)
            if not (skip_empty and i1 == i0):
                yield Window(s[i0:i1], t_end_k, k)
                k += 1
            elif i1 < len(s):
                # empty window: jump to the first window that holds the next event (time ∝ events)
                t_next = int(s.t[i1])
                k = max(k + 1, (t_next - t_first - window_us) // stride_us + 1)
            else:
                k += 1
        # keep what window k (and later) can need: events from its lower time bound, minus min_events before
        lower = int(np.searchsorted(s.t, t_first + k * stride_us, side="left"))
        buf.drop_before(max(buf.offset + lower - keep_before, buf.offset))


def iter_windows(
    stream_or_path: EventStream | str | PathLike[str],
    window_us: int = 2000,
    stride_us: int = 1000,
    min_events: int | None = None,
    count: int | None = None,
    chunk_events: int = DEFAULT_CHUNK_EVENTS,
    skip_empty: bool = False,
    count_stride: int | None = None,
    **read_options: Any,
) -> Iterator[Window]:
    """Yield :class:`Window` s in temporal order (deterministic).

    Time windows (default) follow :func:`window_bounds`; with ``count`` set, windows of ``count`` consecutive
    events every ``count_stride`` events (default ``count // 2``; see :func:`count_window_bounds`;
    ``window_us``, ``stride_us`` and ``min_events`` are then ignored).
    An :class:`EventStream` is windowed in memory (window events are views). A path is read lazily in chunks
    of ``chunk_events`` through ``ev2hands.events.readers``, keeping only the events a later window can still
    need, so memory is bounded by about one window plus one chunk; results equal the in-memory path.
    ``read_options`` (``format=``, ``columns=``, ``time_unit=``, ...) go to
    :func:`ev2hands.events.readers.iter_event_chunks` and are only accepted with a path.
    ``skip_empty=True`` drops windows without events (indices ``k`` keep counting, so they show the gaps);
    by default empty windows are yielded with an empty stream.
    """
    window_us, stride_us, min_events, count, count_stride = _check_window_args(
        window_us, stride_us, min_events, count, count_stride
    )
    chunk_events = _check_positive("chunk_events", chunk_events)
    if isinstance(stream_or_path, EventStream):
        if read_options:
            raise ValueError(
                f"iter_windows: reader option(s) {sorted(read_options)} need a file path, not an EventStream"
            )
        yield from _windows_in_memory(
            stream_or_path, window_us, stride_us, min_events, count, count_stride, skip_empty
        )
        return
    if not isinstance(stream_or_path, (str, PathLike)):
        raise ValueError(
            f"iter_windows expects an EventStream or a file path, got {type(stream_or_path).__name__}"
        )
    from .readers import iter_event_chunks

    path = Path(stream_or_path)
    chunks = iter_event_chunks(path, chunk_events=chunk_events, **read_options)
    try:
        yield from _windows_streamed(
            chunks, window_us, stride_us, min_events, count, count_stride, skip_empty
        )
    except ValueError as err:
        if str(path) in str(err):
            raise
        raise ValueError(f"{path}: {err}") from err


def iter_windows_from_chunks(
    chunks: Iterable[EventStream],
    window_us: int = 2000,
    stride_us: int = 1000,
    min_events: int | None = None,
    count: int | None = None,
    skip_empty: bool = False,
    count_stride: int | None = None,
    stats: dict[str, int] | None = None,
) -> Iterator[Window]:
    """Like :func:`iter_windows` over an iterable of time-ordered chunks (lazy; used for paths and tests).

    ``stats``, if given, receives ``max_buffered``: the most events held at once (buffer incl. new chunk).
    """
    window_us, stride_us, min_events, count, count_stride = _check_window_args(
        window_us, stride_us, min_events, count, count_stride
    )
    yield from _windows_streamed(
        chunks, window_us, stride_us, min_events, count, count_stride, skip_empty, stats
    )
