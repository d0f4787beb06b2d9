"""track_recording: the output files, their layouts, and that nothing partial is ever left behind."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events.readers import write_events
from ev2hands.predict import Tracker, load_predictions, track_recording
from ev2hands.predict.outputs import NPZ_KEYS, parquet_available, table_columns

from .conftest import FakeNet, make_stream

EC = {"name": "ec", "num_points": 256}


def _tracker(**kw) -> Tracker:
    return Tracker(FakeNet(), EC, batch_size=16, **kw)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "rec.h5"
    write_events(path, make_stream(duration_us=120_000, rate_per_ms=1000, gaps=[(20_000, 90_000)]))
    return path


def test_predictions_npz_layout(recording, tmp_path) -> None:
    out = track_recording(recording, output_dir=tmp_path, tracker=_tracker(), video=None, progress=False)
    pred = load_predictions(out.predictions)
    T = len(pred["t_us"])
    assert T == out.num_steps > 0 and pred["t_us"].dtype == np.int64
    shapes = {
        "global_orient": (T, 2, 3), "hand_pose": (T, 2, 6), "betas": (T, 2, 10), "transl": (T, 2, 3),
        "joints": (T, 2, 21, 3), "joints_2d": (T, 2, 21, 2), "present": (T, 2), "valid": (T,),
        "num_events": (T,),
    }  # fmt: skip
    for key, shape in shapes.items():
        assert pred[key].shape == shape, key
    assert pred["present"].dtype == bool and pred["valid"].dtype == bool
    assert not pred["valid"].all() and pred["valid"].any()  # the gap is "no data"
    assert pred["meta"]["recording_camera"]["width"] == 346 and pred["meta"]["window_us"] == 2000
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        "completion.json",
        "predictions.npz",
        "summary.json",
    ]
    assert out.windows_per_s > 0 and out.realtime_factor > 0


def test_csv_table_matches_the_npz(recording, tmp_path) -> None:
    out = track_recording(
        recording, output_dir=tmp_path, tracker=_tracker(), table="csv", video=None, progress=False
    )
    pred = load_predictions(out.predictions)
    names, _ = table_columns(pred)
    rows = np.genfromtxt(out.table, delimiter=",", names=True)
    assert list(rows.dtype.names) == names and len(rows) == len(pred["t_us"])
    np.testing.assert_array_equal(rows["t_us"].astype(np.int64), pred["t_us"])
    np.testing.assert_allclose(rows["joint_right_4_x"], pred["joints"][:, 1, 4, 0], rtol=1e-6)
    if not parquet_available():
        with pytest.raises(ValueError, match="pyarrow"):
            track_recording(
                recording,
                output_dir=tmp_path / "pq",
                tracker=_tracker(),
                table="parquet",
                video=None,
                progress=False,
            )
        assert not (tmp_path / "pq" / "predictions.npz").exists()


@pytest.mark.parametrize("fmt", ["ply", "glb"])
def test_meshes(recording, tmp_path, fmt: str) -> None:
    import trimesh

    out = track_recording(
        recording,
        output_dir=tmp_path,
        tracker=_tracker(),
        meshes=fmt,
        mesh_every=10,
        video=None,
        progress=False,
    )
    if fmt == "ply":
        files = sorted(out.meshes.glob("*.ply"))
        assert len(files) >= 3
        mesh = trimesh.load(files[0], process=False)
        assert mesh.vertices.shape == (2 * 778, 3) and len(mesh.faces) == 2 * 1538
    else:
        scene = trimesh.load(out.meshes)
        assert len(scene.geometry) >= 6  # both hands of several frames


def test_video_gif(recording, tmp_path) -> None:
    import imageio.v3 as iio

    gt = {
        "t_us": np.arange(0, 100_000, 1000),
        "joints": np.full((100, 2, 21, 3), 0.4),
        "present": np.ones((100, 2), bool),
    }
    out = track_recording(
        recording,
        output_dir=tmp_path,
        tracker=_tracker(),
        video="video.gif",
        playback_rate=0.1,
        gt=gt,
        progress=False,
    )
    frames = iio.imread(out.video, index=None)
    assert frames.ndim == 4 and frames.shape[1:3] == (260, 4 * 346)
    assert frames.shape[0] >= 5 and frames.std() > 1


def test_empty_recording_is_a_clear_error_and_writes_nothing(tmp_path) -> None:
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        track_recording(empty, output_dir=tmp_path / "o1", tracker=_tracker(), progress=False)
    no_events = tmp_path / "none.h5"
    s = make_stream(duration_us=1000, rate_per_ms=10)
    write_events(no_events, s[:0])
    with pytest.raises(ValueError, match="no events"):
        track_recording(no_events, output_dir=tmp_path / "o2", tracker=_tracker(), progress=False)
    assert not (tmp_path / "o1").exists() or not any((tmp_path / "o1").iterdir())
    assert not (tmp_path / "o2" / "predictions.npz").exists()


def test_truncated_file_is_a_clear_error_and_writes_nothing(recording, tmp_path) -> None:
    cut = tmp_path / "cut.h5"
    data = recording.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=str(cut.name)):
        track_recording(cut, output_dir=tmp_path / "out", tracker=_tracker(), progress=False)
    assert not (tmp_path / "out" / "predictions.npz").exists()


def test_interrupt_mid_stream_leaves_no_partial_output(recording, tmp_path) -> None:
    """Ctrl-C after the first batch (and during the final write): no output file, no temporary left."""
    tr = _tracker()
    real = tr.run_batches

    def interrupted(*args, **kwargs):
        it = real(*args, **kwargs)
        yield next(it)
        raise KeyboardInterrupt

    tr.run_batches = interrupted  # type: ignore[method-assign]
    out_dir = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        track_recording(recording, output_dir=out_dir, tracker=tr, table="csv", progress=False)
    assert not out_dir.exists() or not list(out_dir.iterdir())

    from ev2hands.predict import outputs

    def boom(fh, **arrays):
        fh.write(b"partial")
        raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(outputs.np, "savez", boom)
        with pytest.raises(KeyboardInterrupt):
            track_recording(recording, output_dir=out_dir, tracker=_tracker(), video=None, progress=False)
    assert not (out_dir / "predictions.npz").exists()
    assert not [p for p in out_dir.iterdir() if p.name.startswith(".")]  # temporaries removed


def test_bursts_and_long_gaps(tmp_path) -> None:
    """A 1 s silence and a burst of 200k events in 2 ms: every step has a row, the burst window is valid."""
    quiet = make_stream(duration_us=20_000, rate_per_ms=1000)
    rng = np.random.default_rng(5)
    n = 200_000
    t_b = np.sort(rng.integers(1_030_000, 1_032_000, n))
    from ev2hands.events.stream import EventStream

    burst = EventStream.from_arrays(
        rng.integers(0, 346, n).astype(np.uint16), rng.integers(0, 260, n).astype(np.uint16), t_b,
        np.ones(n, np.int8), width=346, height=260,
    )  # fmt: skip
    after = make_stream(duration_us=10_000, rate_per_ms=1000, t0=1_040_000)
    path = tmp_path / "gb.h5"
    write_events(path, EventStream.concatenate([quiet, burst, after]))
    out = track_recording(path, output_dir=tmp_path / "o", tracker=_tracker(), video=None, progress=False)
    pred = load_predictions(out.predictions)
    assert np.all(np.diff(pred["t_us"]) == 1000) and len(pred["t_us"]) > 1000
    gap = (pred["t_us"] > 100_000) & (pred["t_us"] < 1_000_000)
    assert not pred["valid"][gap].any()
    burst_row = np.flatnonzero(pred["t_us"] == 1_032_000 - (1_032_000 - pred["t_us"][0]) % 1000)
    assert pred["valid"][burst_row].all() and pred["num_events"].max() > 100_000
    assert all(k in pred for k in NPZ_KEYS)


def test_mp4_without_ffmpeg_falls_back_to_gif(tmp_path) -> None:
    from ev2hands.predict.video import video_backends, write_video

    frames = [np.full((20, 30, 3), k * 40, np.uint8) for k in range(4)]
    if video_backends()["mp4"]:
        assert write_video(tmp_path / "v.mp4", frames).suffix == ".mp4"
    else:
        with pytest.warns(UserWarning, match="ffmpeg"):
            out = write_video(tmp_path / "v.mp4", frames)
        assert out.suffix == ".gif" and out.stat().st_size > 100
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "e.gif", [])
