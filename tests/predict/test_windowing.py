"""Causal batched windowing equals window_bounds over the whole stream, whatever the chunking."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events.windows import window_bounds
from ev2hands.predict.windowing import StreamWindower

from .conftest import make_stream


def _collect(stream, chunk: int, batch: int = 16, min_events: int | None = 2048, flush_every: bool = False):
    w = StreamWindower(2000, 1000, min_events, batch)
    out = []
    for i in range(0, len(stream), chunk):
        c = stream[i : i + chunk]
        out += w.push(c.x, c.y, c.t, c.p)
        if flush_every:
            out += w.flush()
    out += w.finish()
    return out


@pytest.mark.parametrize("chunk", [777, 5000, 10**7])
@pytest.mark.parametrize("min_events", [None, 2048])
def test_windows_equal_window_bounds(chunk: int, min_events: int | None) -> None:
    s = make_stream(duration_us=40_000, rate_per_ms=500, gaps=[(15_000, 25_000)])
    starts, ends, t_end = window_bounds(s.t, 2000, 1000, min_events)
    batches = _collect(s, chunk, min_events=min_events)
    got_t = np.concatenate([b.t_end_us for b in batches])
    np.testing.assert_array_equal(got_t, t_end)
    # same events per window: compare the timestamps of each window
    k = 0
    for b in batches:
        for j in range(len(b)):
            np.testing.assert_array_equal(b.t[b.starts[j] : b.ends[j]], s.t[starts[k] : ends[k]])
            assert np.all(b.t[b.starts[j] : b.ends[j]] < b.t_end_us[j])  # causal
            k += 1
    assert [b.first_index for b in batches] == list(range(0, len(t_end), 16))


def test_fixed_batches_whatever_the_chunking_and_flushes() -> None:
    s = make_stream(duration_us=30_000, rate_per_ms=800)
    a = _collect(s, 10**7)
    b = _collect(s, 333, flush_every=True)
    ta = np.concatenate([x.t_end_us for x in a])
    tb = np.concatenate([x.t_end_us for x in b])
    np.testing.assert_array_equal(ta, tb)
    # flushed batches never straddle a batch boundary
    for x in b:
        assert x.first_index // 16 == (x.first_index + len(x) - 1) // 16


def test_now_us_completes_silent_windows_and_rejects_time_going_back() -> None:
    w = StreamWindower(2000, 1000, None, 4)
    s = make_stream(duration_us=3000, rate_per_ms=100)
    assert w.push(s.x, s.y, s.t, s.p) == []
    out = w.push(s.x[:0], s.y[:0], s.t[:0], s.p[:0], now_us=int(s.t[0]) + 10_000)
    assert sum(len(b) for b in out) == 8  # two full batches of the 9 windows ending by now
    with pytest.raises(ValueError, match="non-decreasing"):
        w.push(s.x[:1], s.y[:1], s.t[:1], s.p[:1])
    with pytest.raises(ValueError, match="positive integer"):
        StreamWindower(0)
