"""A dataset is what its manifest says: every corruption of issue 10 §2 is caught, naming file and field.

Corruptions are made the way they happen: one byte flipped in the file, a file cut short, a manifest edited
by hand. Each test asserts the error (class, file, field) and, where it matters, that ``verify="none"``
would have loaded the damage silently — so the check, not luck, stops it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from ev2hands.data.synthetic import SyntheticEventsDataset
from ev2hands.data.verify import DatasetIntegrityError, DatasetIntegrityWarning

from .conftest import ShardSpec, write_dataset


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    return write_dataset(tmp_path / "ds", {
        "train": [ShardSpec(seed=1), ShardSpec(seed=2)],
        "val": [ShardSpec(seed=3)],
    })  # fmt: skip


def _open(root: Path, split: str = "train", verify: str = "quick") -> SyntheticEventsDataset:
    return SyntheticEventsDataset(root, split, num_points=32, verify=verify, show_progress=False)


def _flip_byte(path: Path, dataset: str, byte: int, chunk: int | None = None) -> None:
    """XOR one byte of ``dataset``'s stored bytes (contiguous data, or chunk ``chunk``) in place."""
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        offset = ds.id.get_offset() if chunk is None else ds.id.get_chunk_info(chunk).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset + byte)
        value = fh.read(1)[0]
        fh.seek(offset + byte)
        fh.write(bytes([value ^ 0x02]))


def _edit(root: Path, shard: str, name: str, index: object, value: object) -> None:
    """Write a bad value and record the file in the manifest as the generator would (summary, size,
    sha256): a generator bug, not tampering — so only the value checks can catch it."""
    from ev2hands.synth.dataset.integrity import content_summary
    from ev2hands.synth.dataset.manifest import file_sha256

    path = root / shard
    with h5py.File(path, "r+") as f:
        f[name][index] = value
    manifest = _manifest(root)
    for entry in manifest["shards"]:
        if entry["file"] == shard:
            with h5py.File(path, "r") as f:
                entry["summary"] = content_summary(f)
            entry.update(size_bytes=path.stat().st_size, sha256=file_sha256(path))
    _write_manifest(root, manifest)


def _manifest(root: Path) -> dict:
    return json.loads((root / "manifest.json").read_text())


def _write_manifest(root: Path, manifest: dict) -> None:
    (root / "manifest.json").write_text(json.dumps(manifest))


def _drop_summaries(root: Path) -> None:
    manifest = _manifest(root)
    for entry in manifest["shards"]:
        for key in ("summary", "size_bytes", "sha256"):
            entry.pop(key, None)
    _write_manifest(root, manifest)


# --- one-byte changes ------------------------------------------------------------------------------------


def test_one_byte_in_event_offset(dataset: Path) -> None:
    before = len(_open(dataset, verify="none"))
    _flip_byte(dataset / "train-00000.h5", "sequences/event_offset", byte=8)  # low byte of entry 1: ±2
    assert len(_open(dataset, verify="none")) != before  # what used to load silently
    with pytest.raises(DatasetIntegrityError, match=r"train-00000.h5: field 'sequences/event_offset'"):
        _open(dataset)


def test_one_byte_in_event_offset_without_a_summary(dataset: Path) -> None:
    # datasets written before content summaries: the sequences' start times still expose the offset
    _drop_summaries(dataset)
    _flip_byte(dataset / "train-00000.h5", "sequences/event_offset", byte=8)
    with (
        pytest.warns(DatasetIntegrityWarning, match="no content summaries"),
        pytest.raises(
            DatasetIntegrityError, match=r"train-00000.h5: field 'sequences/event_offset' entry 1 is"
        ),
    ):
        _open(dataset)


def test_one_byte_in_camera_K(dataset: Path) -> None:
    _flip_byte(dataset / "train-00001.h5", "camera/K", byte=6)  # a high mantissa byte of fx
    before = _open(dataset, verify="none")
    assert not np.array_equal(before.shards[1].K, np.asarray(_manifest(dataset)["camera"]["K"]))
    with pytest.raises(
        DatasetIntegrityError, match=r"train-00001.h5: field 'camera/K' is .* manifest's camera.K"
    ):
        _open(dataset)


