"""LightningDataModules over the synthetic shards and over real recordings."""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from .collate import collate_event_batch
from .real import RealEventsDataset, find_recordings, select_recordings
from .synthetic import Augment, SyntheticEventsDataset, load_manifest

__all__ = ["EpochSampler", "RealEventsDataModule", "SyntheticEventsDataModule", "build_augment"]


class EpochSampler(DistributedSampler):
    """Training sampler yielding ``(epoch, index)`` pairs, shuffled by a seeded ``(seed, epoch)`` generator.

    The epoch travels with each index into the worker, so an item's training randomness depends on
    ``(seed, epoch, index)`` only, also with ``persistent_workers`` (whose dataset copies never see a
    ``set_epoch`` made in the main process). Lightning calls :meth:`set_epoch` before every epoch.

    It is a ``DistributedSampler``: with ``num_replicas > 1`` rank ``r`` takes every ``num_replicas``-th item
    of the epoch's permutation (padded by wrapping, like ``DistributedSampler``), and Lightning keeps it under
    DDP instead of wrapping it (a wrapper would not forward ``set_epoch`` and every epoch would repeat).
    """

    def __init__(
        self, num_items: int, shuffle: bool = True, seed: int = 0, num_replicas: int = 1, rank: int = 0
    ) -> None:
        super().__init__(
            range(int(num_items)), num_replicas=int(num_replicas), rank=int(rank), shuffle=bool(shuffle),
            seed=int(seed), drop_last=False,
        )  # fmt: skip
        self.num_items = int(num_items)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose order (and item randomness) the next iteration yields."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[tuple[int, int]]:  # type: ignore[override]
        order = (
            np.random.default_rng([self.seed, self.epoch]).permutation(self.num_items)
            if self.shuffle
            else np.arange(self.num_items)
        )
        if self.num_replicas > 1 and self.num_items:
            order = np.resize(order, self.total_size)[self.rank :: self.num_replicas]
        epoch = self.epoch
        return iter([(epoch, int(i)) for i in order])


def build_augment(augment: Augment | Mapping[str, Any] | None) -> Augment | None:
    """``None``, an ``EventAugmentation`` / callable ``augment(stream, rng) -> stream``, or a mapping of
    :class:`ev2hands.events.augment.EventAugmentation` fields (e.g. ``{"noise_fraction": 0.03,
    "polarity_swap_prob": 0.1, "window_scale_range": [0.8, 1.25]}``, or the geometric ones
    ``{"rotate_deg": 180, "tilt_deg": 10, "mirror_prob": 0.5}``, alone or combined). A mapping that is empty
    or whose options are all off (0 / null): no augmentation."""
    if augment is None or callable(augment) or hasattr(augment, "apply"):
        return augment
    if isinstance(augment, Mapping):
        from ev2hands.events.augment import EventAugmentation

        options = dict(augment)
        if options.get("window_scale_range") is not None:
            options["window_scale_range"] = tuple(options["window_scale_range"])
        try:
            built = EventAugmentation(**options)
        except TypeError as exc:
            raise ValueError(f"augment: unknown option(s) in {sorted(options)} ({exc})") from exc
        return None if built == EventAugmentation() else built
    raise ValueError(f"augment must be None, a callable or a mapping, got {type(augment).__name__}")


def evenly_spaced_subset(dataset: Dataset, max_items: int | None) -> Dataset:
    """``dataset`` itself, or at most ``max_items`` of its items evenly spaced over the whole index range.

    Validation on a subset then still covers every sequence and action (the first ``k`` batches of an
    index-ordered split would cover only its first sequences).
    """
    size = len(dataset)  # type: ignore[arg-type]
    if max_items is None or size <= max_items:
        return dataset
    indices = np.unique(np.linspace(0, size - 1, int(max_items)).round().astype(np.int64))
    return Subset(dataset, indices.tolist())


