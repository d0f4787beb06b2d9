"""HDF5 event files (``.h5``, ``.hdf5``).

Accepted layouts, tried in this order (``group=`` forces the group holding the events):

1. **ev2hands synthetic shards** (docs/architecture.md): ``events/x``, ``events/y`` uint16, ``events/t``
   int64 µs, ``events/p`` int8 ±1, ``events/label`` uint8; sensor size in the ``width``/``height``
   attributes of ``camera/K`` (or of the ``camera`` group).
2. **Generic**: 1-D datasets ``x``, ``y``, ``t`` (or ``ts``, ``timestamp``), ``p`` (or ``polarity``) and
   optional ``label``, in an ``events`` group or at the root; ``width``/``height`` attributes on that group
   or on the root (or a ``sensor_size`` attribute ``(width, height)``).
3. **DSEC**: ``events/{x,y,t,p}`` with ``t`` relative to a root ``t_offset`` dataset (µs); ``t_offset`` is
   added. DSEC stores no sensor size: pass ``width=640, height=480`` (otherwise inferred with a warning).
4. **One 2-D dataset** ``events`` (or ``event``), read like a plain numpy array with ``columns=``
   (e.g. the official Ev2Hands-S ``event`` (N, 6) table: ``columns="xytp_l", time_unit="ns"``).

Lazy reading slices the datasets block by block, so memory is one block.

**Self-contained files only.** HDF5 can make a dataset read another file: external links
(``h5py.ExternalLink``), external raw storage (``create_dataset(..., external=[...])``) and virtual
datasets (``h5py.VirtualLayout``) all return the bytes of some other local file as if they were this
file's events. Every HDF5 file the project reads (event files here, synthetic shards in
:mod:`ev2hands.data`) is checked by :func:`check_hdf5_self_contained` on open: any external or soft link,
externally stored or virtual dataset anywhere in the file is refused with :class:`UnsafeHDF5Error`
naming the file and the object, before any data is read.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands._atomic import atomic_write
from ev2hands._hdf5 import MAX_HDF5_LINKS, UnsafeHDF5Error, check_hdf5_self_contained

from ..stream import EventStream
from ._common import infer_size
from .numpy_io import FIELD_ALIASES, columns_from_plain, columns_to_stream

__all__ = [
    "MAX_HDF5_LINKS",
    "UnsafeHDF5Error",
    "check_hdf5_self_contained",
    "iter_hdf5_blocks",
    "read_hdf5",
    "write_hdf5",
]


def _open(path: Path) -> Any:
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as err:
        raise ValueError(f"{path}: not a readable HDF5 file ({err})") from err
    try:
        check_hdf5_self_contained(fh, path)
    except BaseException:
        fh.close()
        raise
    return fh


def _size_from_attrs(*objects: Any) -> tuple[int | None, int | None]:
    for obj in objects:
        if obj is None:
            continue
        attrs = obj.attrs
        if "width" in attrs and "height" in attrs:
            return int(attrs["width"]), int(attrs["height"])
        if "sensor_size" in attrs:
            size = np.asarray(attrs["sensor_size"]).reshape(-1)
            return int(size[0]), int(size[1])
    return None, None


class _Layout:
    """Where the columns of one file are: ``datasets`` maps x, y, t, p[, label] to 1-D datasets, or
    ``table`` is a 2-D dataset split by ``columns``."""

    def __init__(self, fh: Any, group: str | None, columns: str | None, source: str) -> None:
        import h5py

        self.source = source
        self.columns = columns
        self.table: Any = None
        self.datasets: dict[str, Any] = {}
        candidates = [group] if group is not None else ["events", "/"]
        for name in candidates:
            if name not in fh:
                if group is not None:
                    raise ValueError(f"{source}: no group {group!r}; top-level entries {sorted(fh.keys())}")
                continue
            node = fh[name]
            if isinstance(node, h5py.Dataset):
                continue
            found = self._find(node)
            if found is not None:
                self.datasets, self.group = found, node
                break
        if not self.datasets:
            for name in ("events", "event"):
                if name in fh and isinstance(fh[name], h5py.Dataset) and fh[name].ndim == 2:
                    self.table, self.group = fh[name], fh
                    break
        if not self.datasets and self.table is None:
            raise ValueError(
                f"{source}: no event datasets found; expected 1-D datasets x, y, t, p in an 'events' "
                "group or "
                f"at the root (or a 2-D 'events' table), top-level entries: {sorted(fh.keys())}"
            )
        lengths = {k: len(v) for k, v in self.datasets.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{source}: event datasets differ in length: {lengths}")
        camera = fh.get("camera")
        camera_k = camera.get("K") if camera is not None and isinstance(camera, h5py.Group) else None
        self.width, self.height = _size_from_attrs(camera_k, camera, self.group, fh)
        self.t_offset = int(np.asarray(fh["t_offset"]).reshape(-1)[0]) if "t_offset" in fh else 0

    @staticmethod
    def _find(node: Any) -> dict[str, Any] | None:
        names = list(node.keys())
        lower = {n.lower(): n for n in names}
        out: dict[str, Any] = {}
        for field in ("x", "y", "t", "p", "label"):
            name = next((lower[a] for a in FIELD_ALIASES[field] if a in lower), None)
            if name is None:
                if field == "label":
                    continue
                return None
            out[field] = node[name]
        return out

    def __len__(self) -> int:
        if self.table is not None:
            k = len(self.columns) if self.columns else 4
            return self.table.shape[0] if self.table.shape[1] == k else self.table.shape[1]
        return len(self.datasets["t"])

    def read(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        try:
            return self._read(i0, i1)
        except (OSError, RuntimeError, KeyError) as err:  # h5py: corrupt chunk, bad filter, ...
            raise ValueError(
                f"{self.source}: cannot read events {i0}..{min(i1, len(self))} "
                f"({type(err).__name__}: {err}); "
                "the file is corrupt or truncated"
            ) from err

    def _read(self, i0: int, i1: int) -> dict[str, np.ndarray]:
        if self.table is not None:
            k = len(self.columns) if self.columns else 4
            rows = self.table[i0:i1] if self.table.shape[1] == k else self.table[:, i0:i1]
            cols = columns_from_plain(np.asarray(rows), self.columns, self.source)
        else:
            cols = {name: ds[i0:i1] for name, ds in self.datasets.items()}
        if self.t_offset:
            cols["t"] = cols["t"].astype(np.int64) + self.t_offset
        return cols

    def max_xy(self, block: int) -> tuple[np.ndarray, np.ndarray]:
        xmax = ymax = 0
        for i0 in range(0, len(self), block):
            cols = self.read(i0, i0 + block)
            xmax, ymax = max(xmax, int(np.max(cols["x"]))), max(ymax, int(np.max(cols["y"])))
        return np.array([xmax]), np.array([ymax])


def iter_hdf5_blocks(
    path: str | os.PathLike[str],
    *,
    block_events: int = 1 << 20,
    group: str | None = None,
    columns: str | None = None,
    polarity_coding: str = "auto",
    time_unit: str = "us",
    y_origin: str = "top",
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
) -> Iterator[EventStream]:
    """Blocks of ``block_events`` events read by slicing the datasets (memory: one block)."""
    path = Path(path)
    source = str(path)
    with _open(path) as fh:
        try:
            layout = _Layout(fh, group, columns, source)
        except (OSError, RuntimeError, KeyError, TypeError) as err:
            raise ValueError(f"{source}: corrupt HDF5 structure ({type(err).__name__}: {err})") from err
        n = len(layout)
        w, h = width or layout.width, height or layout.height
        if w is None or h is None:
            if n == 0:
                raise ValueError(
                    f"{source}: the file has no events and no width/height attributes; pass them"
                )
            w, h = infer_size(*layout.max_xy(block_events), w, h, source)
        if polarity_coding == "auto" and n:
            first = layout.read(0, min(n, block_events))["p"]
            polarity_coding = "pm1" if np.min(first) < 0 else "01"
        if n == 0:
            yield EventStream.empty(w, h, with_label="label" in layout.datasets)
        for i0 in range(0, n, block_events):
            yield columns_to_stream(
                layout.read(i0, i0 + block_events), w, h, source=f"{source} [events {i0}..]",
                polarity_coding=polarity_coding, time_unit=time_unit, y_origin=y_origin,
                out_of_bounds=out_of_bounds, sort=sort,
            )  # fmt: skip


def read_hdf5(path: str | os.PathLike[str], **options: Any) -> EventStream:
    """Read a whole HDF5 event file (layouts in the module docstring); options as :func:`iter_hdf5_blocks`."""
    blocks = list(iter_hdf5_blocks(path, block_events=1 << 62, **options))
    if len(blocks) == 1:
        return blocks[0]
    return EventStream.concatenate(blocks)


def write_hdf5(path: str | os.PathLike[str], stream: EventStream, compression: str | None = "gzip") -> None:
    """Write ``events/{x,y,t,p[,label]}`` with ``width``/``height`` attributes on ``events``, atomically."""
    import h5py

    def _write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as fh:
            group = fh.create_group("events")
            group.attrs["width"] = stream.width
            group.attrs["height"] = stream.height
            fields = ("x", "y", "t", "p") + (("label",) if stream.label is not None else ())
            for name in fields:
                data = getattr(stream, name)
                chunks = (min(len(data), 1 << 16),) if len(data) else None
                group.create_dataset(
                    name, data=data, chunks=chunks, compression=compression if chunks else None
                )

    atomic_write(path, _write)
