"""A synthetic test sequence as a recording + GT (what make demo tracks), and Ev2Hands-R pickles as input."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from ev2hands.events.readers import read_events
from ev2hands.predict import Tracker, load_predictions, synthetic_test_recording, track_recording
from tests.data.conftest import ShardSpec, make_real_pickle, write_dataset

from .conftest import FakeNet


def test_synthetic_test_recording_cuts_one_sequence(tmp_path) -> None:
    root = write_dataset(tmp_path / "ds", {"test": [ShardSpec(num_sequences=2, seed=3)]})
    rec = synthetic_test_recording(root, tmp_path / "out", sequence=1)
    stream = read_events(rec.events_path)
    with h5py.File(root / "test-00000.h5", "r") as fh:
        e0, e1 = fh["sequences/event_offset"][1:3]
        g0, g1 = fh["sequences/gt_offset"][1:3]
        np.testing.assert_array_equal(stream.t, fh["events/t"][e0:e1])
        np.testing.assert_array_equal(rec.gt["joints"], fh["gt/joints"][g0:g1])
        K = fh["camera/K"][()]
    with h5py.File(rec.events_path, "r") as fh:
        np.testing.assert_array_equal(fh["camera/K"][()], K)
    assert rec.action in ("palm_wave", "clap", "fist") and not rec.gt["present"][:, 0].all()
    with pytest.raises(ValueError, match="fewer than"):
        synthetic_test_recording(root, tmp_path / "out2", sequence=5)
    tracker = Tracker(FakeNet(), {"name": "ec", "num_points": 128})
    out = track_recording(
        rec.events_path,
        output_dir=tmp_path / "track",
        tracker=tracker,
        video="video.gif",
        gt=rec.gt,
        progress=False,
    )
    assert out.video is not None and out.video.stat().st_size > 1000
    assert load_predictions(out.predictions)["meta"]["recording_camera"]["K"] == K.tolist()


def test_ev2hands_r_pickle_uses_its_own_intrinsics(tmp_path) -> None:
    path = tmp_path / "subject_1_event.pickle"
    info = make_real_pickle(path, num_frames=4)
    out = track_recording(
        path, output_dir=tmp_path / "o", tracker=Tracker(FakeNet(), {"name": "ec", "num_points": 128}),
        video=None, progress=False,
    )  # fmt: skip
    meta = load_predictions(out.predictions)["meta"]
    K = np.asarray(meta["recording_camera"]["K"])
    assert out.num_steps > 10
    np.testing.assert_allclose(K, info["camera"]["camera_matrix"])  # not the training camera
