"""Causal, batched time windows over a stream of event chunks (the tracker's windowing stage).

Window ``k`` predicts ``t_end_k = t_origin + window_us + k·stride_us`` (``t_origin`` = first event unless
given) from the events of ``[t_end_k − window_us, t_end_k)``, extended backwards to at least
``min_events`` events — exactly :func:`ev2hands.events.windows.window_bounds` over the whole stream (tested).
A window is emitted once it is complete, i.e. once an event at ``t ≥ t_end_k`` arrived (or the caller
declared the time ``now_us`` reached, or the stream ended), so every window uses only events before the
time it predicts. Windows leave in fixed batches of ``batch_size`` (window ``k`` is always in batch
``k // batch_size``), whatever the chunking; :meth:`StreamWindower.flush` emits a partial batch for
low-latency live use.

Long silences: with ``gap_age_us`` set, a window whose newest event is more than ``max(gap_age_us,
window_us)`` older than its end is a **no-data window** (no event inside it; the tracker's
``max_event_age_us`` rule makes it invalid whatever the backward extension adds). Whole batches of such
windows, at least ``gap_min_steps`` windows in a row, leave as one :class:`NoDataSpan` instead of batches,
so time and memory follow the events and the windows with data, not the time span (a single timestamp far
in the future no longer means 10^8 windows).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ev2hands.events.windows import window_bounds

__all__ = ["NoDataSpan", "StreamWindower", "WindowBatch"]


@dataclass(frozen=True)
class WindowBatch:
    """Consecutive windows ``first_index .. first_index + B - 1`` over a slice of the stream.

    ``x, y`` (N,) uint16 (training-camera pixels), ``t`` (N,) int64 µs, ``p`` (N,) int8; ``starts, ends``
    (B,) int64 index bounds into those arrays; ``t_end_us`` (B,) int64 predicted times.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    t_end_us: np.ndarray
    first_index: int

    def __len__(self) -> int:
        return len(self.t_end_us)


@dataclass(frozen=True)
class NoDataSpan:
    """Windows ``first_index .. first_index + num_steps - 1`` (ends ``t_first_us + i·stride_us`` µs), all
    no-data windows of one silence; each holds ``num_events`` events (the same for all: the backward
    extension to ``min_events`` reaches the same old events)."""

    first_index: int
    num_steps: int
    t_first_us: int
    stride_us: int
    num_events: int

    @property
    def t_last_us(self) -> int:
        """End of the span's last window (µs)."""
        return self.t_first_us + (self.num_steps - 1) * self.stride_us


