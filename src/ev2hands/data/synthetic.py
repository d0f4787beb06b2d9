"""Dataset over the synthetic HDF5 shards written by ``ev2hands.generate`` (layout: docs/architecture.md)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from ev2hands.events.geometric import GeometricTransform, warp_events
from ev2hands.events.stream import EventStream

from .base import WindowDataset, progress
from .encode import check_representation, encode_window
from .geometric_targets import hand_param_spaces, transform_targets
from .targets import project_joints, zero_missing_hands
from .verify import DatasetIntegrityError, check_item, check_manifest_splits, check_verify, read_shard_arrays
from .windows import WindowIndex, sequence_windows

__all__ = ["DatasetNotFoundError", "SyntheticEventsDataset", "generate_command", "load_manifest"]

MANIFEST_NAME = "manifest.json"
FORMAT_NAME = "ev2hands-synthetic"
FORMAT_VERSION = 1
EVENT_FIELDS = ("x", "y", "t", "p", "label")
#: HDF5 chunk cache per open dataset (h5py's default is 1 MiB).
CHUNK_CACHE_BYTES = 2 << 20
GT_FIELDS = ("t", "joints", "present", "global_orient", "hand_pose", "betas", "transl", "action", "sequence")

#: A training-time augmentation of a window's raw events: an ``ev2hands.events.augment.EventAugmentation``
#: or any callable ``augment(stream, rng) -> stream``.
Augment = Callable[[EventStream, np.random.Generator], EventStream] | Any


def _read(dataset: h5py.Dataset, sl: Any, path: Path) -> np.ndarray:
    """``dataset[sl]``; HDF5 errors (a corrupt chunk) become a ``DatasetIntegrityError`` naming the file."""
    try:
        return dataset[sl]
    except (OSError, RuntimeError) as err:
        raise DatasetIntegrityError(
            f"{path}: cannot read dataset '{dataset.name.lstrip('/')}' ({type(err).__name__}: {err}); the "
            "shard is corrupt — regenerate it"
        ) from err


class DatasetNotFoundError(FileNotFoundError):
    """The dataset folder or its ``manifest.json`` does not exist."""


def generate_command(root: str | os.PathLike[str], size: str | None = None) -> str:
    """The command that writes a synthetic dataset into ``root``: ``size`` defaults to the folder's name
    when that names a size (``data/synthetic/demo`` → ``size=demo``), else ``quick``."""
    if size is None:
        from ev2hands.paths import CONF_DIR

        name = Path(root).name
        size = name if name.isidentifier() and (CONF_DIR / "size" / f"{name}.yaml").is_file() else "quick"
    return f"python -m ev2hands.generate size={size} output_dir={Path(root)}"


def load_manifest(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check ``root/manifest.json``.

    Raises :class:`DatasetNotFoundError` (with the generate command) when it does not exist.
    """
    root = Path(root)
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise DatasetNotFoundError(
            f"no synthetic dataset at {root}: {path} does not exist. Generate one with:\n"
            f"    {generate_command(root)}"
        )
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    if manifest.get("format") != FORMAT_NAME:
        raise ValueError(f"{path}: field 'format' must be {FORMAT_NAME!r}, got {manifest.get('format')!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: field 'format_version' must be {FORMAT_VERSION}, got {manifest.get('format_version')!r}"
        )
    if not isinstance(manifest.get("splits"), dict):
        raise ValueError(f"{path}: field 'splits' must map split names to lists of shard files")
    return manifest


@dataclass(frozen=True)
class _ShardInfo:
    file: str
    K: np.ndarray
    width: int
    height: int
    sequence_id: np.ndarray  # (S,) value of gt/sequence of each sequence
    sequence_action: np.ndarray  # (S,)
    sequence_subject: np.ndarray  # (S,)
    event_offset: np.ndarray  # (S+1,)


