"""Synthetic shards must not read other files (external storage and links are refused on open)."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from ev2hands.data.synthetic import SyntheticEventsDataset
from ev2hands.events.readers.hdf5_io import UnsafeHDF5Error

from .conftest import ShardSpec, write_dataset


def _externalise_x(shard: Path, tmp_path: Path) -> None:
    """Replace ``events/x`` by a dataset stored in another file holding the same values."""
    with h5py.File(shard, "r+") as f:
        x = f["events/x"][:]
        del f["events/x"]
        outside = tmp_path / "outside.bin"
        outside.write_bytes(x.astype("<u2").tobytes())
        f["events"].create_dataset("x", shape=x.shape, dtype="<u2", external=[(str(outside), 0, 2 * len(x))])


def _link_gt(shard: Path, tmp_path: Path) -> None:
    with h5py.File(shard, "r+") as f:
        other = tmp_path / "gt_elsewhere.h5"
        with h5py.File(other, "w") as fo:
            fo["t"] = f["gt/t"][:]
        del f["gt/t"]
        f["gt/t"] = h5py.ExternalLink(str(other), "/t")


@pytest.mark.parametrize(("edit", "where"), [(_externalise_x, "'events/x' is stored in external file"),
                                             (_link_gt, "'gt/t' is an external link to")])  # fmt: skip
@pytest.mark.parametrize("verify", ["none", "quick"])
def test_hostile_shard_is_refused_on_open(tmp_path: Path, edit, where: str, verify: str) -> None:
    root = write_dataset(tmp_path / "ds", {"train": [ShardSpec(seed=1)]})
    edit(root / "train-00000.h5", tmp_path)
    with pytest.raises(UnsafeHDF5Error, match=rf"train-00000.h5: {where}"):
        SyntheticEventsDataset(root, "train", verify=verify)


def test_shard_swapped_after_open_is_refused_when_items_open_it(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "ds", {"train": [ShardSpec(seed=1)]})
    dataset = SyntheticEventsDataset(root, "train", verify="none")  # indexed; items open the shard later
    backup = tmp_path / "backup.h5"
    shutil.copy(root / "train-00000.h5", backup)
    _externalise_x(root / "train-00000.h5", tmp_path)
    with pytest.raises(UnsafeHDF5Error, match=r"train-00000.h5: 'events/x' is stored in external file"):
        dataset[0]
    shutil.copy(backup, root / "train-00000.h5")
    assert np.isfinite(dataset[0]["events"].numpy()).all()  # the refused handle was closed, not cached


def test_every_other_shard_reader_refuses_an_external_shard(tmp_path: Path) -> None:
    """The preview, the distinct-pose count, the events statistics' camera read and predict's intrinsics
    lookup open shards too: each refuses the external-storage shard before reading from it."""
    from ev2hands.predict.api import recording_intrinsics
    from ev2hands.synth.dataset.poses import root_relative_poses
    from ev2hands.synth.dataset.preview import shard_timeline

    root = write_dataset(tmp_path / "ds", {"train": [ShardSpec(seed=1)]})
    shard = root / "train-00000.h5"
    _externalise_x(shard, tmp_path)
    match = r"train-00000.h5: 'events/x' is stored in external file"
    for read in (
        lambda: shard_timeline(shard, 0),
        lambda: root_relative_poses(root),
        lambda: recording_intrinsics(shard),
    ):
        with pytest.raises(UnsafeHDF5Error, match=match):
            read()