def test_flipped_events_x_chunk(dataset: Path) -> None:
    _flip_byte(dataset / "train-00000.h5", "events/x", byte=40, chunk=0)
    # full: the sha256 catches it on open
    with pytest.raises(DatasetIntegrityError, match=r"train-00000.h5: field 'sha256' does not match"):
        _open(dataset, verify="full")
    # quick does not read events/x on open; reading the items hits it with the file named (not a raw
    # HDF5 error, and not silently)
    ds = _open(dataset)
    with pytest.raises(
        DatasetIntegrityError, match=r"train-00000.h5: (cannot read dataset 'events/x'|field)"
    ):
        for i in range(len(ds)):
            ds[i]


# --- wrong values ----------------------------------------------------------------------------------------


def test_reversed_timestamps(dataset: Path) -> None:
    with h5py.File(dataset / "train-00000.h5", "r+") as f:
        f["events/t"][100:200] = f["events/t"][100:200][::-1]
    _drop_summaries(dataset)  # the structure check alone must catch it
    with (
        pytest.warns(DatasetIntegrityWarning),
        pytest.raises(
            DatasetIntegrityError, match=r"train-00000.h5: field 'events/t' steps backwards at index"
        ),
    ):
        _open(dataset)


def test_nan_ground_truth_of_a_present_hand(dataset: Path) -> None:
    _edit(dataset, "val-00000.h5", "gt/joints", (3, 1, 4, 0), np.nan)  # row 3, right hand (present)
    with pytest.raises(
        DatasetIntegrityError, match=r"val-00000.h5: field 'gt/joints' holds NaN .* row 3 .*right"
    ):
        _open(dataset, "val", verify="full")
    ds = _open(dataset, "val")  # quick: the item that uses row 3 refuses it
    rows = np.asarray(ds.index.target)
    with pytest.raises(DatasetIntegrityError, match=r"val-00000.h5: field 'gt/joints' holds NaN"):
        ds[int(np.flatnonzero(rows == 3)[0])]


def test_nan_in_an_absent_hand_is_fine(dataset: Path) -> None:
    # sequence 1 lacks the left hand: its GT is garbage by design and never checked or used
    with h5py.File(dataset / "val-00000.h5", "r") as f:
        row = int(f["sequences/gt_offset"][1])
        assert not f["gt/present"][row, 0]
    _edit(dataset, "val-00000.h5", "gt/joints", (row, 0), np.nan)
    ds = _open(dataset, "val", verify="full")
    assert len(ds) > 0


@pytest.mark.parametrize(("field", "value", "message"), [
    ("events/label", 7, r"field 'events/label' holds 7 at event 50, expected 0..3"),
    ("events/p", 0, r"field 'events/p' holds 0 at event 50, expected -1 or \+1"),
    ("events/x", 400, r"field 'events/x' holds 400 at event 50, expected 0..345"),
])  # fmt: skip
def test_event_values_out_of_range(dataset: Path, field: str, value: int, message: str) -> None:
    _edit(dataset, "val-00000.h5", field, 50, value)
    with pytest.raises(DatasetIntegrityError, match=r"val-00000.h5: " + message):
        _open(dataset, "val", verify="full")
    ds = _open(dataset, "val")
    with pytest.raises(DatasetIntegrityError, match=r"val-00000.h5: " + message):
        for i in range(len(ds)):
            ds[i]


# --- the manifest's splits ---------------------------------------------------------------------------------


def test_shard_missing_from_its_split(dataset: Path) -> None:
    manifest = _manifest(dataset)
    manifest["splits"]["train"] = ["train-00000.h5"]
    _write_manifest(dataset, manifest)
    with pytest.raises(
        DatasetIntegrityError, match=r"shard 'train-00001.h5' .* is missing from splits.train"
    ):
        _open(dataset)
    manifest["shards"] = [e for e in manifest["shards"] if e["file"] != "train-00001.h5"]
    _write_manifest(dataset, manifest)
    with pytest.raises(DatasetIntegrityError, match=r"\['train-00001.h5'\] .* belong to no split"):
        _open(dataset)


