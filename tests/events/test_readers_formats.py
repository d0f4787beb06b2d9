"""Readers on small files written by the tests: every layout and option of each format."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from ev2hands.events import EventStream, iter_event_chunks, read_events
from ev2hands.events.readers import EventReaderWarning, write_events
from ev2hands.events.readers.evt3 import decode_evt3_words, read_evt3


def _stream(n=500, width=64, height=48, seed=0, label=False) -> EventStream:
    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(
        rng.integers(0, width, n),
        rng.integers(0, height, n),
        np.sort(rng.integers(1_000, 900_000, n)),
        rng.choice([-1, 1], n),
        width,
        height,
        rng.integers(0, 3, n) if label else None,
    )


def _same(a: EventStream, b: EventStream, label: bool = False) -> bool:
    fields = ("x", "y", "t", "p") + (("label",) if label else ())
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields) and (a.width, a.height) == (
        b.width,
        b.height,
    )


# --- npy / npz ---------------------------------------------------------------------------------------


def test_npy_structured_aliases_and_01_polarity(tmp_path):
    s = _stream()
    arr = np.empty(len(s), [("timestamp", "<i8"), ("x", "<i2"), ("y", "<i2"), ("polarity", "u1")])
    arr["timestamp"], arr["x"], arr["y"], arr["polarity"] = s.t, s.x, s.y, (s.p > 0)
    np.save(tmp_path / "ev.npy", arr)
    got = read_events(tmp_path / "ev.npy", width=64, height=48)
    assert _same(got, s)
    with pytest.warns(EventReaderWarning, match="inferred width=64, height=48"):
        guessed = read_events(tmp_path / "ev.npy")
    assert (guessed.width, guessed.height) == (int(s.x.max()) + 1, int(s.y.max()) + 1)


@pytest.mark.parametrize("transpose", [False, True])
def test_npy_plain_columns_time_unit_and_y_origin(tmp_path, transpose):
    s = _stream()
    table = np.stack([s.t / 1e6, s.x, s.y, (s.p > 0)], axis=1)  # t in seconds, y as stored
    table[:, 2] = s.height - 1 - s.y  # bottom-left origin (jAER style)
    np.save(tmp_path / "ev.npy", table.T if transpose else table)
    got = read_events(
        tmp_path / "ev.npy", columns="txyp", time_unit="s", y_origin="bottom", width=64, height=48,
        polarity_coding="01",
    )  # fmt: skip
    assert _same(got, s)
    with pytest.raises(ValueError, match="fractional values but time_unit='us'"):
        read_events(tmp_path / "ev.npy", columns="txyp", width=64, height=48)


def test_plain_default_columns_are_xytp_and_five_columns_need_columns(tmp_path):
    s = _stream()
    np.save(tmp_path / "ev.npy", np.stack([s.x, s.y, s.t, s.p], axis=1).astype(np.int64))
    assert _same(read_events(tmp_path / "ev.npy", width=64, height=48), s)
    np.save(tmp_path / "five.npy", np.stack([s.x, s.y, s.t, s.p, s.p], axis=1).astype(np.int64))
    with pytest.raises(ValueError, match="needs columns="):
        read_events(tmp_path / "five.npy", width=64, height=48)
    assert _same(read_events(tmp_path / "five.npy", columns="xytp_", width=64, height=48), s)


def test_time_units_ns_and_ms(tmp_path):
    s = _stream()
    np.save(tmp_path / "ns.npy", np.stack([s.x, s.y, s.t * 1000 + 999, s.p], axis=1))
    assert np.array_equal(read_events(tmp_path / "ns.npy", time_unit="ns", width=64, height=48).t, s.t)
    np.save(tmp_path / "ms.npy", np.stack([s.x, s.y, s.t // 1000, s.p], axis=1))
    assert np.array_equal(
        read_events(tmp_path / "ms.npy", time_unit="ms", width=64, height=48).t, s.t // 1000 * 1000
    )


def test_polarity_coding_rejects_bad_values(tmp_path):
    s = _stream()
    np.save(tmp_path / "ev.npy", np.stack([s.x, s.y, s.t, s.p * 2], axis=1))
    with pytest.raises(ValueError, match="field 'p'"):
        read_events(tmp_path / "ev.npy", width=64, height=48)
    np.save(tmp_path / "pm.npy", np.stack([s.x, s.y, s.t, s.p], axis=1))
    with pytest.raises(ValueError, match="polarity_coding='01'"):
        read_events(tmp_path / "pm.npy", width=64, height=48, polarity_coding="01")


def test_npz_roundtrip_with_labels_and_memmap_chunks(tmp_path):
    s = _stream(label=True)
    write_events(tmp_path / "ev.npz", s)
    assert _same(read_events(tmp_path / "ev.npz"), s, label=True)
    write_events(tmp_path / "ev.npy", s)
    chunks = list(
        iter_event_chunks(tmp_path / "ev.npy", chunk_events=64, block_events=100, width=64, height=48)
    )
    assert _same(EventStream.concatenate(chunks), s, label=True)
    assert [len(c) for c in chunks[:-1]] == [64] * (len(chunks) - 1)


# --- HDF5 --------------------------------------------------------------------------------------------


def test_hdf5_synthetic_shard_layout(tmp_path):
    s = _stream(label=True)
    with h5py.File(tmp_path / "train-00000.h5", "w") as fh:
        for f in ("x", "y", "t", "p", "label"):
            fh.create_dataset(f"events/{f}", data=getattr(s, f), chunks=(128,), compression="gzip")
        fh.create_dataset("camera/K", data=np.eye(3))
        fh["camera/K"].attrs["width"], fh["camera/K"].attrs["height"] = 64, 48
        fh.create_dataset("gt/t", data=np.arange(10))
    assert _same(read_events(tmp_path / "train-00000.h5"), s, label=True)
    chunks = list(iter_event_chunks(tmp_path / "train-00000.h5", chunk_us=50_000, block_events=77))
    assert _same(EventStream.concatenate(chunks), s, label=True)
    assert all((c.t.max() - c.t.min()) < 50_000 for c in chunks)


def test_hdf5_generic_root_and_dsec_layouts(tmp_path):
    s = _stream()
    with h5py.File(tmp_path / "generic.hdf5", "w") as fh:
        fh.attrs["width"], fh.attrs["height"] = 64, 48
        fh["ts"], fh["x"], fh["y"], fh["polarity"] = s.t, s.x, s.y, s.p
    assert _same(read_events(tmp_path / "generic.hdf5"), s)
    offset = 1_600_000_000_000_000
    with h5py.File(tmp_path / "dsec.h5", "w") as fh:
        fh["events/t"] = (s.t - s.t[0]).astype(np.uint32)
        fh["events/x"], fh["events/y"], fh["events/p"] = s.x, s.y, (s.p > 0).astype(np.uint8)
        fh["t_offset"] = np.int64(offset + s.t[0])
        fh["ms_to_idx"] = np.zeros(3, np.uint64)
    got = read_events(tmp_path / "dsec.h5", width=64, height=48)
    assert np.array_equal(got.t, s.t + offset) and np.array_equal(got.p, s.p)


def test_hdf5_two_dimensional_table(tmp_path):
    s = _stream(label=True)
    table = np.stack([s.x, s.y, s.t * 1000, s.p, np.zeros(len(s)), s.label], axis=1).astype(np.int64)
    with h5py.File(tmp_path / "official.h5", "w") as fh:
        fh["event"] = table
    got = read_events(tmp_path / "official.h5", columns="xytp_l", time_unit="ns", width=64, height=48)
    assert _same(got, s, label=True)


def test_hdf5_roundtrip_writer(tmp_path):
    s = _stream(label=True)
    write_events(tmp_path / "rt.h5", s)
    assert _same(read_events(tmp_path / "rt.h5"), s, label=True)


# --- text --------------------------------------------------------------------------------------------


def test_text_rpg_style_seconds_with_size_line(tmp_path):
    s = _stream()
    lines = ["# comment", "64 48"] + [
        f"{t / 1e6:.6f} {x} {y} {int(p > 0)}" for t, x, y, p in zip(s.t, s.x, s.y, s.p)
    ]
    (tmp_path / "events.txt").write_text("\n".join(lines) + "\n")
    assert _same(read_events(tmp_path / "events.txt"), s)


def test_text_xytp_integer_microseconds_csv(tmp_path):
    s = _stream()
    lines = [f"{x},{y},{t},{p}" for t, x, y, p in zip(s.t, s.x, s.y, s.p)]
    (tmp_path / "events.csv").write_text("\n".join(lines))
    assert _same(read_events(tmp_path / "events.csv", columns="xytp", width=64, height=48), s)
    (tmp_path / "named.csv").write_text("x,y,t,p\n" + "\n".join(lines))
    assert _same(read_events(tmp_path / "named.csv", width=64, height=48), s)


def test_text_roundtrip_writer(tmp_path):
    s = _stream()
    write_events(tmp_path / "rt.txt", s)
    assert _same(read_events(tmp_path / "rt.txt"), s)


# --- EVT 3.0 (synthetic words) -------------------------------------------------------------------------


def _w(kind: int, payload: int) -> int:
    return (kind << 12) | payload


def _evt3_file(path, words, header="% evt 3.0\n% format EVT3;height=720;width=1280\n% end\n"):
    path.write_bytes(header.encode() + np.asarray(words, "<u2").tobytes())


def test_evt3_vectors_single_events_and_time():
    words = [
        _w(0x8, 5), _w(0x6, 7),  # t = 5 * 4096 + 7
        _w(0x0, 100),  # y = 100
        _w(0x2, (1 << 11) | 40),  # ON event at x = 40
        _w(0x3, 200),  # vector base x = 200, OFF
        _w(0x4, 0b1000_0000_0101),  # x = 200, 202, 211
        _w(0x5, 0b1000_0001),  # base now 212: x = 212, 219
        _w(0x7, 3), _w(0xE, 1), _w(0xF, 9),  # ignored
        _w(0x6, 8), _w(0x0, (1 << 11) | 5),  # slave-system bit set, y = 5
        _w(0x2, 3),
    ]  # fmt: skip
    x, y, t, p, trig, _ = decode_evt3_words(np.array(words, np.uint16))
    assert x.tolist() == [40, 200, 202, 211, 212, 219, 3]
    assert y.tolist() == [100] * 6 + [5]
    assert t.tolist() == [5 * 4096 + 7] * 6 + [5 * 4096 + 8]
    assert p.tolist() == [1, 0, 0, 0, 0, 0, 0]
    assert len(trig) == 0


def test_evt3_rollover_heartbeat_and_triggers(tmp_path):
    words = [
        _w(0x8, 4095), _w(0x6, 4090), _w(0x0, 1), _w(0x2, 1),
        _w(0x8, 4095), _w(0x2, 2),  # repeated TIME_HIGH (heartbeat) keeps the time
        _w(0xA, (3 << 8) | 1),  # trigger channel 3, rising
        _w(0x8, 0), _w(0x6, 2), _w(0x2, 3),  # 24-bit counter wrapped
    ]  # fmt: skip
    _evt3_file(tmp_path / "roll.raw", words)
    stream, triggers = read_evt3(tmp_path / "roll.raw", return_triggers=True)
    before = 4095 * 4096 + 4090
    assert stream.t.tolist() == [before, before, (1 << 24) + 2]
    assert triggers.tolist() == [(before, 3, 1)]
    assert (stream.width, stream.height) == (1280, 720)


def test_evt3_chunked_state_crosses_block_boundaries(tmp_path):
    rng = np.random.default_rng(3)
    words = []
    for k in range(300):
        words += [_w(0x8, k // 4), _w(0x6, (k % 4) * 1000), _w(0x0, int(rng.integers(0, 720)))]
        words += [_w(0x3, int(rng.integers(0, 1200))), _w(0x4, int(rng.integers(0, 4096))), _w(0x5, 0xFF)]
        words += [_w(0x2, int(rng.integers(0, 1280)))]
    _evt3_file(tmp_path / "blocks.raw", words)
    full = read_events(tmp_path / "blocks.raw")
    chunks = list(iter_event_chunks(tmp_path / "blocks.raw", chunk_events=100, block_words=5))
    assert _same(EventStream.concatenate(chunks), full) and len(full) > 300 * 9


def test_evt3_geometry_header_and_other_versions(tmp_path):
    _evt3_file(tmp_path / "g.raw", [_w(0x8, 1), _w(0x0, 2), _w(0x2, 3)], "% geometry 640x480\n")
    assert (read_events(tmp_path / "g.raw").width, read_events(tmp_path / "g.raw").height) == (640, 480)
    _evt3_file(tmp_path / "v2.raw", [0, 0], "% evt 2.0\n")
    with pytest.raises(ValueError, match=r"EVT 3\.0 only"):
        read_events(tmp_path / "v2.raw")
    _evt3_file(tmp_path / "nosize.raw", [_w(0x8, 1), _w(0x0, 2), _w(0x2, 3)], "% evt 3.0\n")
    with pytest.warns(EventReaderWarning, match="inferred width=4, height=3"):
        read_events(tmp_path / "nosize.raw")


def test_evt3_reserved_words_and_vector_without_base(tmp_path):
    words = [_w(0x8, 1), _w(0x0, 2), _w(0x4, 0xFFF), _w(0x9, 0), _w(0x3, 10), _w(0x5, 1)]
    _evt3_file(tmp_path / "bad.raw", words)
    with pytest.warns(EventReaderWarning, match=r"12 CD event\(s\).*1 word\(s\) of reserved types"):
        stream = read_events(tmp_path / "bad.raw")
    assert stream.x.tolist() == [10]
    with pytest.raises(ValueError, match="strict=True"):
        read_events(tmp_path / "bad.raw", strict=True)


def test_evt3_out_of_sensor_coordinates(tmp_path):
    words = [_w(0x8, 1), _w(0x0, 719), _w(0x2, 1279), _w(0x0, 2000), _w(0x2, 5)]
    _evt3_file(tmp_path / "oob.raw", words)
    with pytest.warns(EventReaderWarning, match=r"dropped 1 of 2 event\(s\) outside the 1280x720"):
        stream = read_events(tmp_path / "oob.raw")
    assert stream.x.tolist() == [1279]
    with pytest.raises(ValueError, match="outside the 1280x720 sensor"):
        read_events(tmp_path / "oob.raw", out_of_bounds="raise")


# --- AEDAT4 written by dv-processing ------------------------------------------------------------------


def test_aedat4_written_by_dv_processing(tmp_path):
    dv = pytest.importorskip("dv_processing")
    s = _stream(n=2000)
    config = dv.io.MonoCameraWriter.EventOnlyConfig("TEST_0001", (s.width, s.height))
    writer = dv.io.MonoCameraWriter(str(tmp_path / "w.aedat4"), config)
    store = dv.EventStore()
    t_abs = s.t + 1_700_000_000_000_000
    for x, y, t, p in zip(s.x.tolist(), s.y.tolist(), t_abs.tolist(), s.p.tolist()):
        store.push_back(t, x, y, p > 0)
    writer.writeEvents(store)
    del writer
    got = read_events(tmp_path / "w.aedat4")
    assert np.array_equal(got.t, t_abs) and np.array_equal(got.x, s.x) and np.array_equal(got.p, s.p)
    assert (got.width, got.height) == (64, 48)
