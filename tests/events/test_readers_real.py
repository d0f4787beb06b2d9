"""Readers against the shared real recordings: figures from each folder's README."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events import EventStream, iter_event_chunks, read_events

# (file, count, first t, last t, x range, y range, ON, OFF, width, height), from the READMEs.
RECORDINGS = [
    ("davis346_newtons_cradle/demo-01.aedat4", 319_512, 1643243628737093, 1643243629248083,
     (0, 345), (0, 259), 166_736, 152_776, 346, 260),
    ("davis346_traffic/sample.aedat4", 6_676, 1589163147368868, 1589163147538809,
     (14, 334), (8, 245), 3_563, 3_113, 346, 260),
    ("dvxplorer_person/sample.aedat4", 111_954, 1605537493718345, 1605537494308262,
     (0, 319), (0, 239), 55_023, 56_931, 320, 240),
    ("prophesee_gen4_evt3_driving/evt3_sample.raw", 219_596, 11718656, 11727457,
     (0, 1279), (0, 719), 115_532, 104_064, 1280, 720),
]  # fmt: skip
IDS = [r[0].split("/")[0] for r in RECORDINGS]


@pytest.mark.parametrize("record", RECORDINGS, ids=IDS)
def test_figures_match_readme(real_events_dir, record):
    name, count, t0, t1, xr, yr, n_on, n_off, width, height = record
    stream = read_events(real_events_dir / name)
    assert len(stream) == count
    assert (stream.t_start_us, stream.t_end_us) == (t0, t1)
    assert (int(stream.x.min()), int(stream.x.max())) == xr
    assert (int(stream.y.min()), int(stream.y.max())) == yr
    assert (stream.num_on(), stream.num_off()) == (n_on, n_off)
    assert (stream.width, stream.height) == (width, height)
    assert stream.x.dtype == np.uint16 and stream.y.dtype == np.uint16
    assert stream.t.dtype == np.int64 and stream.p.dtype == np.int8
    assert np.all(np.diff(stream.t) >= 0)


def test_distinct_timestamps_match_readme(real_events_dir):
    cradle = read_events(real_events_dir / "davis346_newtons_cradle/demo-01.aedat4")
    assert len(np.unique(cradle.t)) == 220_761
    evt3 = read_events(real_events_dir / "prophesee_gen4_evt3_driving/evt3_sample.raw")
    assert len(np.unique(evt3.t)) == 8_802


@pytest.mark.parametrize("record", RECORDINGS, ids=IDS)
@pytest.mark.parametrize("chunking", [{"chunk_events": 4096}, {"chunk_us": 1500}])
def test_chunks_concatenate_to_full_read(real_events_dir, record, chunking):
    path = real_events_dir / record[0]
    full = read_events(path)
    extra = {"block_words": 3000} if path.suffix == ".raw" else {}
    chunks = list(iter_event_chunks(path, **chunking, **extra))
    joined = EventStream.concatenate(chunks)
    for field in ("x", "y", "t", "p"):
        assert np.array_equal(getattr(joined, field), getattr(full, field)), field
    if "chunk_events" in chunking:
        assert all(len(c) == 4096 for c in chunks[:-1]) and 0 < len(chunks[-1]) <= 4096
    else:
        t0 = full.t_start_us
        for c in chunks:
            k = (c.t - t0) // 1500
            assert k.min() == k.max()  # each chunk lies inside one 1.5 ms slot
        assert [((c.t[0] - t0) // 1500) for c in chunks] == sorted({int(k) for k in (full.t - t0) // 1500})


def test_aedat4_stream_option_and_relative_time(real_events_dir):
    path = real_events_dir / "davis346_traffic/sample.aedat4"
    rel = read_events(path, stream="events", relative_time=True)
    assert rel.t[0] == 0 and rel.t[-1] == 1589163147538809 - 1589163147368868
    with pytest.raises(ValueError, match="not an event stream"):
        read_events(path, stream="frames")
    with pytest.raises(ValueError, match="no stream named 'nope'"):
        read_events(path, stream="nope")


def test_evt3_header_and_triggers(real_events_dir):
    from ev2hands.events.readers.evt3 import read_evt3, read_evt3_header

    path = real_events_dir / "prophesee_gen4_evt3_driving/evt3_sample.raw"
    header = read_evt3_header(path)
    assert header.fields["evt"] == "3.0" and header.fields["plugin_name"] == "hal_plugin_gen41_evk3"
    assert header.sensor_size() == (1280, 720)
    stream, triggers = read_evt3(path, return_triggers=True)
    assert len(stream) == 219_596 and len(triggers) == 0


def test_real_aedat4_truncated_and_corrupt_copies(real_events_dir, tmp_path):
    data = (real_events_dir / "davis346_traffic/sample.aedat4").read_bytes()
    for cut in (10, 1000, 100_000, len(data) - 300):
        path = tmp_path / f"cut{cut}.aedat4"
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match=str(path.name)):
            read_events(path)
    # Random bytes inside the first event packet's LZ4 payload: dv-processing alone loops forever here.
    corrupt = bytearray(data)
    corrupt[5000:5064] = np.random.default_rng(5000).integers(0, 256, 64, dtype=np.uint8).tobytes()
    path = tmp_path / "corrupt.aedat4"
    path.write_bytes(bytes(corrupt))
    with pytest.raises(ValueError, match="corrupt AEDAT4 event packet at byte 3122"):
        read_events(path)
    path = tmp_path / "header.aedat4"
    path.write_bytes(b"#!AER-DAT3.1\r\n" + data[14:])
    with pytest.raises(ValueError, match=r"not an AEDAT 4\.0 file"):
        read_events(path)


def test_real_evt3_cut_mid_stream(real_events_dir, tmp_path):
    data = (real_events_dir / "prophesee_gen4_evt3_driving/evt3_sample.raw").read_bytes()
    header_len = 166
    path = tmp_path / "cut.raw"
    # Cut off the header's first words and keep an odd byte count: events before the first
    # ADDR_Y/TIME_HIGH/VECT_BASE_X cannot be placed and are dropped with a warning.
    path.write_bytes(data[:header_len] + data[header_len + 2 * 1001 : -1])
    with pytest.warns(UserWarning, match="odd number of bytes.*came before the first"):
        stream = read_events(path)
    full = read_events(real_events_dir / "prophesee_gen4_evt3_driving/evt3_sample.raw")
    assert 0 < len(full) - len(stream) < 3000
    assert np.all(np.diff(stream.t) >= 0)
    with pytest.raises(ValueError, match="strict=True"):
        read_events(path, strict=True)