class SyntheticEventsDataset(WindowDataset):
    """Windows of the synthetic shards of one split, each encoded with its targets at the window's end.

    ``__getitem__(i)`` is a pure function of ``(i, seed)`` (plus the epoch when ``train=True``): no internal
    state, no dependence on worker count or access order. HDF5 files are opened lazily in the process that
    reads them and are never part of the pickled state, so any ``num_workers`` and fork/spawn work.

    Target of a window: the last GT sample at or before ``t_end_us`` within the window's sequence (GT is at
    ≥ 1 kHz, so at most one GT period old; the sequence's first sample if the window ends before it).

    Args:
        root: dataset folder with ``manifest.json``.
        split: a split named in the manifest (``train``, ``val``, ``test``).
        representation: ``"ec"`` (event cloud ``(M, 5)``), ``"raw"`` (points ``(M, 4)``) or ``"lnes"``
            (image ``(2, H, W)`` over the ``lnes_window_us`` before the window's end).
        window: ``"time"`` (``window_us`` every ``stride_us``, extended to ``min_events``) or ``"count"``
            (``count`` events every ``count_stride`` events, default ``count // 2``).
        num_points, counts: ``M`` and the EC count channels (``"raw"`` or ``"normalized"``).
        label_rule: EC per-point labels: ``"unanimous"`` (a pixel whose events disagree → class 3) or
            ``"majority"`` (more than half of the pixel's events, else 3).
        show_progress: a progress bar (stderr) while the shards are indexed (reads every ``events/t``).
        verify: ``"quick"`` (default: sizes, counts, splits, structure and the content summary written at
            generation), ``"full"`` (also each shard's sha256 and a scan of every value) or ``"none"``; see
            :mod:`ev2hands.data.verify`. Each item also checks its own events and targets.
        augment: an ``EventAugmentation`` (or a callable ``augment(stream, rng) -> stream``) applied to the
            raw events when ``train=True``; its ``window_scale_range`` re-cuts time windows as
            ``[t_end - w', t_end)`` (looking back at most the window's own number of events). Its geometric
            options (``rotate_deg``, ``tilt_deg``, ``mirror_prob``) first move the raw window's events
            (:func:`ev2hands.events.geometric.warp_events` with the shard's ``K``) and the targets
            (:func:`ev2hands.data.geometric_targets.transform_targets`) by one drawn camera rotation/mirror.
        seed: base seed; item ``i`` uses ``item_seed(seed, i)`` in evaluation and
            ``item_seed(seed, i, epoch)`` in training (see :meth:`set_epoch`).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str,
        representation: str = "ec",
        window: str = "time",
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = None,
        count: int = 2048,
        num_points: int = 2048,
        counts: str = "raw",
        augment: Augment | None = None,
        seed: int = 0,
        train: bool = False,
        count_stride: int | None = None,
        lnes_window_us: int = 100_000,
        label_rule: str = "unanimous",
        show_progress: bool = True,
        verify: str = "quick",
    ) -> None:
        check_representation(representation)
        self.root = Path(root)
        self.split = split
        self.representation = representation
        self.num_points = int(num_points)
        self.counts = counts
        self.augment = augment
        self.seed = int(seed)
        self.train = bool(train)
        self.lnes_window_us = int(lnes_window_us)
        self.label_rule = label_rule
        self.window = window
        self.window_us = int(window_us)
        self.min_events = None if min_events is None else int(min_events)
        self.epoch = 0
        self.verify = check_verify(verify)
        self.manifest = load_manifest(self.root)
        manifest_path = self.root / MANIFEST_NAME
        self._entries = check_manifest_splits(self.manifest, manifest_path, self.verify)
        splits = self.manifest["splits"]
        if split not in splits:
            raise ValueError(f"{manifest_path}: no split {split!r}; available splits: {sorted(splits)}")
        files = list(splits[split])
        if not files:
            raise ValueError(
                f"{manifest_path}: split {split!r} lists no shards; regenerate with a larger size, e.g.\n"
                f"    {generate_command(self.root)}"
            )
        self.actions: list[str] = list(self.manifest.get("actions", []))
        self.num_pca_comps = int(self.manifest.get("hand_model", {}).get("num_pca_comps", 0)) or None
        self.shards: list[_ShardInfo] = []
        parts: list[WindowIndex] = []
        for number, name in enumerate(progress(files, f"indexing {split} windows", "shard", show_progress)):
            info, part = self._index_shard(
                number, name, window, window_us, stride_us, min_events, count, count_stride
            )
            self.shards.append(info)
            parts.append(part)
        self.index = WindowIndex.concatenate(parts)
        if not len(self.index):
            raise ValueError(f"{manifest_path}: split {split!r} has no non-empty windows in {files}")
        self._files: dict[int, dict[str, h5py.Dataset]] = {}
        self._pid = os.getpid()
        geometric = getattr(augment, "geometric", None) if self.train else None
        self.geometric = geometric
        self._hand_spaces = (
            None
            if geometric is None
            else hand_param_spaces(self.manifest.get("hand_model", {}), str(manifest_path))
        )

    def geometric_transform(self, seed: int) -> GeometricTransform | None:
        """The camera rotation / mirror of a training item with seed ``seed`` (``None`` when off); drawn from
        its own generator, so the other augmentations' draws do not change when it is switched on."""
        if self.geometric is None or not self.train:
            return None
        transform = self.geometric.sample(np.random.default_rng([int(seed), 0x6E0]))
        return None if transform.is_identity else transform

    def _index_shard(
        self,
        number: int,
        name: str,
        window: str,
        window_us: int,
        stride_us: int,
        min_events: int | None,
        count: int,
        count_stride: int | None,
    ) -> tuple[_ShardInfo, WindowIndex]:
        path = self.root / name
        if not path.is_file():
            raise FileNotFoundError(
                f"{self.root / MANIFEST_NAME}: shard {name!r} of split {self.split!r} is missing ({path})"
            )
        a = read_shard_arrays(path, self.split, self._entries.get(name), self.manifest, self.verify)
        K, width, height, t, gt_t = a.K, a.width, a.height, a.t, a.gt_t
        gt_sequence, actions, subjects = a.gt_sequence, a.actions, a.subjects
        event_offset, gt_offset = a.event_offset, a.gt_offset
        num_seq = len(event_offset) - 1
        parts = []
        seq_ids = np.full(num_seq, -1, np.int64)
        for s in range(num_seq):
            e0, e1, g0, g1 = event_offset[s], event_offset[s + 1], gt_offset[s], gt_offset[s + 1]
            if g1 == g0:
                continue
            seq_ids[s] = gt_sequence[g0]
            t_seq = t[e0:e1]
            start, end, t_end, num_empty = sequence_windows(
                t_seq, window, window_us, stride_us, min_events, count, count_stride
            )
            if self.representation == "lnes":
                lnes_start = np.searchsorted(t_seq, t_end - self.lnes_window_us, side="left")
                start = np.minimum(start, lnes_start)
            target = g0 + np.clip(np.searchsorted(gt_t[g0:g1], t_end, side="right") - 1, 0, g1 - g0 - 1)
            parts.append(
                WindowIndex(
                    source=np.full(len(start), number, np.int32),
                    sequence=np.full(len(start), s, np.int32),
                    start=e0 + start,
                    end=e0 + end,
                    t_end_us=t_end,
                    target=target,
                    num_empty=num_empty,
                )
            )
        info = _ShardInfo(name, K, width, height, seq_ids, actions, subjects, event_offset)
        return info, WindowIndex.concatenate(parts)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_files"] = {}
        return state

    def _file(self, number: int) -> dict[str, h5py.Dataset]:
        """Open datasets of shard ``number`` in this process (kept open: HDF5's chunk cache is per open
        dataset, so re-opening per item would decompress a chunk on every read)."""
        if self._pid != os.getpid():
            self._files = {}
            self._pid = os.getpid()
        handles = self._files.get(number)
        if handles is None:
            path = self.root / self.shards[number].file
            try:
                f = h5py.File(path, "r", rdcc_nbytes=CHUNK_CACHE_BYTES)
            except OSError as err:
                raise DatasetIntegrityError(f"{path}: cannot open the HDF5 shard ({err})") from err
            from ev2hands.events.readers.hdf5_io import check_hdf5_self_contained

            try:
                check_hdf5_self_contained(f, path)  # no external/soft links, external or virtual data
            except BaseException:
                f.close()
                raise
            handles = {f"events/{k}": f[f"events/{k}"] for k in EVENT_FIELDS}
            handles.update({f"gt/{k}": f[f"gt/{k}"] for k in GT_FIELDS})
            self._files[number] = handles
        return handles

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, Any]:
        """Item ``index`` (or ``(epoch, index)`` from :class:`~ev2hands.data.datamodules.EpochSampler`)."""
        i, seed = self.resolve(index)
        number = int(self.index.source[i])
        seq = int(self.index.sequence[i])
        s, e, g = int(self.index.start[i]), int(self.index.end[i]), int(self.index.target[i])
        shard = self.shards[number]
        h = self._file(number)
        t_end = int(self.index.t_end_us[i])

        path = self.root / shard.file
        transform = self.geometric_transform(seed)

        def read(i0: int, i1: int) -> EventStream:
            nonlocal transform
            x, y, t, p, label = (_read(h[f"events/{k}"], np.s_[i0:i1], path) for k in EVENT_FIELDS)
            check_item(path, x, y, t, p, label, shard.width, shard.height, {}, np.zeros(2, bool), i0, g)
            stream = EventStream(x, y, t, p, shard.width, shard.height, label)
            if transform is not None:
                warped = warp_events(stream, shard.K, transform)
                if len(warped):
                    return warped
                transform = None  # every event left the sensor: this item keeps its own view
            return stream

        stream = self.training_events(h["events/t"], read, int(shard.event_offset[seq]), s, e, t_end, seed)
        events, point_labels = encode_window(
            stream.x, stream.y, stream.t, stream.p, shard.width, shard.height,
            representation=self.representation, num_points=self.num_points, counts=self.counts,
            seed=seed, labels=stream.label, lnes_window_us=self.lnes_window_us,
            t_end_us=t_end, label_rule=self.label_rule,
        )  # fmt: skip
        present = np.asarray(_read(h["gt/present"], g, path), dtype=bool)
        raw = {
            key: _read(h[f"gt/{key}"], g, path)
            for key in ("global_orient", "hand_pose", "betas", "transl", "joints")
        }
        check_item(path, *([np.zeros(0, np.int64)] * 5), shard.width, shard.height, raw, present, s, g)
        hands = zero_missing_hands(raw, present)
        if transform is not None:
            hands, present = transform_targets(hands, present, transform, self._hand_spaces)
        action_id = int(shard.sequence_action[seq])
        item: dict[str, Any] = {
            "events": torch.from_numpy(events),
            **{key: torch.from_numpy(value) for key, value in hands.items()},
            "present": torch.from_numpy(present.copy()),
            "joints_2d": torch.from_numpy(project_joints(hands["joints"], shard.K, present)),
            "K": torch.from_numpy(shard.K.astype(np.float32)),
            "t_end_us": t_end,
            "index": i,
            "shard": shard.file,
            "sequence": int(shard.sequence_id[seq]),
            "subject": int(shard.sequence_subject[seq]),
            "action": self.actions[action_id] if 0 <= action_id < len(self.actions) else str(action_id),
            "has_mano": True,
            "has_seg": point_labels is not None,
        }
        if point_labels is not None:
            item["point_labels"] = torch.from_numpy(point_labels)
        return item
