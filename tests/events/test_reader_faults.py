"""Readers never wrap numbers, never allocate what the file does not hold; windowing stays lazy.

Also the new-user cases of issue 9 §5: a text file renamed ``.raw``, a directory, a garbage ``.txt``.
"""

from __future__ import annotations

import numpy as np
import numpy.lib.format as npformat
import pytest

from ev2hands.events import EventStream
from ev2hands.events.readers import iter_event_chunks, read_ev2hands_r, read_events, write_events
from ev2hands.events.windows import iter_windows, window_bounds

EVENT_DTYPE = [("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")]


def _structured(dtype: list, **columns: np.ndarray) -> np.ndarray:
    n = len(next(iter(columns.values())))
    arr = np.zeros(n, dtype=dtype)
    for name, values in columns.items():
        arr[name] = values
    return arr


# --- numbers that would wrap ---------------------------------------------------------------------------


def test_uint64_timestamps_beyond_int64_are_refused(tmp_path):
    path = tmp_path / "u64.npy"
    np.save(path, _structured([("x", "<u2"), ("y", "<u2"), ("t", "<u8"), ("p", "i1")],
                              t=np.array([1, 2**63, 2**64 - 1], np.uint64)))  # fmt: skip
    with pytest.raises(ValueError, match=r"u64.npy: field 't' holds 18446744073709551615"):
        read_events(path, width=10, height=10)


def test_float_timestamps_beyond_int64_are_refused(tmp_path):
    path = tmp_path / "f.npy"
    np.save(path, _structured([("x", "<f8"), ("y", "<f8"), ("t", "<f8"), ("p", "i1")], t=[1.0, 1e19, 2e19]))
    with pytest.raises(ValueError, match=r"f.npy: field 't' holds 1e\+19"):
        read_events(path, width=10, height=10)
    # seconds that become too many µs are refused too (the unit scaling would overflow)
    np.save(path, _structured([("x", "<f8"), ("y", "<f8"), ("t", "<f8"), ("p", "i1")], t=[1.0, 1e13]))
    with pytest.raises(ValueError, match=r"field 't' holds 10000000000000.0 s"):
        read_events(path, width=10, height=10, time_unit="s")


def test_int_timestamps_scaled_to_us_cannot_overflow(tmp_path):
    path = tmp_path / "ms.npz"
    np.savez(path, x=np.zeros(2, np.uint16), y=np.zeros(2, np.uint16), t=np.array([0, 2**61], np.int64),
             p=np.ones(2, np.int8), width=np.array(4), height=np.array(4))  # fmt: skip
    with pytest.raises(ValueError, match=r"ms.npz: field 't' holds 2305843009213693952 ms"):
        read_events(path, time_unit="ms")


def test_coordinates_that_do_not_fit_uint16_are_refused(tmp_path):
    path = tmp_path / "wide.npy"
    np.save(path, _structured([("x", "<i8"), ("y", "<i8"), ("t", "<i8"), ("p", "i1")], x=[1, 65541, 69999]))
    with pytest.raises(ValueError, match=r"wide.npy: width=70000 is outside 1..65536"):
        read_events(path, width=70000, height=10)
    with pytest.raises(ValueError, match=r"wide.npy: width=70000 is outside"):  # inferred from max + 1
        read_events(path)
    # within a legal sensor nothing wraps: x = 65541 is dropped as outside, not stored as 5
    with pytest.warns(UserWarning, match="outside the 65536x10 sensor"):
        stream = read_events(path, width=65536, height=10)
    assert stream.x.tolist() == [1]


@pytest.mark.parametrize("infer", [False, True])
def test_nan_coordinates_name_the_file_and_field(tmp_path, infer):
    path = tmp_path / "nan.npy"
    np.save(path, _structured([("x", "<f8"), ("y", "<f8"), ("t", "<i8"), ("p", "i1")], x=[1.0, np.nan, 2.0]))
    size = {} if infer else {"width": 10, "height": 10}
    with pytest.raises(ValueError, match=r"nan.npy: field 'x' holds a non-finite value \(nan\) at event 1"):
        read_events(path, **size)


def test_ev2hands_r_nan_and_wrapping_values(tmp_path):
    import pickle

    events = np.zeros((3, 5))
    events[:, 2] = [10, 20, 30]
    events[1, 0] = np.nan
    data = {"events": events, "joints": np.zeros((1, 2, 21, 3)),
            "camera": {"camera_matrix": np.eye(3), "dist": np.zeros(5)}}  # fmt: skip
    path = tmp_path / "rec.pkl"
    path.write_bytes(pickle.dumps(data))
    with pytest.raises(ValueError, match=r"rec.pkl: field 'events' column\(s\) 0 \(x\) hold NaN"):
        read_ev2hands_r(path)
    events[1, 0] = 0
    events[2, 2] = 1e19
    path.write_bytes(pickle.dumps(data))
    with pytest.raises(ValueError, match=r"rec.pkl: field 'events\[:, 2\] \(t\)' holds 1e\+19"):
        read_ev2hands_r(path)


