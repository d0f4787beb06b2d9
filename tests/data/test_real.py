"""RealEventsDataset / RealEventsDataModule over Ev2Hands-R pickles and AEDAT4 + GT ``.npz``."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from ev2hands.data.datamodules import RealEventsDataModule
from ev2hands.data.real import RealEventsDataset, parse_recording_name
from ev2hands.data.targets import nearest_frame
from ev2hands.events.augment import EventAugmentation
from ev2hands.events.readers import EventReaderWarning, read_ev2hands_r

from .conftest import HEIGHT, K_REAL, WIDTH, make_real_pickle


def test_parse_recording_name() -> None:
    assert parse_recording_name("x/subject_1_event.pickle") == ("subject_1", 1)
    assert parse_recording_name("hands_2_event.pkl") == ("hands_2", 2)
    assert parse_recording_name("subject_12.aedat4") == ("subject_12", 12)
    assert parse_recording_name("demo.pickle") == ("demo", None)


def test_nearest_frame() -> None:
    frame_t = np.array([11.0, 23.0, 32.5, 42.0])
    assert nearest_frame(frame_t, np.array([0, 17, 18, 28, 100])).tolist() == [0, 0, 1, 2, 3]


def test_real_items_targets(tmp_path: Path) -> None:
    path = tmp_path / "subject_7_event.pickle"
    data = make_real_pickle(path, seed=3, num_frames=12)
    ds = RealEventsDataset([path], num_points=256)
    t = data["events"][:, 2].astype(np.int64)
    frame_t = read_ev2hands_r(path).frame_times_us
    # frames are 33 333 µs apart in the fixture; the reader's frame times are the frames' first events
    np.testing.assert_allclose(np.diff(frame_t), 33_333, atol=50)
    missing_seen = 0
    for i in range(0, len(ds), 7):
        item = ds[i]
        assert item["events"].shape == (256, 5) and item["has_mano"] is False and item["has_seg"] is False
        assert "point_labels" not in item and "hand_pose" not in item
        assert item["recording"] == "subject_7" and item["subject"] == 7
        frame = item["frame"]
        assert np.abs(frame_t - item["t_end_us"]).argmin() == frame
        joints_m = data["joints"][frame] / 1000.0
        present = np.abs(joints_m).sum(axis=(1, 2)) > 0
        np.testing.assert_array_equal(item["present"].numpy(), present)
        np.testing.assert_allclose(item["joints"].numpy(), joints_m, atol=1e-6)
        uvw = joints_m @ K_REAL.T
        uv = uvw[..., :2] / np.where(present[:, None, None], uvw[..., 2:], 1.0)
        np.testing.assert_allclose(item["joints_2d"].numpy()[present], uv[present], atol=1e-3)
        assert np.all(item["joints_2d"].numpy()[~present] == 0)
        missing_seen += int(not present[0])
        s, e = int(ds.index.start[i]), int(ds.index.end[i])
        # Ev2Hands-R rule, extended backwards (only windows at the very start may hold fewer events)
        assert (e - s >= 2048 or s == 0) and t[s:e].max() < item["t_end_us"]
    assert missing_seen > 0


def test_real_datamodule_splits_by_subject(real_dir: Path) -> None:
    dm = RealEventsDataModule(real_dir, train_subjects=[3, 4], test_subjects=[1, "hands_2"], batch_size=4,
                              num_points=64)  # fmt: skip
    assert [p.name for p in dm.recordings("train")] == ["subject_3_event.pickle", "hands_4_event.pickle"]
    assert [p.name for p in dm.recordings("test")] == ["subject_1_event.pickle", "hands_2_event.pickle"]
    dm.setup("fit")
    assert dm.val_set is None and dm.val_dataloader() == []
    batch = next(iter(dm.train_dataloader()))
    assert batch["events"].shape == (4, 64, 5) and batch["joints_2d"].shape == (4, 2, 21, 2)
    assert not batch["has_mano"].any() and set(batch["subject"]) <= {3, 4}
    dm.setup("test")
    assert set(dm.test_set.names) == {"subject_1", "hands_2"}


def test_real_eval_items_same_with_workers(real_dir: Path) -> None:
    kwargs = dict(test_subjects=[2], batch_size=16, num_points=64)
    single = RealEventsDataModule(real_dir, num_workers=0, **kwargs)
    multi = RealEventsDataModule(real_dir, num_workers=2, **kwargs)
    single.setup("test"), multi.setup("test")
    a = torch.cat([b["events"] for b in single.test_dataloader()])
    b = torch.cat([b["events"] for b in multi.test_dataloader()])
    assert a.shape[0] == len(single.test_set) and torch.equal(a, b)


def test_unknown_subject_is_a_clear_error(real_dir: Path) -> None:
    dm = RealEventsDataModule(real_dir, train_subjects=[9], test_subjects=[1])
    with pytest.raises(ValueError, match=r"no recording for subject 9; found: .*subject_1"):
        dm.prepare_data()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RealEventsDataModule(real_dir / "absent", test_subjects=[1]).setup("test")


@pytest.mark.parametrize("drop", ["joints", "camera", "events"])
def test_wrong_pickle_keys_name_file_and_field(tmp_path: Path, drop: str) -> None:
    path = tmp_path / "subject_1_event.pickle"
    make_real_pickle(path, num_frames=4, drop_keys=(drop,))
    with pytest.raises(ValueError, match=rf"subject_1_event\.pickle.*{drop}"):
        RealEventsDataset([path])


def test_pickle_without_frame_index_column(tmp_path: Path) -> None:
    path = tmp_path / "subject_1_event.pickle"
    data = make_real_pickle(path, num_frames=4)
    data["events"] = data["events"][:, :4]
    path.write_bytes(pickle.dumps(data))
    with pytest.raises(ValueError, match=r"subject_1_event\.pickle"):
        RealEventsDataset([path])


def _write_aedat4(path: Path, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray) -> None:
    dv = pytest.importorskip("dv_processing")
    writer = dv.io.MonoCameraWriter(
        str(path), dv.io.MonoCameraWriter.EventOnlyConfig("DAVIS346_t", (WIDTH, HEIGHT))
    )
    store = dv.EventStore()
    for k in range(len(t)):  # test fixture only: dv's EventStore is filled event by event
        store.push_back(int(t[k]), int(x[k]), int(y[k]), bool(p[k] > 0))
    writer.writeEvents(store)
    del writer


def test_aedat4_with_gt_npz(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    n, t0 = 30_000, 2_000_000
    t = np.sort(rng.integers(t0, t0 + 100_000, n))
    _write_aedat4(tmp_path / "subject_5.aedat4", t, rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n),
                  rng.integers(0, 2, n))  # fmt: skip
    frame_t = t0 + np.arange(0, 100_001, 10_000)
    joints = rng.uniform(-0.08, 0.08, (len(frame_t), 2, 21, 3))
    joints[..., 2] += 0.45
    joints[3, 1] = np.nan  # right hand absent in frame 3
    np.savez(tmp_path / "subject_5.npz", t_us=frame_t, joints=joints, K=K_REAL)
    dm = RealEventsDataModule(tmp_path, test_subjects=[5], batch_size=8, num_points=128)
    dm.setup("test")
    ds = dm.test_set
    assert len(ds) > 50
    for i in range(0, len(ds), 9):
        item = ds[i]
        frame = item["frame"]
        assert frame == np.abs(frame_t - item["t_end_us"]).argmin()
        present = np.isfinite(joints[frame]).all(axis=(1, 2))
        np.testing.assert_array_equal(item["present"].numpy(), present)
        np.testing.assert_allclose(item["joints"].numpy(), np.where(present[:, None, None], joints[frame], 0),
                                   atol=1e-6)  # fmt: skip
    batch = next(iter(dm.test_dataloader()))
    assert batch["events"].shape == (8, 128, 5) and batch["recording"] == ["subject_5"] * 8


def test_aedat4_without_gt_file(tmp_path: Path) -> None:
    t = np.arange(1000, 6000, 5)
    _write_aedat4(tmp_path / "subject_1.aedat4", t, t % WIDTH, t % HEIGHT, t % 2)
    with pytest.raises(FileNotFoundError, match=r"subject_1\.npz"):
        RealEventsDataset([tmp_path / "subject_1.aedat4"])


def test_real_training_augmentation(real_dir: Path) -> None:
    path = real_dir / "subject_3_event.pickle"
    plain = RealEventsDataset([path], representation="raw", train=True, num_points=128)
    flipped = RealEventsDataset([path], representation="raw", train=True, num_points=128,
                                augment=EventAugmentation(polarity_flip_prob=1.0))  # fmt: skip
    a, b = plain[(1, 10)], flipped[(1, 10)]
    assert torch.equal(b["events"][:, 3], -a["events"][:, 3]) and torch.equal(b["joints"], a["joints"])
    assert not torch.equal(plain[(2, 10)]["events"], a["events"])  # the epoch changes the resampling


def test_aedat4_events_are_undistorted_with_the_gt_dist(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    n, t0 = 8000, 1_000_000
    t = np.sort(rng.integers(t0, t0 + 40_000, n))
    x, y = rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n)
    _write_aedat4(tmp_path / "subject_2.aedat4", t, x, y, rng.integers(0, 2, n))
    joints = np.full((5, 2, 21, 3), 0.05)
    joints[..., 2] = 0.5
    dist = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])
    np.savez(tmp_path / "subject_2.npz", t_us=t0 + np.arange(5) * 10_000, joints=joints, K=K_REAL, dist=dist)
    raw = RealEventsDataset([tmp_path / "subject_2.aedat4"], undistort=False, min_events=256).recording(0)
    with pytest.warns(EventReaderWarning, match="moved .* outside the sensor") as record:
        und = RealEventsDataset([tmp_path / "subject_2.aedat4"], undistort=True, min_events=256).recording(0)
    np.testing.assert_array_equal(raw.stream.x, x)
    assert len(und.stream) < n and not np.array_equal(und.stream.x[:100], raw.stream.x[:100])
    assert f"moved {n - len(und.stream)} event(s)" in str(record[0].message)
    np.testing.assert_array_equal(und.dist, dist)


def test_real_lnes_training_items_are_augmented(real_dir: Path) -> None:
    path = real_dir / "subject_3_event.pickle"
    kwargs = dict(representation="lnes", train=True, lnes_window_us=5000)
    plain = RealEventsDataset([path], **kwargs)
    flipped = RealEventsDataset([path], augment=EventAugmentation(polarity_flip_prob=1.0), **kwargs)
    a, b = plain[(0, 10)]["events"], flipped[(0, 10)]["events"]
    assert a.abs().sum() > 0
    assert torch.equal(b, a.flip(0))  # the ON and OFF channels swap
