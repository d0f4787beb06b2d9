"""Ev2Hands-R pickles, undistortion, and bad input common to all readers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from ev2hands.events import read_events
from ev2hands.events.readers import EventReaderWarning, read_ev2hands_r
from ev2hands.events.readers.undistort import distort_points, undistort_events, undistort_points

K = np.array([[480.0, 0.0, 170.0], [0.0, 482.0, 128.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.32, 0.12, 0.001, -0.0005, -0.02])


@pytest.fixture
def r_pickle(tmp_path):
    """A small recording in exactly the Ev2Hands-R layout: 100 mocap frames at 10 ms, 3000 events."""
    rng = np.random.default_rng(0)
    n, frames = 3000, 100
    t = np.sort(rng.integers(0, frames * 10_000, n))
    events = np.stack(
        [rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.integers(0, 2, n), t // 10_000], axis=1
    ).astype(np.float64)
    data = {
        "events": events,
        "joints": rng.normal(0, 50, (frames, 2, 21, 3)) + np.array([0, 0, 500.0]),
        "camera": {"camera_matrix": K, "dist": DIST, "projection_matrix": np.eye(3, 4)},
    }
    path = tmp_path / "subject_1_event.pickle"
    path.write_bytes(pickle.dumps(data))
    return path, data


def test_distort_undistort_roundtrip_below_1e_3_px():
    rng = np.random.default_rng(1)
    ideal = np.stack([rng.uniform(10, 336, 5000), rng.uniform(10, 250, 5000)], axis=1)
    for dist in (DIST, DIST[:4], np.r_[DIST, 0.01, -0.002, 0.0005]):
        distorted = distort_points(ideal, K, dist)
        assert np.abs(distorted - ideal).max() > 1.0  # the model really moves points
        assert np.abs(undistort_points(distorted, K, dist) - ideal).max() < 1e-3


def test_pickle_events_as_stored(r_pickle):
    path, data = r_pickle
    stream = read_events(path)
    ev = data["events"]
    assert (stream.width, stream.height) == (346, 260)
    assert np.array_equal(stream.x, ev[:, 0]) and np.array_equal(stream.t, ev[:, 2])
    assert np.array_equal(stream.p, np.where(ev[:, 3] == 1, 1, -1))


def test_read_ev2hands_r_undistorts_and_reports_drops(r_pickle):
    path, data = r_pickle
    with pytest.warns(EventReaderWarning, match="undistortion moved"):
        rec = read_ev2hands_r(path)
    raw = read_events(path)
    expected, kept = undistort_events(raw, K, DIST)
    assert rec.num_dropped == int((~kept).sum()) > 0
    assert np.array_equal(rec.stream.x, expected.x) and np.array_equal(rec.stream.y, expected.y)
    # an event's undistorted pixel is the rounded inverse of the distortion model
    und = undistort_points(np.stack([raw.x[kept], raw.y[kept]], 1).astype(float), K, DIST)
    assert np.array_equal(rec.stream.x, np.rint(und[:, 0]))
    assert np.array_equal(rec.frame_index, data["events"][kept, 4])
    np.testing.assert_allclose(rec.joints, data["joints"] / 1000.0)
    assert rec.joints.shape == (100, 2, 21, 3)
    assert np.array_equal(rec.camera_matrix, K) and np.array_equal(rec.dist, DIST)
    assert np.abs(rec.frame_times_us - np.arange(100) * 10_000).max() < 1_000
    plain = read_ev2hands_r(path, undistort=False)
    assert plain.num_dropped == 0 and np.array_equal(plain.stream.x, raw.x)


def test_pickle_wrong_keys_and_shapes(tmp_path, r_pickle):
    _, data = r_pickle
    cases = {
        "no_events": ({k: v for k, v in data.items() if k != "events"}, "missing key 'events'"),
        "no_joints": ({k: v for k, v in data.items() if k != "joints"}, "missing key 'joints'"),
        "no_K": (data | {"camera": {"dist": DIST}}, "missing key 'camera_matrix' in 'camera'"),
        "bad_events": (data | {"events": data["events"][:, :4]}, r"field 'events' must be an \(N, 5\)"),
        "bad_joints": (data | {"joints": data["joints"][:, :1]}, r"field 'joints' must have shape"),
        "bad_dist": (data | {"camera": {"camera_matrix": K, "dist": [0.1, 0.2]}}, "field 'camera.dist'"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(pickle.dumps(content))
        with pytest.raises(ValueError, match=message) as info:
            read_ev2hands_r(path)
        assert path.name in str(info.value)


def test_pickle_restricted_unpickler(tmp_path):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"events": np.zeros((1, 5)), "f": print}))
    with pytest.raises(ValueError, match=r"evil.pkl: refused global 'builtins\.print'"):
        read_events(path)


# --- bad input shared by all formats -------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".aedat4", ".raw", ".npy", ".npz", ".h5", ".pkl"])
def test_empty_binary_files(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\..*empty file \(0 bytes\)"):
        read_events(path)


def test_empty_text_needs_size_and_header_only_files(tmp_path):
    path = tmp_path / "empty.txt"
    path.write_text("# nothing\n")
    with pytest.raises(ValueError, match="no events, so width and height must be given"):
        read_events(path)
    assert len(read_events(path, width=10, height=10)) == 0
    (tmp_path / "size.txt").write_text("346 260\n")
    assert read_events(tmp_path / "size.txt").width == 346
    raw = tmp_path / "hdr.raw"
    raw.write_bytes(b"% evt 3.0\n% geometry 10x10\n")
    assert len(read_events(raw)) == 0


def test_unknown_extension_format_and_option(tmp_path):
    path = tmp_path / "events.dat"
    path.write_bytes(b"1234")
    with pytest.raises(ValueError, match=r"events\.dat: unknown event file extension '\.dat'"):
        read_events(path)
    with pytest.raises(ValueError, match="unknown format 'bin'"):
        read_events(path, format="bin")
    np.save(tmp_path / "a.npy", np.zeros((3, 4), np.int64))
    with pytest.raises(ValueError, match=r"does not accept option\(s\) \['stream'\]"):
        read_events(tmp_path / "a.npy", stream="events")
    with pytest.raises(FileNotFoundError):
        read_events(tmp_path / "missing.npz")


def test_non_monotonic_timestamps_sort_or_raise(tmp_path):
    table = np.array([[1, 1, 30, 1], [2, 2, 10, 0], [3, 3, 20, 1], [4, 4, 40, 0]])
    np.save(tmp_path / "unsorted.npy", table)
    with pytest.warns(EventReaderWarning, match=r"step backwards 1 time\(s\); events were stably sorted"):
        stream = read_events(tmp_path / "unsorted.npy", width=8, height=8)
    assert stream.t.tolist() == [10, 20, 30, 40] and stream.x.tolist() == [2, 3, 1, 4]
    with pytest.raises(ValueError, match=r"unsorted\.npy: field 't' steps backwards"):
        read_events(tmp_path / "unsorted.npy", width=8, height=8, sort=False)
    from ev2hands.events import iter_event_chunks

    with pytest.raises(ValueError, match="across read blocks"):
        list(iter_event_chunks(tmp_path / "unsorted.npy", chunk_events=1, block_events=1, width=8, height=8))


def test_out_of_sensor_coordinates_drop_or_raise(tmp_path):
    table = np.array([[1, 1, 10, 1], [9, 2, 20, 0], [3, -1, 30, 1], [4, 4, 40, 0]])
    np.save(tmp_path / "oob.npy", table)
    with pytest.warns(EventReaderWarning, match=r"dropped 2 of 4 event\(s\) outside the 8x8 sensor"):
        stream = read_events(tmp_path / "oob.npy", width=8, height=8)
    assert stream.x.tolist() == [1, 4]
    with pytest.raises(ValueError, match=r"oob\.npy: 2 event\(s\) lie outside the 8x8 sensor"):
        read_events(tmp_path / "oob.npy", width=8, height=8, out_of_bounds="raise")


def test_corrupt_npy_and_hdf5(tmp_path):
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ValueError, match=r"bad\.npy: not a readable numpy file"):
        read_events(tmp_path / "bad.npy")
    (tmp_path / "bad.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(ValueError, match=r"bad\.h5: not a readable HDF5 file"):
        read_events(tmp_path / "bad.h5")
    import h5py

    with h5py.File(tmp_path / "nothing.h5", "w") as fh:
        fh["events/x"] = np.zeros(3)
    with pytest.raises(ValueError, match="no event datasets found"):
        read_events(tmp_path / "nothing.h5")
