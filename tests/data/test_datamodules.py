"""SyntheticEventsDataModule / RealEventsDataModule setup and loaders."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch

from ev2hands.data.datamodules import EpochSampler, SyntheticEventsDataModule
from ev2hands.data.synthetic import DatasetNotFoundError, SyntheticEventsDataset
from ev2hands.events.augment import EventAugmentation


def test_epoch_sampler_shuffles_per_epoch_and_carries_the_epoch() -> None:
    sampler = EpochSampler(50, shuffle=True, seed=1)
    first = list(sampler)
    assert all(epoch == 0 for epoch, _ in first)
    assert sorted(i for _, i in first) == list(range(50)) and [i for _, i in first] != list(range(50))
    assert list(sampler) == first
    sampler.set_epoch(1)
    second = list(sampler)
    assert all(epoch == 1 for epoch, _ in second) and second != first


def test_epoch_sampler_splits_each_epoch_across_ranks_and_is_kept_by_lightning() -> None:
    from torch.utils.data import DistributedSampler

    ranks = [EpochSampler(41, seed=3, num_replicas=2, rank=r) for r in (0, 1)]
    assert all(isinstance(s, DistributedSampler) for s in ranks)  # Lightning does not re-wrap these under DDP
    assert [len(s) for s in ranks] == [21, 21]
    single = EpochSampler(41, seed=3)
    for epoch in (0, 1):
        for s in (*ranks, single):
            s.set_epoch(epoch)
        parts = [list(s) for s in ranks]
        assert all(e == epoch for part in parts for e, _ in part)
        full = [i for _, i in single]
        assert [i for _, i in parts[0]] == full[0::2]
        assert [i for _, i in parts[1]] == (full + full[:1])[1::2]  # padded by wrapping to 42
    epoch1 = list(ranks[0])
    ranks[0].set_epoch(0)
    assert list(ranks[0]) != epoch1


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


class _RecordingModule(L.LightningModule):
    """Minimal model that records the item order Lightning feeds it."""

    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(5, 1)
        self.train_orders: dict[int, list[int]] = {}
        self.val_orders: list[list[int]] = []

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        self.train_orders.setdefault(self.current_epoch, []).extend(batch["index"].tolist())
        return self.layer(batch["events"]).mean()

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        if batch_idx == 0:
            self.val_orders.append([])
        self.val_orders[-1].extend(batch["index"].tolist())

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.0)


def test_lightning_fit_reshuffles_each_epoch_and_keeps_val_order(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=8, num_points=32)
    model = _RecordingModule()
    trainer = L.Trainer(max_epochs=2, limit_train_batches=3, limit_val_batches=2, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        num_sanity_val_steps=0, accelerator="cpu", default_root_dir=tmp_path)  # fmt: skip
    trainer.fit(model, datamodule=dm)
    assert model.train_orders[0] != model.train_orders[1]
    assert len(model.val_orders) == 2 and model.val_orders[0] == model.val_orders[1] == list(range(16))


class _DumpingModule(_RecordingModule):
    """Writes each rank's per-epoch train order to ``out_dir/rank<r>.json`` (DDP children share no memory)."""

    def __init__(self, out_dir: str) -> None:
        super().__init__()
        self.out_dir = out_dir

    def on_train_end(self) -> None:
        Path(self.out_dir, f"rank{self.global_rank}.json").write_text(json.dumps(self.train_orders))


@pytest.mark.slow
def test_lightning_ddp_gives_each_epoch_its_own_split_order(tiny_dataset: Path, tmp_path: Path) -> None:
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=4, num_points=32)
    trainer = L.Trainer(max_epochs=2, limit_train_batches=3, limit_val_batches=0, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        num_sanity_val_steps=0, accelerator="cpu", devices=2, strategy="ddp_spawn",
                        default_root_dir=tmp_path)  # fmt: skip
    trainer.fit(_DumpingModule(str(tmp_path)), datamodule=dm)
    orders = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    for epoch in ("0", "1"):
        assert not set(orders[0][epoch]) & set(orders[1][epoch])  # ranks split the epoch
    assert orders[0]["0"] != orders[0]["1"]  # and every epoch has its own order
    sampler = EpochSampler(len(SyntheticEventsDataset(tiny_dataset, "train", num_points=32)), seed=0)
    sampler.set_epoch(1)
    assert orders[0]["1"] == [i for _, i in sampler][0::2][: len(orders[0]["1"])]


def test_augment_mapping_builds_event_augmentation(tiny_dataset: Path) -> None:
    dm = SyntheticEventsDataModule(
        tiny_dataset, augment={"noise_fraction": 0.1, "window_scale_range": [0.8, 1.2]}
    )
    assert isinstance(dm.augment, EventAugmentation) and dm.augment.window_scale_range == (0.8, 1.2)
    dm.setup("fit")
    assert dm.train_set.augment is dm.augment and dm.val_set.augment is None
    assert SyntheticEventsDataModule(tiny_dataset, augment={}).augment is None
    with pytest.raises(ValueError, match="unknown option"):
        SyntheticEventsDataModule(tiny_dataset, augment={"noise": 0.1})


def test_max_val_windows_spreads_validation_over_the_whole_split(tiny_dataset: Path) -> None:
    full = SyntheticEventsDataModule(tiny_dataset, batch_size=4, num_points=64)
    full.setup("validate")
    size = len(full.val_set)
    assert size > 7
    dm = SyntheticEventsDataModule(tiny_dataset, batch_size=4, num_points=64, max_val_windows=7)
    dm.setup("validate")
    indices = torch.cat([b["index"] for b in dm.val_dataloader()])
    assert len(indices) == 7 and int(indices[0]) == 0 and int(indices[-1]) == size - 1
    assert torch.all(indices.diff() > 0)
    big = SyntheticEventsDataModule(tiny_dataset, batch_size=4, num_points=64, max_val_windows=10 * size)
    assert len(big.val_dataloader().dataset) == size
    with pytest.raises(ValueError, match="max_val_windows"):
        SyntheticEventsDataModule(tiny_dataset, batch_size=4, max_val_windows=0)