def test_shard_in_two_splits(dataset: Path) -> None:
    manifest = _manifest(dataset)
    manifest["splits"]["val"].append("train-00000.h5")
    _write_manifest(dataset, manifest)
    with pytest.raises(DatasetIntegrityError, match=r"'train-00000.h5' is listed in both splits.train and"):
        _open(dataset, "val")


def test_train_shard_moved_under_val(dataset: Path) -> None:
    manifest = _manifest(dataset)
    manifest["splits"]["train"].remove("train-00001.h5")
    manifest["splits"]["val"].append("train-00001.h5")
    _write_manifest(dataset, manifest)
    with pytest.raises(DatasetIntegrityError, match=r"listed under splits.val but its 'shards' entry says"):
        _open(dataset, "val")
    # even with the entry edited to match, the shard's own root attribute says train
    for entry in manifest["shards"]:
        if entry["file"] == "train-00001.h5":
            entry["split"] = "val"
    _write_manifest(dataset, manifest)
    with pytest.raises(
        DatasetIntegrityError, match=r"train-00001.h5: field 'split' \(root attribute\) is 'train'"
    ):
        _open(dataset, "val")


# --- truncated files ---------------------------------------------------------------------------------------


def test_truncated_shard(dataset: Path) -> None:
    path = dataset / "train-00000.h5"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(
        DatasetIntegrityError, match=r"train-00000.h5: the file has .* bytes, the manifest recorded"
    ):
        _open(dataset)
    _drop_summaries(dataset)  # no recorded size: the HDF5 error is wrapped with the file name
    with pytest.raises(DatasetIntegrityError, match=r"train-00000.h5: cannot (open|read)"):
        _open(dataset)


def test_counts_must_match_the_manifest(dataset: Path) -> None:
    manifest = _manifest(dataset)
    manifest["shards"][2]["num_events"] += 1
    _write_manifest(dataset, manifest)
    with pytest.raises(
        DatasetIntegrityError, match=r"val-00000.h5: holds \d+ for 'num_events' but the manifest"
    ):
        _open(dataset, "val")


# --- modes, the DataModule, the config and the CLI ---------------------------------------------------------


def test_verify_modes_are_checked(dataset: Path) -> None:
    with pytest.raises(ValueError, match=r"verify must be one of \('quick', 'full', 'none'\)"):
        _open(dataset, verify="paranoid")
    for mode in ("quick", "full", "none"):
        assert len(_open(dataset, verify=mode)) == len(_open(dataset, verify="none"))


def test_datamodule_and_config_pass_verify(dataset: Path) -> None:
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from ev2hands.data import SyntheticEventsDataModule
    from ev2hands.paths import CONF_DIR

    _edit(dataset, "val-00000.h5", "events/label", 50, 9)
    dm = SyntheticEventsDataModule(dataset, batch_size=2, num_points=32)
    assert dm.verify == "quick"
    dm.setup("validate")  # quick does not scan labels on open
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="data_path", overrides=[f"data.root={dataset}", "data.verify=full"])
    assert cfg.data.verify == "full"
    with pytest.raises(DatasetIntegrityError, match=r"val-00000.h5: field 'events/label' holds 9"):
        instantiate(cfg.data).setup("validate")


def test_cli_exits_non_zero_on_a_corrupt_dataset(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from ev2hands.data.__main__ import main

    _flip_byte(dataset / "train-00000.h5", "camera/K", byte=6)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["ev2hands.data", f"data.root={dataset}", "data.batch_size=2",
                                      "representation.num_points=32", "hydra.run.dir=."])  # fmt: skip
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code not in (0, None)
    assert "train-00000.h5: field 'camera/K'" in capsys.readouterr().err
