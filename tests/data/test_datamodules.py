"""SyntheticEventsDataModule / RealEventsDataModule setup and loaders."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ev2hands.data.datamodules import EpochSampler, SyntheticEventsDataModule
from ev2hands.data.synthetic import DatasetNotFoundError


def test_epoch_sampler_shuffles_per_epoch_and_carries_the_epoch() -> None:
    sampler = EpochSampler(50, shuffle=True, seed=1)
    first = list(sampler)
    assert all(epoch == 0 for epoch, _ in first)
    assert sorted(i for _, i in first) == list(range(50)) and [i for _, i in first] != list(range(50))
    assert list(sampler) == first
    sampler.set_epoch(1)
    second = list(sampler)
    assert all(epoch == 1 for epoch, _ in second) and second != first


def test_synthetic_datamodule_loaders(tiny_dataset: Path) -> None:
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=4, num_workers=0, num_points=256)
    dm.prepare_data()
    dm.setup("fit")
    train, val = dm.train_dataloader(), dm.val_dataloader()
    assert isinstance(train.sampler, EpochSampler)
    assert not train.pin_memory and not train.persistent_workers
    batch = next(iter(train))
    assert batch["events"].shape == (4, 256, 5) and batch["point_labels"].shape == (4, 256)
    assert batch["present"].shape == (4, 2) and batch["has_mano"].all()
    # val keeps the index order and repeats exactly
    v1 = [b["index"] for b in val]
    v2 = [b["index"] for b in dm.val_dataloader()]
    assert torch.equal(torch.cat(v1), torch.arange(len(dm.val_set)))
    assert all(torch.equal(a, b) for a, b in zip(v1, v2))
    dm.setup("test")
    test_batch = next(iter(dm.test_dataloader()))
    assert test_batch["shard"] == ["test-00000.h5"] * 4
    # the train order changes with the epoch
    order0 = [i for _, i in train.sampler]
    train.sampler.set_epoch(1)
    assert [i for _, i in train.sampler] != order0


def test_synthetic_datamodule_with_workers(tiny_dataset: Path) -> None:
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=8, num_workers=2, num_points=128)
    dm.setup("validate")
    loader = dm.val_dataloader()
    assert loader.persistent_workers and not loader.pin_memory
    with_workers = torch.cat([b["events"] for b in loader])
    single = torch.cat([b["events"] for b in SyntheticEventsDataModule(
        tiny_dataset, batch_size=8, num_workers=0, num_points=128).val_dataloader()])  # fmt: skip
    assert torch.equal(with_workers, single)


def test_synthetic_datamodule_missing_dataset(tmp_path: Path) -> None:
    dm = SyntheticEventsDataModule(tmp_path / "absent", batch_size=2)
    with pytest.raises(DatasetNotFoundError, match=r"python -m ev2hands\.generate size=quick output_dir="):
        dm.prepare_data()


@pytest.mark.parametrize("representation", ["raw", "lnes"])
def test_synthetic_datamodule_representations(tiny_dataset: Path, representation: str) -> None:
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=2, representation=representation, num_points=32)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    expected = (2, 32, 4) if representation == "raw" else (2, 2, 260, 346)
    assert tuple(batch["events"].shape) == expected
    assert batch["has_seg"].tolist() == [representation == "raw"] * 2
