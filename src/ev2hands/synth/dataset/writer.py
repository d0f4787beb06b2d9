"""HDF5 shard writer in exactly the layout of docs/architecture.md ("Synthetic dataset layout").

A shard holds several sequences one after another on one time axis (``t`` non-decreasing for events and
strictly increasing for GT, ``gap_us`` between sequences). It is written under a unique temporary name
``.<name>.<pid>-<rand>.tmp`` and only renamed to ``<name>`` by :meth:`ShardWriter.finish` after it was
re-opened and checked, and its sha256 (computed from the very file that is renamed, checked by inode after
the rename), content summary and sidecar record exist, so a killed job never leaves a file that looks
finished and two jobs never write one temporary file.

Write errors (a full disk, a file-size limit) do not reach HDF5: the file is written through
:class:`_GuardedFile`, which records the first ``OSError`` and drops later writes so the library can still
close cleanly (HDF5 itself crashes with a segfault at exit after a failed write). The writer raises that
error as an ``OSError`` naming the shard, deletes its temporary file and leaves the directory resumable.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ev2hands.synth.dataset.integrity import content_summary
from ev2hands.synth.dataset.manifest import (
    FORMAT_VERSION,
    tmp_shard_path,
    write_shard_record,
)

__all__ = ["EVENT_DTYPES", "GT_FIELDS", "ShardWriter"]


class _GuardedFile(io.RawIOBase):
    """Binary file for h5py's ``fileobj`` driver that keeps the first write error in ``error`` and then
    accepts (drops) further writes, so HDF5 never sees a failed write. Bytes written are identical to
    h5py's own file driver."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self._fh = open(path, "w+b", buffering=0)  # unbuffered: every error surfaces in write()
        self.error: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, pos: int, whence: int = 0) -> int:
        return self._fh.seek(pos, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def readinto(self, buffer: Any) -> int:
        return self._fh.readinto(buffer)

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        if self.error is None:
            try:
                done = 0
                while done < len(view):  # raw writes may be partial
                    written = self._fh.write(view[done:])
                    if not written:
                        raise OSError(errno.ENOSPC, "no bytes written")
                    done += written
            except OSError as exc:
                self.error = exc
        return len(view)

    def truncate(self, size: int | None = None) -> int:
        if self.error is None:
            try:
                return self._fh.truncate(size)
            except OSError as exc:
                self.error = exc
        return self.tell() if size is None else size

    def flush(self) -> None:
        if self.error is None and not self._fh.closed:
            try:
                self._fh.flush()
            except OSError as exc:
                self.error = exc

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            try:
                if self.error is None:
                    os.fsync(self._fh.fileno())
            except OSError as exc:
                self.error = exc
            finally:
                self._fh.close()
        super().close()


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
        self.tmp_path = tmp_shard_path(self.final_path, unique=True)
        self.gap_us = int(gap_us)
        self._comp: dict[str, Any] = {"compression": compression}
        if compression == "gzip":
            self._comp["compression_opts"] = 4
        try:
            self._io = _GuardedFile(self.tmp_path)
        except OSError as exc:
            raise OSError(
                exc.errno, f"{self.final_path}: cannot create the shard file ({exc.strerror})"
            ) from exc
        self._file = h5py.File(self._io, "w", track_order=True)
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
        self._pending: dict[str, list[np.ndarray]] = {}
        self._rows: dict[str, int] = {}
        self._queued: dict[str, int] = {}
        self._datasets = {
            name: f[name] for group in ("events", "gt") for name in (f"{group}/{k}" for k in f[group])
        }

    # -- appending ---------------------------------------------------------------------------------------
    def _append(self, ds: h5py.Dataset, values: np.ndarray) -> None:
        """Queue rows for ``ds``; whole chunks are written as soon as they are complete (each compressed
        chunk is written once: appending short pieces to HDF5 would re-compress the last chunk each time)."""
        n = values.shape[0]
        if n == 0:
            return
        name = ds.name
        self._pending.setdefault(name, []).append(np.array(values, copy=True))
        self._queued[name] = self._queued.get(name, 0) + n
        self._rows[name] = self._rows.get(name, 0) + n
        if self._queued[name] >= ds.chunks[0]:
            self._flush(ds, whole_chunks=True)

    def _flush(self, ds: h5py.Dataset, whole_chunks: bool = False) -> None:
        """Write the queued rows of ``ds`` (only whole chunks of them if ``whole_chunks``)."""
        pending = self._pending.get(ds.name)
        if not pending:
            return
        data = np.concatenate(pending) if len(pending) > 1 else pending[0]
        count = len(data) - len(data) % ds.chunks[0] if whole_chunks else len(data)
        if count:
            start = ds.shape[0]
            ds.resize(start + count, axis=0)
            ds[start : start + count] = data[:count]
        self._pending[ds.name] = [data[count:]] if count < len(data) else []
        self._queued[ds.name] = len(data) - count

    def _num_rows(self, name: str) -> int:
        """Rows appended to dataset ``name`` so far (written or queued)."""
        return self._rows.get(name, 0)

    def _check_io(self) -> None:
        """Raise the first write error (full disk, size limit) as an ``OSError`` naming the shard."""
        error = self._io.error
        if error is not None:
            self.abort()
            raise OSError(
                error.errno,
                f"{self.final_path}: cannot write the shard ({error.strerror or error}; disk full or "
                "file-size limit?); its temporary file was removed and the output directory stays "
                "resumable: free space and rerun the same command",
            ) from error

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
        f = self._datasets
        self._append(f["events/x"], events["x"].astype(np.uint16))
        self._append(f["events/y"], events["y"].astype(np.uint16))
        self._append(f["events/t"], t)
        self._append(f["events/p"], events["p"].astype(np.int8))
        label = events["label"].astype(np.uint8)
        self._append(f["events/label"], label)
        self._label_counts += np.bincount(label, minlength=_NUM_LABELS)[:_NUM_LABELS]
        self._check_io()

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
        f = self._datasets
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

    def end_sequence(self, duration_us: int | None = None) -> None:
        """Close the current sequence and advance the time cursor past it (+ gap). ``duration_us``: its
        length if it stopped before the length given to :meth:`begin_sequence` (not longer)."""
        if not self._seq_open:
            raise RuntimeError("end_sequence without begin_sequence")
        if duration_us is not None:
            if not 0 < int(duration_us) <= self._seq_meta["duration_us"][-1]:
                raise ValueError(
                    f"end_sequence: duration_us must lie in (0, {self._seq_meta['duration_us'][-1]}], "
                    f"got {duration_us}"
                )
            self._seq_meta["duration_us"][-1] = int(duration_us)
        self._seq_open = False
        self._event_offsets.append(self._num_rows("/events/t"))
        self._gt_offsets.append(self._num_rows("/gt/t"))
        end = max(self._seq_start + self._seq_meta["duration_us"][-1], self._last_event_t, self._last_gt_t)
        self._cursor_us = end + self.gap_us

    # -- finishing ---------------------------------------------------------------------------------------
    def finish(self, record_extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write the sequence tables, close, checksum, write the sidecar record, rename into place."""
        if self._seq_open:
            raise RuntimeError("finish called inside an open sequence")
        f = self._file
        for group in ("events", "gt"):
            for ds in f[group].values():
                self._flush(ds)
        self._check_io()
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
        self._io.close()
        self._check_io()
        summary = self._open_check(num_events, num_gt)
        with open(self.tmp_path, "rb") as fh:  # checksum of the very file that is renamed (same inode)
            stat = os.fstat(fh.fileno())
            sha256 = _sha256_of(fh)
        record = {
            "file": self.final_path.name,
            "split": split,
            "num_events": num_events,
            "num_gt": num_gt,
            "duration_us": int(sum(self._seq_meta["duration_us"])),
            "num_sequences": len(self._seq_meta["action"]),
            "num_events_by_label": [int(c) for c in self._label_counts],
            "sensor": self._sensor,
            "sha256": sha256,
            "size_bytes": int(stat.st_size),
            "summary": summary,
        }
        if record_extra:
            record.update(record_extra)
        write_shard_record(self.final_path, record)
        os.replace(self.tmp_path, self.final_path)
        moved = os.stat(self.final_path)
        if (moved.st_ino, moved.st_dev, moved.st_size) != (stat.st_ino, stat.st_dev, stat.st_size):
            raise RuntimeError(
                f"{self.final_path}: the file renamed into place is not the one that was checksummed "
                "(another process wrote the same shard?); delete it and rerun"
            )
        return record

    def _open_check(self, num_events: int, num_gt: int) -> dict[str, Any]:
        """Re-open the closed temporary file, check its counts and return its content summary."""
        try:
            with h5py.File(self.tmp_path, "r") as f:
                if len(f["events/t"]) != num_events or len(f["gt/t"]) != num_gt:
                    raise OSError(f"counts {len(f['events/t'])}/{len(f['gt/t'])} != {num_events}/{num_gt}")
                return content_summary(f)
        except (OSError, KeyError, RuntimeError) as exc:
            raise OSError(
                f"{self.final_path}: the written shard cannot be read back ({exc}); not recorded, rerun"
            ) from exc

    def abort(self) -> None:
        """Close and delete the temporary file (used on errors)."""
        try:
            with contextlib.suppress(OSError, RuntimeError, ValueError):
                self._file.close()
            self._io.close()
        finally:
            with contextlib.suppress(FileNotFoundError):
                self.tmp_path.unlink()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is not None:
            self.abort()


def _sha256_of(fh: Any, block_size: int = 1 << 22) -> str:
    import hashlib

    digest = hashlib.sha256()
    for block in iter(lambda: fh.read(block_size), b""):
        digest.update(block)
    return digest.hexdigest()
