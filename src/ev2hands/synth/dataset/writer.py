"""HDF5 shard writer in exactly the layout of docs/architecture.md ("Synthetic dataset layout").

A shard holds several sequences one after another on one time axis (``t`` non-decreasing for events and
strictly increasing for GT, ``gap_us`` between sequences). It is written under ``.<name>.tmp`` and only
renamed to ``<name>`` by :meth:`ShardWriter.finish` after its sha256 and sidecar record exist, so a killed
job never leaves a file that looks finished.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ev2hands.synth.dataset.manifest import (
    FORMAT_VERSION,
    file_sha256,
    tmp_shard_path,
    write_shard_record,
)

__all__ = ["EVENT_DTYPES", "GT_FIELDS", "ShardWriter"]

EVENT_DTYPES = {"x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.int8, "label": np.uint8}
#: GT dataset name → (dtype, trailing shape given the number of PCA components P).
GT_FIELDS = {
    "joints": (np.float32, lambda p: (2, 21, 3)),
    "present": (np.bool_, lambda p: (2,)),
    "global_orient": (np.float32, lambda p: (2, 3)),
    "hand_pose": (np.float32, lambda p: (2, p)),
    "betas": (np.float32, lambda p: (2, 10)),
    "transl": (np.float32, lambda p: (2, 3)),
}
_EVENT_CHUNK = 1 << 16
_NUM_LABELS = 4  # 0 background/forearm, 1 left, 2 right, 3 noise ("no class")


class ShardWriter:
    """Write one shard: ``add_events``/``add_gt`` per sequence between ``begin_sequence``/``end_sequence``.

    Args:
        final_path: ``DIR/<split>-NNNNN.h5``.
        split, seed: stored as root attributes.
        config_yaml: resolved dataset config (YAML text), root attribute ``config``.
        K: (3,3) intrinsics; width, height: pixels.
        num_pca_comps: P of ``gt/hand_pose``.
        compression: ``"gzip"`` (default, level 4) or ``"lzf"``.
        gap_us: time gap inserted between consecutive sequences.
    """

    def __init__(
        self,
        final_path: str | Path,
        *,
        split: str,
        seed: int,
        config_yaml: str,
        K: np.ndarray,
        width: int,
        height: int,
        num_pca_comps: int,
        compression: str = "gzip",
        gap_us: int = 100_000,
    ) -> None:
        if compression not in ("gzip", "lzf"):
            raise ValueError(f"compression must be 'gzip' or 'lzf', got {compression!r}")
        self.final_path = Path(final_path)
        self.tmp_path = tmp_shard_path(self.final_path)
        self.gap_us = int(gap_us)
        self._comp: dict[str, Any] = {"compression": compression}
        if compression == "gzip":
            self._comp["compression_opts"] = 4
        self._file = h5py.File(self.tmp_path, "w", track_order=True)
        f = self._file
        f.attrs["split"] = split
        f.attrs["seed"] = int(seed)
        f.attrs["config"] = config_yaml
        f.attrs["format_version"] = FORMAT_VERSION
        cam = f.create_dataset("camera/K", data=np.asarray(K, dtype=np.float64))
        cam.attrs["width"] = int(width)
        cam.attrs["height"] = int(height)
        f["camera"].attrs["width"] = int(width)
        f["camera"].attrs["height"] = int(height)
        for name, dtype in EVENT_DTYPES.items():
            f.create_dataset(
                f"events/{name}",
                shape=(0,),
                maxshape=(None,),
                dtype=dtype,
                chunks=(_EVENT_CHUNK,),
                **self._comp,
            )
        self._pca = int(num_pca_comps)
        f.create_dataset("gt/t", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(4096,), **self._comp)
        for name, (dtype, trail) in GT_FIELDS.items():
            shape = trail(self._pca)
            f.create_dataset(
                f"gt/{name}",
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(1024, *shape),
                **self._comp,
            )
        for name, dtype in (("action", np.int16), ("sequence", np.int32)):
            f.create_dataset(
                f"gt/{name}", shape=(0,), maxshape=(None,), dtype=dtype, chunks=(4096,), **self._comp
            )
        self._event_offsets = [0]
        self._gt_offsets = [0]
        self._seq_meta: dict[str, list[Any]] = {
            "action": [],
            "subject": [],
            "t_start_us": [],
            "duration_us": [],
            "seed": [],
        }
        self._cursor_us = 0
        self._seq_open = False
        self._seq_start = 0
        self._last_event_t = -1
        self._last_gt_t = -1
        self._label_counts = np.zeros(_NUM_LABELS, dtype=np.int64)
        self._sensor: list[dict[str, Any]] = []

    # -- appending ---------------------------------------------------------------------------------------
    @staticmethod
    def _append(ds: h5py.Dataset, values: np.ndarray) -> None:
        n = values.shape[0]
        if n == 0:
            return
        start = ds.shape[0]
        ds.resize(start + n, axis=0)
        ds[start : start + n] = values

    def begin_sequence(
        self, *, action: int, subject: int, duration_us: int, seed: int, sensor: dict[str, Any] | None = None
    ) -> int:
        """Open a sequence; returns its start time (µs) on the shard's time axis.

        ``sensor``: the sequence's simulator parameters (name → number/bool/None), written to
        ``sequences/sensor/<name>`` (float64 per sequence; None → NaN, bools → 0/1) and to the record.
        """
        if self._seq_open:
            raise RuntimeError("begin_sequence called twice without end_sequence")
        self._seq_open = True
        self._seq_start = self._cursor_us
        self._seq_meta["action"].append(int(action))
        self._seq_meta["subject"].append(int(subject))
        self._seq_meta["t_start_us"].append(self._seq_start)
        self._seq_meta["duration_us"].append(int(duration_us))
        self._seq_meta["seed"].append(int(seed))
        self._sensor.append(dict(sensor or {}))
        return self._seq_start

    def add_events(self, events: np.ndarray) -> None:
        """Append sequence-local events (x, y, t, p, label; t sorted, µs from sequence start)."""
        if not self._seq_open:
            raise RuntimeError("add_events outside a sequence")
        if events.size == 0:
            return
        t = events["t"].astype(np.int64) + self._seq_start
        if t[0] < self._last_event_t or np.any(np.diff(t) < 0):
            raise ValueError("events must be appended in non-decreasing time order")
        self._last_event_t = int(t[-1])
        f = self._file
        self._append(f["events/x"], events["x"].astype(np.uint16))
        self._append(f["events/y"], events["y"].astype(np.uint16))
        self._append(f["events/t"], t)
        self._append(f["events/p"], events["p"].astype(np.int8))
        label = events["label"].astype(np.uint8)
        self._append(f["events/label"], label)
        self._label_counts += np.bincount(label, minlength=_NUM_LABELS)[:_NUM_LABELS]

    def add_gt(self, t_us: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """Append sequence-local GT samples ``t_us (T,)`` with arrays named as in :data:`GT_FIELDS`."""
        if not self._seq_open:
            raise RuntimeError("add_gt outside a sequence")
        t = np.asarray(t_us, dtype=np.int64) + self._seq_start
        if t.size == 0:
            return
        if t[0] <= self._last_gt_t or np.any(np.diff(t) <= 0):
            raise ValueError("gt/t must be strictly increasing")
        self._last_gt_t = int(t[-1])
        f = self._file
        self._append(f["gt/t"], t)
        for name, (dtype, trail) in GT_FIELDS.items():
            arr = np.asarray(fields[name], dtype=dtype)
            if arr.shape != (t.size, *trail(self._pca)):
                raise ValueError(
                    f"gt field {name!r}: expected shape {(t.size, *trail(self._pca))}, got {arr.shape}"
                )
            self._append(f[f"gt/{name}"], arr)
        seq = len(self._seq_meta["action"]) - 1
        self._append(f["gt/action"], np.full(t.size, self._seq_meta["action"][-1], dtype=np.int16))
        self._append(f["gt/sequence"], np.full(t.size, seq, dtype=np.int32))

    def end_sequence(self) -> None:
        """Close the current sequence and advance the time cursor past it (+ gap)."""
        if not self._seq_open:
            raise RuntimeError("end_sequence without begin_sequence")
        self._seq_open = False
        f = self._file
        self._event_offsets.append(int(f["events/t"].shape[0]))
        self._gt_offsets.append(int(f["gt/t"].shape[0]))
        end = max(self._seq_start + self._seq_meta["duration_us"][-1], self._last_event_t, self._last_gt_t)
        self._cursor_us = end + self.gap_us

    # -- finishing ---------------------------------------------------------------------------------------
    def finish(self, record_extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write the sequence tables, close, checksum, write the sidecar record, rename into place."""
        if self._seq_open:
            raise RuntimeError("finish called inside an open sequence")
        f = self._file
        f.create_dataset("sequences/event_offset", data=np.asarray(self._event_offsets, dtype=np.int64))
        f.create_dataset("sequences/gt_offset", data=np.asarray(self._gt_offsets, dtype=np.int64))
        f.create_dataset("sequences/action", data=np.asarray(self._seq_meta["action"], dtype=np.int16))
        f.create_dataset("sequences/subject", data=np.asarray(self._seq_meta["subject"], dtype=np.int32))
        f.create_dataset(
            "sequences/t_start_us", data=np.asarray(self._seq_meta["t_start_us"], dtype=np.int64)
        )
        f.create_dataset(
            "sequences/duration_us", data=np.asarray(self._seq_meta["duration_us"], dtype=np.int64)
        )
        f.create_dataset("sequences/seed", data=np.asarray(self._seq_meta["seed"], dtype=np.uint64))
        for key in sorted({k for params in self._sensor for k in params}):
            values = [params.get(key) for params in self._sensor]
            column = np.asarray([np.nan if v is None else float(v) for v in values], dtype=np.float64)
            f.create_dataset(f"sequences/sensor/{key}", data=column)
        num_events = int(f["events/t"].shape[0])
        num_gt = int(f["gt/t"].shape[0])
        split = str(f.attrs["split"])
        f.close()
        with open(self.tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        record = {
            "file": self.final_path.name,
            "split": split,
            "num_events": num_events,
            "num_gt": num_gt,
            "duration_us": int(sum(self._seq_meta["duration_us"])),
            "num_sequences": len(self._seq_meta["action"]),
            "num_events_by_label": [int(c) for c in self._label_counts],
            "sensor": self._sensor,
            "sha256": file_sha256(self.tmp_path),
        }
        if record_extra:
            record.update(record_extra)
        write_shard_record(self.final_path, record)
        os.replace(self.tmp_path, self.final_path)
        return record

    def abort(self) -> None:
        """Close and delete the temporary file (used on errors)."""
        try:
            self._file.close()
        finally:
            if self.tmp_path.exists():
                self.tmp_path.unlink()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is not None:
            self.abort()