class _EventDataModule(L.LightningDataModule):
    """Shared loader logic: train shuffles with :class:`EpochSampler`, val/test keep the index order."""

    def __init__(
        self,
        batch_size: int,
        num_workers: int,
        seed: int,
        pin_memory: bool | None,
        drop_last: bool,
        eval_batch_size: int | None,
        max_val_windows: int | None = None,
    ) -> None:
        super().__init__()
        if int(batch_size) <= 0:
            raise ValueError(f"batch_size must be positive, got {batch_size}")
        if int(num_workers) < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers}")
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size or batch_size)
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else bool(pin_memory)
        self.drop_last = bool(drop_last)
        if max_val_windows is not None and int(max_val_windows) <= 0:
            raise ValueError(f"max_val_windows must be positive or null, got {max_val_windows}")
        self.max_val_windows = None if max_val_windows is None else int(max_val_windows)
        self.train_set: Dataset | None = None
        self.val_set: Dataset | None = None
        self.test_set: Dataset | None = None

    def _replicas(self) -> tuple[int, int]:
        """``(world_size, global_rank)`` of the attached Lightning trainer, ``(1, 0)`` without one."""
        trainer = getattr(self, "trainer", None)
        if trainer is None:
            return 1, 0
        return int(trainer.world_size), int(trainer.global_rank)

    def _loader(self, dataset: Dataset, train: bool) -> DataLoader:
        sampler = None
        if train:
            world_size, rank = self._replicas()
            sampler = EpochSampler(
                len(dataset),
                shuffle=True,
                seed=self.seed,
                num_replicas=world_size,
                rank=rank,  # type: ignore[arg-type]
            )
        return DataLoader(
            dataset,
            batch_size=self.batch_size if train else self.eval_batch_size,
            sampler=sampler,
            shuffle=False if not train else None,
            num_workers=self.num_workers,
            collate_fn=collate_event_batch,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            drop_last=self.drop_last and train,
        )

    def train_dataloader(self) -> DataLoader:
        if self.train_set is None:
            self.setup("fit")
        assert self.train_set is not None
        return self._loader(self.train_set, train=True)

    def val_dataloader(self) -> DataLoader | list:
        if self.val_set is None:
            self.setup("validate")
        if self.val_set is None:
            return []
        return self._loader(evenly_spaced_subset(self.val_set, self.max_val_windows), train=False)

    def test_dataloader(self) -> DataLoader:
        if self.test_set is None:
            self.setup("test")
        assert self.test_set is not None
        return self._loader(self.test_set, train=False)

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()