def test_labels_out_of_uint8_range_are_refused(tmp_path):
    path = tmp_path / "lab.txt"
    path.write_text("4 4\nt x y p label\n1 0 0 1 1\n2 1 1 0 300\n")
    with pytest.raises(ValueError, match=r"lab.txt: field 'label' holds values in \[1, 300\]"):
        read_events(path)


# --- declared sizes larger than the file ---------------------------------------------------------------


def test_npy_header_declaring_more_rows_than_the_file_holds(tmp_path):
    path = tmp_path / "huge.npy"
    with open(path, "wb") as fh:
        npformat.write_array_header_1_0(
            fh, {"descr": EVENT_DTYPE, "fortran_order": False, "shape": (10**12,)}
        )
        fh.write(b"\0" * 100)
    for call in (lambda: read_events(path, width=4, height=4),
                 lambda: next(iter_event_chunks(path, width=4, height=4))):  # fmt: skip
        with pytest.raises(
            ValueError, match=r"huge.npy: the file is truncated or corrupt: its header declares"
        ):
            call()


def test_npz_member_declaring_more_rows_than_it_holds(tmp_path):
    import io
    import zipfile

    member = io.BytesIO()
    npformat.write_array_header_1_0(member, {"descr": "<i8", "fortran_order": False, "shape": (10**11,)})
    member.write(b"\0" * 64)
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("t.npy", member.getvalue())
        for name in ("x", "y", "p"):
            buf = io.BytesIO()
            np.save(buf, np.zeros(8, np.int16))
            zf.writestr(f"{name}.npy", buf.getvalue())
    with pytest.raises(ValueError, match=r"huge.npz \[member t.npy\]: the file is truncated or corrupt"):
        read_events(path, width=4, height=4)


def test_truncated_npy_is_a_clear_error(tmp_path):
    path = tmp_path / "cut.npy"
    stream = EventStream.from_arrays(
        np.arange(100) % 4, np.arange(100) % 4, np.arange(100), np.ones(100), 4, 4
    )
    write_events(path, stream)
    path.write_bytes(path.read_bytes()[:-50])
    with pytest.raises(ValueError, match=r"cut.npy: the file is truncated or corrupt"):
        read_events(path, width=4, height=4)


