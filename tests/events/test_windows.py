"""Time and count windows: bounds, the backwards min_events rule, lazy streaming equal to in-memory."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from ev2hands.events.stream import EventStream
from ev2hands.events.windows import (
    count_window_bounds,
    iter_windows,
    iter_windows_from_chunks,
    window_bounds,
)

W, H = 346, 260


def make_stream(n: int = 20_000, seed: int = 0, gap: tuple[int, int] | None = None) -> EventStream:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 3, n)).astype(np.int64) + 1_000_000
    if gap is not None:  # a silent stretch: no events in [gap[0], gap[1]) relative to t[0]
        t = np.where(t - t[0] >= gap[0], t + (gap[1] - gap[0]), t)
    return EventStream.from_arrays(
        rng.integers(0, 346, n),
        rng.integers(0, 260, n),
        t,
        rng.choice([-1, 1], n),
        346,
        260,
        label=rng.integers(0, 3, n),
    )


def brute_force_bounds(t, window_us, stride_us, min_events=None):
    t0, t1 = int(t[0]), int(t[-1]) + 1
    out = []
    k = 0
    while t0 + window_us + k * stride_us <= t1:
        end_t = t0 + window_us + k * stride_us
        members = np.flatnonzero((t >= end_t - window_us) & (t < end_t))
        end = int(np.count_nonzero(t < end_t))
        start = int(members[0]) if len(members) else end
        if min_events is not None and end - start < min_events:
            start = max(end - min_events, 0)
        out.append((start, end, end_t))
        k += 1
    return np.array(out, np.int64).reshape(-1, 3)


@pytest.mark.parametrize("min_events", [None, 50, 2048])
def test_window_bounds_match_brute_force(min_events):
    s = make_stream(5000, gap=(3000, 9000))
    starts, ends, t_end = window_bounds(s.t, 2000, 1000, min_events)
    ref = brute_force_bounds(s.t, 2000, 1000, min_events)
    np.testing.assert_array_equal(np.stack([starts, ends, t_end], 1), ref)
    assert starts.dtype == ends.dtype == t_end.dtype == np.int64


def test_windows_cover_half_open_interval_and_step_by_stride():
    s = make_stream(3000)
    starts, ends, t_end = window_bounds(s.t, 2000, 1000)
    assert np.all(np.diff(t_end) == 1000)
    assert t_end[0] == s.t[0] + 2000
    for k in range(len(starts)):
        w = s.t[starts[k] : ends[k]]
        assert np.all((w >= t_end[k] - 2000) & (w < t_end[k]))
        # nothing left out: the neighbours are outside the interval
        if starts[k] > 0:
            assert s.t[starts[k] - 1] < t_end[k] - 2000
        if ends[k] < len(s):
            assert s.t[ends[k]] >= t_end[k]


def test_min_events_extends_backwards_and_keeps_the_end():
    s = make_stream(5000)
    plain = window_bounds(s.t, 500, 1000)
    ext = window_bounds(s.t, 500, 1000, min_events=2048)
    np.testing.assert_array_equal(ext[1], plain[1])  # same end index
    np.testing.assert_array_equal(ext[2], plain[2])  # same predicted time
    assert np.all(ext[0] <= plain[0])  # only earlier events added
    sizes = ext[1] - ext[0]
    enough = plain[1] >= 2048
    assert np.all(sizes[enough] >= 2048)
    assert np.all(s.t[ext[0][enough]] < plain[2][enough])  # all events before the predicted time
    # short windows early in the stream start at the first event
    assert np.all(ext[0][~enough] == 0)


def test_explicit_bounds_and_empty_windows():
    t = np.array([10, 11, 12, 5000, 5001], np.int64)
    starts, ends, t_end = window_bounds(t, 1000, 1000, t_start_us=0, t_end_us=6000)
    np.testing.assert_array_equal(t_end, [1000, 2000, 3000, 4000, 5000, 6000])
    np.testing.assert_array_equal(ends - starts, [3, 0, 0, 0, 0, 2])
    assert window_bounds(np.zeros(0, np.int64))[0].shape == (0,)
    # span shorter than one window → no windows
    assert len(window_bounds(np.array([0, 10]), 2000, 1000)[0]) == 0


def test_bad_window_arguments():
    t = np.arange(10)
    with pytest.raises(ValueError, match="window_us"):
        window_bounds(t, 0)
    with pytest.raises(ValueError, match="stride_us"):
        window_bounds(t, 10, -1)
    with pytest.raises(ValueError, match="integer"):
        window_bounds(t.astype(float))
    with pytest.raises(ValueError, match="count"):
        count_window_bounds(t, 0)


def test_count_windows():
    t = np.arange(0, 10_000, 2, dtype=np.int64)  # 5000 events
    starts, ends, t_end = count_window_bounds(t, 2048, 1000)
    np.testing.assert_array_equal(starts, [0, 1000, 2000])
    assert np.all(ends - starts == 2048)
    np.testing.assert_array_equal(t_end, t[ends - 1] + 1)
    s2, _, te2 = count_window_bounds(5000, 2048)  # default stride count // 2
    np.testing.assert_array_equal(s2, [0, 1024, 2048])
    assert np.all(te2 == -1)
    assert len(count_window_bounds(100, 2048)[0]) == 0


def test_iter_windows_in_memory_matches_bounds_and_skip_empty():
    s = make_stream(4000, gap=(2000, 8000))
    starts, ends, t_end = window_bounds(s.t, 2000, 1000)
    wins = list(iter_windows(s))
    assert [w.index for w in wins] == list(range(len(starts)))
    for w, a, b, te in zip(wins, starts, ends, t_end):
        assert w.t_end_us == te
        np.testing.assert_array_equal(w.events.t, s.t[a:b])
        np.testing.assert_array_equal(w.events.label, s.label[a:b])
    nonempty = list(iter_windows(s, skip_empty=True))
    assert len(nonempty) == int(np.count_nonzero(ends > starts)) < len(wins)
    assert all(len(w.events) for w in nonempty)
    assert [w.index for w in nonempty] == [int(k) for k in np.flatnonzero(ends > starts)]


def chunked(stream: EventStream, sizes: list[int], pulled: list[int] | None = None) -> Iterator[EventStream]:
    i, j = 0, 0
    while i < len(stream):
        n = sizes[j % len(sizes)]
        if pulled is not None:
            pulled.append(i + n)
        yield stream[i : i + n]
        i += n
        j += 1


def assert_same_windows(a, b):
    assert len(a) == len(b)
    for wa, wb in zip(a, b):
        assert (wa.index, wa.t_end_us) == (wb.index, wb.t_end_us)
        np.testing.assert_array_equal(wa.events.t, wb.events.t)
        np.testing.assert_array_equal(wa.events.x, wb.events.x)
        np.testing.assert_array_equal(wa.events.p, wb.events.p)
        np.testing.assert_array_equal(wa.events.label, wb.events.label)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"min_events": 2048},
        {"window_us": 700, "stride_us": 300, "min_events": 100, "skip_empty": True},
        {"count": 2048},
        {"count": 500, "count_stride": 333},
    ],
)
@pytest.mark.parametrize("sizes", [[1], [777], [5000, 3, 0, 12000]])
def test_streamed_windows_equal_in_memory(kwargs, sizes):
    s = make_stream(20_000, gap=(10_000, 16_000))
    if sizes == [1]:
        s = s[:8000]
    ref = list(iter_windows(s, **kwargs))
    got = list(iter_windows_from_chunks(chunked(s, sizes), **kwargs))
    assert len(ref) > 3
    assert_same_windows(got, ref)


def test_streaming_is_lazy_and_memory_bounded():
    s = make_stream(200_000)  # ~200 ms of events at ~1 event/µs
    pulled: list[int] = []
    stats: dict[str, int] = {}
    it = iter_windows_from_chunks(chunked(s, [1000], pulled), 2000, 1000, min_events=2048, stats=stats)
    first = [next(it) for _ in range(5)]
    assert first[-1].index == 4
    assert pulled[-1] < 10_000  # only the beginning of the stream was read
    for _ in it:
        pass
    # window (~2000 events) + min_events + one chunk, not the 200k events of the stream
    assert stats["max_buffered"] < 2000 + 2048 + 2 * 1000 + 500


def test_streaming_rejects_unsorted_chunks():
    s = make_stream(3000)
    chunks = [s[1500:], s[:1500]]
    with pytest.raises(ValueError, match="non-decreasing"):
        list(iter_windows_from_chunks(chunks))


def test_iter_windows_from_path_equals_in_memory(tmp_path):
    numpy_io = pytest.importorskip("ev2hands.events.readers.numpy_io")
    s = make_stream(30_000)
    path = tmp_path / "events.npz"
    numpy_io.write_npz(path, s)
    ref = list(iter_windows(s, min_events=2048))
    got = list(iter_windows(path, min_events=2048, chunk_events=4096))
    assert len(ref) > 10
    assert_same_windows(got, ref)


def test_iter_windows_from_path_passes_reader_options(tmp_path):
    s = make_stream(30_000)
    path = tmp_path / "plain.npy"  # plain (5, N) table in t, x, y, p, label order: needs columns=
    np.save(path, np.stack([s.t, s.x, s.y, s.p, s.label]).astype(np.int64))
    ref = list(iter_windows(s, min_events=1024))
    it = iter_windows(path, min_events=1024, chunk_events=2048, columns="txypl", width=W, height=H)
    first = next(it)
    assert_same_windows([first, *it], ref)
    with pytest.raises(ValueError, match="does not accept option"):
        next(iter_windows(path, columns="txypl", width=W, height=H, nonsense=1))
    with pytest.raises(ValueError, match="need a file path"):
        next(iter_windows(s, columns="txyp"))


def test_iter_windows_rejects_other_inputs():
    with pytest.raises(ValueError, match="EventStream or a file path"):
        list(iter_windows(np.zeros(3)))  # type: ignore[arg-type]