class SyntheticEventsDataModule(_EventDataModule):
    """Train/val/test :class:`~ev2hands.data.synthetic.SyntheticEventsDataset` s from the manifest's splits.

    Window and representation arguments are those of the dataset; ``augment`` (callable or mapping, see
    :func:`build_augment`, including the geometric ``rotate_deg``, ``tilt_deg``, ``mirror_prob``) applies to
    the train split only; val and test items are never augmented. ``pin_memory=None`` pins only when CUDA is
    available; workers persist only when ``num_workers > 0``. ``verify`` (``"quick"`` default, ``"full"``,
    ``"none"``): how much every shard is checked against the manifest when a split is opened
    (:mod:`ev2hands.data.verify`). ``max_val_windows``: validate on at most this many windows, evenly spaced
    over the whole val split (``None``: every window).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        batch_size: int = 32,
        num_workers: int = 0,
        representation: str = "ec",
        window: str = "time",
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = None,
        count: int = 2048,
        count_stride: int | None = None,
        num_points: int = 2048,
        counts: str = "raw",
        augment: Augment | Mapping[str, Any] | None = None,
        seed: int = 0,
        lnes_window_us: int = 100_000,
        pin_memory: bool | None = None,
        drop_last: bool = False,
        eval_batch_size: int | None = None,
        splits: Mapping[str, str] | None = None,
        label_rule: str = "unanimous",
        verify: str = "quick",
        max_val_windows: int | None = None,
    ) -> None:
        super().__init__(
            batch_size, num_workers, seed, pin_memory, drop_last, eval_batch_size, max_val_windows
        )
        from .verify import check_verify

        self.verify = check_verify(verify)
        self.root = Path(root)
        self.augment = build_augment(augment)
        self.split_names = {"train": "train", "val": "val", "test": "test", **dict(splits or {})}
        self.dataset_kwargs: dict[str, Any] = dict(
            representation=representation, window=window, window_us=window_us, stride_us=stride_us,
            min_events=min_events, count=count, count_stride=count_stride, num_points=num_points,
            counts=counts, seed=seed, lnes_window_us=lnes_window_us, label_rule=label_rule, verify=verify,
        )  # fmt: skip

    def prepare_data(self) -> None:
        """Fail early (with the generate command) when the dataset does not exist."""
        load_manifest(self.root)

    def _dataset(self, role: str) -> SyntheticEventsDataset:
        train = role == "train"
        return SyntheticEventsDataset(
            self.root, self.split_names[role], augment=self.augment if train else None, train=train,
            **self.dataset_kwargs,
        )  # fmt: skip

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and self.train_set is None:
            self.train_set = self._dataset("train")
        if stage in (None, "fit", "validate") and self.val_set is None:
            self.val_set = self._dataset("val")
        if stage in (None, "test", "predict") and self.test_set is None:
            self.test_set = self._dataset("test")


class RealEventsDataModule(_EventDataModule):
    """Real recordings (Ev2Hands-R pickles or AEDAT4 + GT ``.npz``) split by subject.

    ``train_subjects`` / ``val_subjects`` / ``test_subjects``: subject ids (``3`` matches
    ``subject_3_event.pickle`` and ``hands_3_event.pickle``) or recording names (``"hands_2"``). A subject
    without a recording raises a ``ValueError``; a split with no subjects has no loader (``val``: an empty
    list, which Lightning skips). ``max_val_windows`` as in :class:`SyntheticEventsDataModule`. ``augment``:
    the raw-event options only; the geometric ones (``rotate_deg``, ``tilt_deg``, ``mirror_prob``) raise a
    ``ValueError``, since a real item carries no MANO GT to move with its events.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        train_subjects: Sequence[int | str] = (),
        val_subjects: Sequence[int | str] = (),
        test_subjects: Sequence[int | str] = (),
        batch_size: int = 32,
        num_workers: int = 0,
        representation: str = "ec",
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = 2048,
        num_points: int = 2048,
        counts: str = "raw",
        undistort: bool = True,
        augment: Augment | Mapping[str, Any] | None = None,
        seed: int = 0,
        max_frame_offset_us: float | None = None,
        lnes_window_us: int = 100_000,
        pin_memory: bool | None = None,
        drop_last: bool = False,
        eval_batch_size: int | None = None,
        max_val_windows: int | None = None,
    ) -> None:
        super().__init__(
            batch_size, num_workers, seed, pin_memory, drop_last, eval_batch_size, max_val_windows
        )
        self.root = Path(root)
        self.subjects = {
            "train": list(train_subjects or []),
            "val": list(val_subjects or []),
            "test": list(test_subjects or []),
        }
        overlap = {str(s) for s in self.subjects["train"]} & {str(s) for s in self.subjects["test"]}
        if overlap:
            warnings.warn(f"subjects {sorted(overlap)} are in both train and test", stacklevel=2)
        self.augment = build_augment(augment)
        if getattr(self.augment, "geometric", None) is not None:
            raise ValueError(
                f"RealEventsDataModule({self.root}): augment.rotate_deg / tilt_deg / mirror_prob are "
                "synthetic-only (they move the MANO GT with the events); set them to 0 (e.g. augment=none)"
            )
        self.dataset_kwargs: dict[str, Any] = dict(
            representation=representation, window_us=window_us, stride_us=stride_us, min_events=min_events,
            num_points=num_points, counts=counts, undistort=undistort, seed=seed,
            max_frame_offset_us=max_frame_offset_us, lnes_window_us=lnes_window_us,
        )  # fmt: skip

    def recordings(self, role: str) -> list[Path]:
        """Recording files of split ``role`` (``train``, ``val``, ``test``)."""
        paths = find_recordings(self.root)
        if not paths:
            raise FileNotFoundError(
                f"no recordings (*.pickle, *.pkl, *.aedat4) in {self.root}; put Ev2Hands-R pickles there"
            )
        return select_recordings(paths, self.subjects[role], where=f"{self.root} ({role} split): ")

    def prepare_data(self) -> None:
        """Check that every configured subject has a recording."""
        for role, subjects in self.subjects.items():
            if subjects:
                self.recordings(role)

    def _dataset(self, role: str) -> RealEventsDataset | None:
        if not self.subjects[role]:
            return None
        train = role == "train"
        return RealEventsDataset(
            self.recordings(role), augment=self.augment if train else None, train=train, **self.dataset_kwargs
        )

    def setup(self, stage: str | None = None) -> None:
        for role, stages in (("train", (None, "fit")), ("val", (None, "fit", "validate")),
                             ("test", (None, "test", "predict"))):  # fmt: skip
            if stage in stages and getattr(self, f"{role}_set") is None:
                setattr(self, f"{role}_set", self._dataset(role))
        if stage == "fit" and self.train_set is None:
            raise ValueError(f"RealEventsDataModule({self.root}): train_subjects is empty")
        if stage in ("test", "predict") and self.test_set is None:
            raise ValueError(f"RealEventsDataModule({self.root}): test_subjects is empty")
