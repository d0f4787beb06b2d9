"""SyntheticEventsDataset: item contents, targets at the window end, labels, determinism, bad input."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from ev2hands.data.collate import collate_event_batch
from ev2hands.data.synthetic import DatasetNotFoundError, SyntheticEventsDataset
from ev2hands.data.windows import item_seed
from ev2hands.events.augment import EventAugmentation
from ev2hands.events.representations import raw_points

from .conftest import HEIGHT, K_SYNTH, NUM_PCA, WIDTH, ShardSpec, write_dataset


@pytest.mark.parametrize(
    ("representation", "shape"), [("ec", (64, 5)), ("raw", (64, 4)), ("lnes", (2, HEIGHT, WIDTH))]
)
def test_item_shapes_and_dtypes(tiny_dataset: Path, representation: str, shape: tuple) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", representation=representation, num_points=64)
    item = ds[len(ds) // 2]
    assert tuple(item["events"].shape) == shape and item["events"].dtype == torch.float32
    assert item["global_orient"].shape == (2, 3) and item["hand_pose"].shape == (2, NUM_PCA)
    assert item["betas"].shape == (2, 10) and item["transl"].shape == (2, 3)
    assert item["joints"].shape == (2, 21, 3) and item["joints_2d"].shape == (2, 21, 2)
    assert item["present"].dtype == torch.bool and item["present"].shape == (2,)
    assert item["has_mano"] is True
    if representation == "lnes":
        assert "point_labels" not in item and item["has_seg"] is False
        assert float(item["events"].max()) <= 1.0 and float(item["events"].max()) > 0.0
    else:
        assert item["point_labels"].shape == (64,) and item["point_labels"].dtype == torch.int64
        assert item["has_seg"] is True
    assert item["shard"] == "val-00000.h5" and item["action"] in ("palm_wave", "clap")


def _gt(root: Path, shard: str) -> dict[str, np.ndarray]:
    with h5py.File(root / shard, "r") as f:
        gt = {k: f[f"gt/{k}"][:] for k in f["gt"]}
        gt["gt_offset"] = f["sequences/gt_offset"][:]
        gt["event_t"] = f["events/t"][:]
        gt["event_offset"] = f["sequences/event_offset"][:]
    return gt


def test_targets_are_gt_at_window_end(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val")
    gt = _gt(tiny_dataset, "val-00000.h5")
    checked_missing = 0
    for i in range(0, len(ds), 3):
        item = ds[i]
        t_end = item["t_end_us"]
        rows = np.flatnonzero(gt["sequence"] == item["sequence"])
        row = rows[np.searchsorted(gt["t"][rows], t_end, side="right") - 1]
        assert gt["t"][row] <= t_end < gt["t"][row] + 1000
        present = gt["present"][row]
        np.testing.assert_array_equal(item["present"].numpy(), present)
        for key in ("joints", "global_orient", "hand_pose", "betas", "transl"):
            expected = np.where(present.reshape((2,) + (1,) * (gt[key].ndim - 2)), gt[key][row], 0.0)
            np.testing.assert_allclose(item[key].numpy(), expected, rtol=0, atol=0)
        if not present[0]:
            checked_missing += 1
            assert torch.all(item["joints"][0] == 0) and torch.all(item["joints_2d"][0] == 0)
            assert torch.any(item["joints"][1] != 0)  # the right hand is kept, not aliased
    assert checked_missing > 0


def test_window_events_precede_t_end_within_sequence(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", window_us=2000, stride_us=1000)
    gt = _gt(tiny_dataset, "val-00000.h5")
    offsets = gt["event_offset"]
    for i in range(len(ds)):
        s, e = int(ds.index.start[i]), int(ds.index.end[i])
        seq = int(ds.index.sequence[i])
        assert offsets[seq] <= s < e <= offsets[seq + 1]  # never crosses a sequence boundary
        t = gt["event_t"][s:e]
        assert t.max() < ds.index.t_end_us[i] and t.min() >= ds.index.t_end_us[i] - 2000


def test_joints_2d_is_K_times_joints(tiny_dataset: Path) -> None:
    item = SyntheticEventsDataset(tiny_dataset, "test")[4]
    J = item["joints"].double().numpy()
    uvw = J @ K_SYNTH.T
    expected = uvw[..., :2] / uvw[..., 2:]
    present = item["present"].numpy()
    np.testing.assert_allclose(item["joints_2d"].numpy()[present], expected[present], atol=1e-3)
    assert np.all(item["joints_2d"].numpy()[~present] == 0)


def test_point_labels_match_their_pixels_events(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "dense", {"val": [ShardSpec(num_sequences=1, region=24, seed=5)]})
    ds = SyntheticEventsDataset(root, "val", representation="ec", num_points=512)
    i = 5
    item = ds[i]
    s, e = int(ds.index.start[i]), int(ds.index.end[i])
    with h5py.File(root / "val-00000.h5", "r") as f:
        x, y, lab = f["events/x"][s:e], f["events/y"][s:e], f["events/label"][s:e]
    pts = item["events"].numpy()
    px = np.rint((pts[:, 0] + 1) * WIDTH / 2).astype(int)
    py = np.rint((pts[:, 1] + 1) * HEIGHT / 2).astype(int)
    labels = item["point_labels"].numpy()
    for k in range(len(pts)):
        pixel_labels = np.unique(lab[(x == px[k]) & (y == py[k])])
        assert len(pixel_labels) > 0
        assert labels[k] == (pixel_labels[0] if len(pixel_labels) == 1 else 3)
        # the pixel's event count is the point's P + N channel (raw counts)
        assert pts[k, 3] + pts[k, 4] == np.count_nonzero((x == px[k]) & (y == py[k]))
    assert set(np.unique(labels)) >= {1, 2, 3}


def test_raw_point_labels_are_the_events_labels(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", representation="raw", num_points=256)
    i = 6
    item = ds[i]
    s, e = int(ds.index.start[i]), int(ds.index.end[i])
    with h5py.File(tiny_dataset / "val-00000.h5", "r") as f:
        x, y, lab = f["events/x"][s:e], f["events/y"][s:e], f["events/label"][s:e]
    pts = item["events"].numpy()
    px = np.rint((pts[:, 0] + 1) * WIDTH / 2).astype(int)
    py = np.rint((pts[:, 1] + 1) * HEIGHT / 2).astype(int)
    for k in range(len(pts)):
        assert item["point_labels"][k].item() in set(lab[(x == px[k]) & (y == py[k])].tolist())


def _all_items(loader: DataLoader) -> list[dict]:
    return [batch for batch in loader]


def test_eval_items_independent_of_workers_and_order(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "test", num_points=128)
    n = len(ds)
    ref = [ds[i] for i in range(n)]
    rev = [ds[i] for i in reversed(range(n))][::-1]
    loader = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=collate_event_batch)
    batches = _all_items(loader)
    events = torch.cat([b["events"] for b in batches])
    labels = torch.cat([b["point_labels"] for b in batches])
    for i in range(n):
        assert torch.equal(ref[i]["events"], rev[i]["events"])
        assert torch.equal(ref[i]["events"], events[i])
        assert torch.equal(ref[i]["point_labels"], labels[i])
    assert not torch.equal(ref[0]["events"], ref[1]["events"])


def test_pickled_dataset_has_no_open_handles_and_same_items(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", num_points=64)
    first = ds[2]
    assert ds._files  # a handle is open in this process
    clone = pickle.loads(pickle.dumps(ds))
    assert clone._files == {}
    assert torch.equal(clone[2]["events"], first["events"])


def test_training_randomness_is_seeded_by_epoch_and_index(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "train", num_points=128, train=True, seed=3)
    a0, a0_again, a1 = ds[(0, 7)], ds[(0, 7)], ds[(1, 7)]
    assert torch.equal(a0["events"], a0_again["events"])
    assert not torch.equal(a0["events"], a1["events"])
    ds.set_epoch(1)
    assert torch.equal(ds[7]["events"], a1["events"])
    assert torch.equal(a0["joints"], a1["joints"])  # same window, same target


def test_augment_applies_only_in_training(tiny_dataset: Path) -> None:
    calls = []

    def first_half(stream, rng):
        calls.append(len(stream))
        return stream[: len(stream) // 2]

    train = SyntheticEventsDataset(tiny_dataset, "val", representation="raw", augment=first_half, train=True)
    evaluation = SyntheticEventsDataset(tiny_dataset, "val", representation="raw", augment=first_half)
    evaluation[0]
    assert calls == []
    item = train[(0, 4)]
    assert len(calls) == 1
    s, e = int(train.index.start[4]), int(train.index.end[4])
    h = (e - s) // 2
    with h5py.File(tiny_dataset / "val-00000.h5", "r") as f:
        ev = {k: f[f"events/{k}"][s : s + h] for k in ("x", "y", "t", "p", "label")}
    expected, _ = raw_points(ev["x"], ev["y"], ev["t"], ev["p"], WIDTH, HEIGHT, num_points=2048,
                             seed=item_seed(0, 4, 0), labels=ev["label"])  # fmt: skip
    np.testing.assert_array_equal(item["events"].numpy(), expected)


def test_count_windows(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", window="count", count=500, count_stride=250)
    assert np.all(ds.index.end - ds.index.start == 500)
    assert np.all(np.diff(ds.index.start[ds.index.sequence == 0]) == 250)
    with h5py.File(tiny_dataset / "val-00000.h5", "r") as f:
        t = f["events/t"][:]
    np.testing.assert_array_equal(ds.index.t_end_us, t[ds.index.end - 1] + 1)


def test_windows_with_fewer_events_than_points_are_resampled(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "sparse", {"val": [ShardSpec(rate_per_ms=20, num_sequences=1)]})
    ds = SyntheticEventsDataset(root, "val", representation="ec", num_points=2048)
    i = 3
    n_events = int(ds.index.end[i] - ds.index.start[i])
    assert n_events < 2048
    pts = ds[i]["events"].numpy()
    assert pts.shape == (2048, 5)
    assert len(np.unique(pts, axis=0)) <= n_events  # duplicates of the window's pixels only


def test_empty_windows_are_skipped_and_counted(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "gap", {"val": [ShardSpec(num_sequences=1, silent_span_us=(4000, 9000))]})
    ds = SyntheticEventsDataset(root, "val", window_us=1000, stride_us=1000)
    assert ds.num_empty_windows >= 3
    assert np.all(ds.index.end > ds.index.start)
    assert all(ds[i]["events"].shape == (2048, 5) for i in range(len(ds)))


def test_missing_dataset_error_prints_generate_command(tmp_path: Path) -> None:
    root = tmp_path / "nothing_here"
    with pytest.raises(DatasetNotFoundError) as info:
        SyntheticEventsDataset(root, "train")
    assert f"python -m ev2hands.generate size=quick output_dir={root}" in str(info.value)


def test_empty_and_unknown_split(tmp_path: Path, tiny_dataset: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(tiny_dataset, root)
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["splits"]["val"] = []
    manifest["shards"] = [e for e in manifest["shards"] if e["split"] != "val"]
    (root / "val-00000.h5").unlink()  # a listed-nowhere shard file is an integrity error (test_integrity.py)
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="split 'val' lists no shards"):
        SyntheticEventsDataset(root, "val")
    with pytest.raises(ValueError, match="no split 'holdout'"):
        SyntheticEventsDataset(root, "holdout")


def test_shard_missing_from_disk(tmp_path: Path, tiny_dataset: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(tiny_dataset, root)
    (root / "test-00000.h5").unlink()
    with pytest.raises(FileNotFoundError, match=r"shard 'test-00000\.h5'"):
        SyntheticEventsDataset(root, "test")


def test_shard_with_disagreeing_array_lengths(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "bad", {"val": [ShardSpec(extras={"truncate_events": ("p",)})]})
    with pytest.raises(ValueError, match=r"val-00000\.h5: field 'events/p' has"):
        SyntheticEventsDataset(root, "val")


def test_bad_manifest_format(tmp_path: Path, tiny_dataset: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(tiny_dataset, root)
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["format_version"] = 99
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="format_version"):
        SyntheticEventsDataset(root, "val")


def test_event_augmentation_changes_training_items_exactly(tiny_dataset: Path) -> None:
    plain = SyntheticEventsDataset(tiny_dataset, "val", representation="raw", train=True)
    flipped = SyntheticEventsDataset(
        tiny_dataset,
        "val",
        representation="raw",
        train=True,
        augment=EventAugmentation(polarity_flip_prob=1.0),
    )
    a, b = plain[(2, 5)], flipped[(2, 5)]
    assert torch.equal(b["events"][:, 3], -a["events"][:, 3])
    assert torch.equal(b["events"][:, :3], a["events"][:, :3])
    assert torch.equal(flipped[(2, 5)]["events"], b["events"])  # seeded by (seed, epoch, index)
    evaluation = SyntheticEventsDataset(
        tiny_dataset, "val", representation="raw", augment=EventAugmentation(polarity_flip_prob=1.0)
    )
    assert torch.equal(
        evaluation[5]["events"],
        SyntheticEventsDataset(tiny_dataset, "val", representation="raw")[5]["events"],
    )


def test_window_speed_jitter_recuts_the_window(tiny_dataset: Path) -> None:
    seen = []

    class Recorder:
        base = EventAugmentation(window_scale_range=(1.5, 1.5))

        def window_us(self, window_us, rng):
            return self.base.window_us(window_us, rng)

        def apply(self, stream, rng, t_window=None):
            seen.append((stream, t_window))
            return stream

    ds = SyntheticEventsDataset(tiny_dataset, "val", train=True, augment=Recorder())
    i = 8
    t_end = int(ds[i]["t_end_us"])
    stream, t_window = seen[-1]
    assert t_window == (t_end - 3000, t_end)
    seq = int(ds.index.sequence[i])
    with h5py.File(tiny_dataset / "val-00000.h5", "r") as f:
        off = f["sequences/event_offset"][:]
        t = f["events/t"][off[seq] : off[seq + 1]]
    np.testing.assert_array_equal(stream.t, t[(t >= t_end - 3000) & (t < t_end)])


def test_noise_augmentation_adds_no_class_points(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(
        tiny_dataset, "val", train=True, augment=EventAugmentation(noise_fraction=1.0), num_points=1024
    )
    labels = ds[(0, 3)]["point_labels"].numpy()
    clean = SyntheticEventsDataset(tiny_dataset, "val", train=True, num_points=1024)[(0, 3)][
        "point_labels"
    ].numpy()
    assert np.mean(labels == 3) > np.mean(clean == 3) + 0.2


@pytest.mark.slow
def test_generator_tiny_output_loads(tmp_path: Path) -> None:
    """End to end with the real shard writer (about 2 minutes on 2 cores)."""
    import subprocess
    import sys

    root = tmp_path / "tiny"
    subprocess.run([sys.executable, "-m", "ev2hands.generate", "size=tiny", f"output_dir={root}"], check=True,
                   capture_output=True, timeout=1200)  # fmt: skip
    manifest = json.loads((root / "manifest.json").read_text())
    K = np.asarray(manifest["camera"]["K"])
    for split in ("train", "val", "test"):
        ds = SyntheticEventsDataset(root, split)
        shard = manifest["splits"][split][0]
        gt = _gt(root, shard)
        for i in np.linspace(0, len(ds) - 1, 5).astype(int):
            item = ds[int(i)]
            if item["shard"] != shard:
                continue
            rows = np.flatnonzero(gt["sequence"] == item["sequence"])
            row = rows[max(np.searchsorted(gt["t"][rows], item["t_end_us"], side="right") - 1, 0)]
            present = gt["present"][row]
            np.testing.assert_array_equal(item["present"].numpy(), present)
            np.testing.assert_allclose(item["joints"].numpy()[present], gt["joints"][row][present])
            uvw = item["joints"].double().numpy() @ K.T
            projected = uvw[..., :2] / np.where(present[:, None, None], uvw[..., 2:], 1.0)
            np.testing.assert_allclose(item["joints_2d"].numpy()[present], projected[present], atol=1e-2)
            assert set(np.unique(item["point_labels"].numpy())) <= {0, 1, 2, 3}


def test_spawned_workers_give_the_same_items(tiny_dataset: Path) -> None:
    ds = SyntheticEventsDataset(tiny_dataset, "val", num_points=64)
    ds[0]  # open handles in the parent: they must not travel to the spawned worker
    loader = DataLoader(ds, batch_size=8, num_workers=1, multiprocessing_context="spawn",
                        collate_fn=collate_event_batch)  # fmt: skip
    spawned = torch.cat([b["events"] for b in loader])
    assert torch.equal(spawned, torch.stack([ds[i]["events"] for i in range(len(ds))]))


def test_augmentation_draws_are_independent_of_the_resampling_stream(tiny_dataset: Path) -> None:
    drawn = []

    def record(stream, rng):
        drawn.append(rng.random(16))
        return stream

    ds = SyntheticEventsDataset(tiny_dataset, "val", train=True, augment=record)
    ds[(3, 6)]
    resampling = np.random.default_rng(item_seed(0, 6, 3)).random(16)
    assert not np.allclose(drawn[0], resampling)  # the two streams share no draws
    ds[(3, 6)]
    np.testing.assert_array_equal(drawn[1], drawn[0])  # still seeded by (seed, epoch, index)


def test_indexing_several_shards_shows_a_progress_bar(tiny_dataset: Path, capsys) -> None:
    assert len(json.loads((tiny_dataset / "manifest.json").read_text())["splits"]["train"]) == 2
    SyntheticEventsDataset(tiny_dataset, "train")
    assert "indexing train windows" in capsys.readouterr().err
    SyntheticEventsDataset(tiny_dataset, "train", show_progress=False)
    assert "indexing" not in capsys.readouterr().err


def test_generate_command_names_the_size_of_a_size_named_folder(tmp_path: Path) -> None:
    from ev2hands.data.synthetic import generate_command

    assert (
        generate_command(tmp_path / "demo")
        == f"python -m ev2hands.generate size=demo output_dir={tmp_path / 'demo'}"
    )
    assert generate_command(tmp_path / "mine").startswith("python -m ev2hands.generate size=quick ")
    assert generate_command(tmp_path / "demo", size="tiny").startswith(
        "python -m ev2hands.generate size=tiny "
    )