class StreamWindower:
    """Incremental windowing: ``push(x, y, t, p)``, ``flush``, ``finish`` return lists of
    :class:`WindowBatch` (and :class:`NoDataSpan` with ``gap_age_us`` set, see the module docstring).

    ``history_us`` keeps that much extra time before each window's end available in the batch arrays (LNES
    needs the last 100 ms). Memory: the events of one batch of windows plus one chunk.
    """

    def __init__(
        self,
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = 2048,
        batch_size: int = 64,
        t_origin_us: int | None = None,
        history_us: int = 0,
        gap_age_us: int | None = None,
        gap_min_steps: int | None = 1000,
    ) -> None:
        for name, value in (("window_us", window_us), ("stride_us", stride_us), ("batch_size", batch_size)):
            if int(value) != value or int(value) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if min_events is not None and (int(min_events) != min_events or min_events <= 0):
            raise ValueError(f"min_events must be a positive integer or None, got {min_events!r}")
        self.window_us, self.stride_us, self.batch_size = int(window_us), int(stride_us), int(batch_size)
        self.min_events = None if min_events is None else int(min_events)
        self.history_us = max(int(history_us), 0)
        if gap_min_steps is not None and (int(gap_min_steps) != gap_min_steps or gap_min_steps <= 0):
            raise ValueError(f"gap_min_steps must be a positive integer or None, got {gap_min_steps!r}")
        self.gap_age_us = None if gap_age_us is None or gap_min_steps is None else int(gap_age_us)
        self.gap_min_steps = None if gap_min_steps is None else int(gap_min_steps)
        self._t_dropped: int | None = None  # newest event dropped by _trim (the last one before the buffer)
        self.t_origin = None if t_origin_us is None else int(t_origin_us)
        self.next_k = 0
        self._x = np.zeros(0, np.uint16)
        self._y = np.zeros(0, np.uint16)
        self._t = np.zeros(0, np.int64)
        self._p = np.zeros(0, np.int8)
        self._t_last: int | None = None
        self.done = False

    def _t_end(self, k: int) -> int:
        assert self.t_origin is not None
        return self.t_origin + self.window_us + k * self.stride_us

    def _num_complete(self, limit_us: int | None) -> int:
        """Windows ``k`` with ``t_end_k <= limit_us``."""
        if self.t_origin is None or limit_us is None:
            return 0
        return max((int(limit_us) - self.t_origin - self.window_us) // self.stride_us + 1, 0)

    def push(
        self, x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray, now_us: int | None = None
    ) -> list[WindowBatch]:
        """Add a time-ordered chunk; returns the full batches it completed. ``now_us`` declares that every
        event before it has arrived (windows ending at or before it complete even in a silent gap)."""
        if self.done:
            raise RuntimeError("StreamWindower: push after finish()")
        if len(t):
            t = np.asarray(t, np.int64)
            if self._t_last is not None and int(t[0]) < self._t_last:
                raise ValueError(
                    f"event timestamps must be non-decreasing across chunks: {int(t[0])} µs follows "
                    f"{self._t_last} µs"
                )
            if np.any(np.diff(t) < 0):
                raise ValueError("event timestamps must be non-decreasing within a chunk")
            if self.t_origin is None:
                self.t_origin = int(t[0])
            self._x = np.concatenate([self._x, np.asarray(x, np.uint16)])
            self._y = np.concatenate([self._y, np.asarray(y, np.uint16)])
            self._t = np.concatenate([self._t, t])
            self._p = np.concatenate([self._p, np.asarray(p, np.int8)])
            self._t_last = int(t[-1])
        limit = self._t_last
        if now_us is not None:
            if self._t_last is not None and int(now_us) < self._t_last:
                raise ValueError(f"now_us={now_us} lies before the last event ({self._t_last} µs)")
            limit = int(now_us) if limit is None else max(limit, int(now_us))
        return self._emit(self._num_complete(limit), full_only=True)

    def flush(self) -> list[WindowBatch]:
        """Emit every complete window now, the last batch possibly partial (live pipelines)."""
        return self._emit(self._num_complete(self._t_last), full_only=False)

    def finish(self) -> list[WindowBatch]:
        """End of stream: windows with ``t_end_k <= t_last + 1`` complete (as ``window_bounds``)."""
        self.done = True
        limit = None if self._t_last is None else self._t_last + 1
        return self._emit(self._num_complete(limit), full_only=False)

    def _emit(self, num_complete: int, full_only: bool) -> list[WindowBatch | NoDataSpan]:
        out: list[WindowBatch | NoDataSpan] = []
        while num_complete > self.next_k:
            k0 = self.next_k
            span = self._no_data_span(k0, num_complete)
            if span is not None:
                out.append(span)
                self.next_k = k0 + span.num_steps
                self._trim()
                continue
            # batches never straddle a multiple of batch_size, so window k is always in batch k // B
            k1 = min(num_complete, (k0 // self.batch_size + 1) * self.batch_size)
            if full_only and k1 % self.batch_size != 0:
                break
            out.append(self._batch(k0, k1))
            self.next_k = k1
            self._trim()
        return out

    def _no_data_span(self, k0: int, num_complete: int) -> NoDataSpan | None:
        """The run of whole no-data batches starting at window ``k0`` (a batch start), if long enough."""
        if self.gap_age_us is None or self.gap_min_steps is None or k0 % self.batch_size:
            return None
        t_end0 = self._t_end(k0)
        j = int(np.searchsorted(self._t, t_end0, side="left"))  # events before window k0's end: [:j]
        t_prev = int(self._t[j - 1]) if j else self._t_dropped
        if t_prev is not None and t_end0 - t_prev <= max(self.gap_age_us, self.window_us):
            return None
        k_stop = num_complete  # windows k0 .. k_stop-1 are complete
        if j < len(self._t):  # windows ending at or before the next event hold the same (old) events
            k_stop = min(k_stop, k0 + (int(self._t[j]) - t_end0) // self.stride_us + 1)
        num = (k_stop - k0) // self.batch_size * self.batch_size
        if num < self.gap_min_steps:
            return None
        # no event lies in the windows themselves; the backward extension reaches min_events old ones
        # (_trim keeps at least min_events events before window k0's end whenever it dropped any)
        held = 0 if self.min_events is None else min(self.min_events, j)
        return NoDataSpan(k0, num, t_end0, self.stride_us, held)

    def _batch(self, k0: int, k1: int) -> WindowBatch:
        t_first_end, t_last_end = self._t_end(k0), self._t_end(k1 - 1)
        starts, ends, t_end = window_bounds(
            self._t, self.window_us, self.stride_us, self.min_events,
            t_start_us=t_first_end - self.window_us, t_end_us=t_last_end,
        )  # fmt: skip
        assert len(t_end) == k1 - k0, (len(t_end), k0, k1)
        if self.history_us:
            hist = np.searchsorted(self._t, t_end - self.history_us, side="left")
            lo = int(min(starts.min(), hist.min()))
        else:
            lo = int(starts.min())
        hi = int(ends.max())
        return WindowBatch(
            self._x[lo:hi], self._y[lo:hi], self._t[lo:hi], self._p[lo:hi], starts - lo, ends - lo, t_end, k0
        )

    def _trim(self) -> None:
        """Drop events that no later window can use (keeping ``min_events`` before its end, and history)."""
        if self.t_origin is None or not len(self._t):
            return
        t_next = self._t_end(self.next_k)
        lower = t_next - self.window_us - self.history_us
        keep = int(np.searchsorted(self._t, lower, side="left"))
        if self.min_events is not None:
            end_next = int(np.searchsorted(self._t, t_next, side="left"))
            keep = min(keep, max(end_next - self.min_events, 0))
        if keep > 0:
            self._t_dropped = int(self._t[keep - 1])
            self._x, self._y, self._t, self._p = (a[keep:] for a in (self._x, self._y, self._t, self._p))