def test_object_arrays_in_event_files_are_refused_before_loading(tmp_path):
    path = tmp_path / "obj.npy"
    np.save(path, np.array([1, "a"], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=r"obj.npy: the array has dtype object .*never loaded"):
        read_events(path, width=4, height=4)


# --- new-user mistakes (issue 9 §5) --------------------------------------------------------------------


def test_text_renamed_raw_is_not_evt3(tmp_path):
    path = tmp_path / "notes.raw"
    path.write_text("hello world\nthis is a text file\n")
    with pytest.raises(ValueError, match=r"notes.raw: the content is not EVT 3.0: no '% key value' header"):
        read_events(path)


def test_raw_with_header_but_garbage_words_is_not_evt3(tmp_path):
    path = tmp_path / "junk.raw"
    path.write_bytes(b"% evt 3.0\n% geometry 640x480\n" + bytes([0xFF, 0x9F]) * 200)  # reserved word type 0x9
    with pytest.raises(
        ValueError, match=r"junk.raw: the content is not EVT 3.0 data: 200 word\(s\) decoded to 0"
    ):
        read_events(path)


def test_directory_says_it_is_a_directory(tmp_path):
    (tmp_path / "rec").mkdir()
    with pytest.raises(ValueError, match=r"rec: is a directory, expected an event file"):
        read_events(tmp_path / "rec")
    (tmp_path / "rec.npz").mkdir()
    with pytest.raises(ValueError, match=r"rec.npz: is a directory"):
        read_events(tmp_path / "rec.npz")


def test_garbage_text_says_it_is_not_numeric_rows(tmp_path):
    path = tmp_path / "garbage.txt"
    path.write_text("foo bar baz\nqux quux\n")
    with pytest.raises(ValueError, match=r"garbage.txt: the content is not numeric event rows") as info:
        read_events(path)
    assert "columns=" not in str(info.value)
    path.write_text("1 2 3 1\nfoo bar baz qux\n")
    with pytest.raises(ValueError, match=r"garbage.txt: the content is not numeric event rows"):
        read_events(path)


# --- windowing: lazy, and jumps over empty time ---------------------------------------------------------


def _stream(t: list[int] | np.ndarray) -> EventStream:
    t = np.asarray(t, np.int64)
    n = len(t)
    return EventStream.from_arrays(np.arange(n) % 8, np.arange(n) % 8, t, np.ones(n), 8, 8)


def test_window_bounds_refuses_absurd_window_counts():
    with pytest.raises(ValueError, match=r"windows of stride 1000 µs .*timestamps look corrupt"):
        window_bounds(np.array([0, 2**61], np.int64))


def test_outlier_far_in_time_with_skip_empty_does_not_hang(tmp_path):
    # one outlier at t = 1e11 µs: 10^8 windows of span, visited in time proportional to the events
    t = np.r_[np.arange(0, 5000, 10), [100_000_000_000 - 1]]
    stream = _stream(t)
    wins = list(iter_windows(stream, 2000, 1000, skip_empty=True))
    # dense part (t < 5000): windows ending at 2000 .. 6000 µs; the outlier: the window ending at 1e11 µs
    assert [w.index for w in wins] == [0, 1, 2, 3, 4, 99_999_998]
    assert wins[-1].t_end_us == 100_000_000_000 and wins[-1].events.t.tolist() == [t[-1]]
    path = tmp_path / "outlier.npz"
    write_events(path, stream)
    from_file = list(iter_windows(path, 2000, 1000, skip_empty=True, chunk_events=64))
    assert [(w.index, w.t_end_us, len(w.events)) for w in from_file] == [
        (w.index, w.t_end_us, len(w.events)) for w in wins
    ]


def test_span_of_the_whole_int64_range_is_lazy(tmp_path):
    t = np.array([-(2 * 10**18), -(2 * 10**18) + 5, 0, 2 * 10**18 - 1], np.int64)  # near ±2^61
    stream = _stream(t)
    first = next(iter(iter_windows(stream, 2000, 1000)))  # no skip: still lazy, first window at once
    assert first.index == 0 and len(first.events) == 2
    wins = list(iter_windows(stream, 2000, 1000, skip_empty=True))
    # t = 0 lies in 2 windows; the last event in the last one (t_end = t_last + 1)
    assert [len(w.events) for w in wins] == [2, 1, 1, 1]
    assert wins[-1].t_end_us == 2 * 10**18 and wins[-1].events.t.tolist() == [2 * 10**18 - 1]
    assert [w.events.t.tolist() for w in wins[1:3]] == [[0], [0]]


@pytest.mark.parametrize("window_us, stride_us", [(2000, 1000), (1000, 3000), (2500, 700)])
def test_lazy_skip_empty_equals_the_exhaustive_definition(window_us, stride_us):
    rng = np.random.default_rng(window_us + stride_us)
    bursts = [rng.integers(a, a + 3000, 40) for a in (0, 50_000, 51_000, 400_000, 400_500)]
    t = np.sort(np.concatenate(bursts))
    stream = _stream(t)
    starts, ends, t_ends = window_bounds(t, window_us, stride_us)
    expected = [
        (k, int(t_ends[k]), int(starts[k]), int(ends[k])) for k in range(len(starts)) if ends[k] > starts[k]
    ]
    got = [(w.index, w.t_end_us) for w in iter_windows(stream, window_us, stride_us, skip_empty=True)]
    assert got == [(k, te) for k, te, _, _ in expected]
    chunks = [stream[i : i + 17] for i in range(0, len(stream), 17)]
    from ev2hands.events.windows import iter_windows_from_chunks

    streamed = list(iter_windows_from_chunks(chunks, window_us, stride_us, skip_empty=True))
    assert [(w.index, w.t_end_us) for w in streamed] == got
    for w, (_, _, s, e) in zip(streamed, expected, strict=True):
        np.testing.assert_array_equal(w.events.t, t[s:e])


def test_hdf5_event_file_with_a_corrupt_chunk_names_the_file(tmp_path):
    import h5py

    path = tmp_path / "rec.h5"
    n = 5000
    stream = EventStream.from_arrays(
        np.arange(n) % 300, np.arange(n) % 200, np.arange(n) * 10, np.ones(n), 346, 260
    )
    write_events(path, stream)
    with h5py.File(path, "r") as f:
        offset = f["events/x"].id.get_chunk_info(0).byte_offset
    data = bytearray(path.read_bytes())
    for k in range(16):  # scramble the compressed chunk's first bytes
        data[offset + 8 + k] ^= 0x5A
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"rec.h5: cannot read events 0\.\.5000"):
        read_events(path)
