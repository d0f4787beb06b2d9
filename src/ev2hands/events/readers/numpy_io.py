"""``.npy`` / ``.npz`` event files: structured arrays, plain (N, k) / (k, N) arrays, or one array per field.

Accepted layouts:

* a structured array with fields ``x``, ``y``, a time field (``t``, ``ts``, ``timestamp``, ``timestamps``,
  ``time``), a polarity field (``p``, ``polarity``, ``pol``, ``on``) and optionally ``label``;
* a plain numeric array of shape (N, k) or (k, N) whose columns are named by ``columns=`` — a string of
  ``x``, ``y``, ``t``, ``p``, ``l`` (label) and ``_`` (ignored column). Default ``"xytp"`` for k = 4; any
  other k needs ``columns=``. A (k, k) array is read as k events of k columns;
* (``.npz``) one 1-D array per field, e.g. ``x``, ``y``, ``t``, ``p`` and optional ``label``, ``width``,
  ``height`` (the layout :func:`write_npz` writes), or a single structured/plain array under ``key=``
  (default: the only array in the file).

Sensor size: ``width=``/``height=``, else ``width``/``height`` entries of an ``.npz``, else ``max + 1`` of
the coordinates with a warning. Lazy reading memory-maps ``.npy`` files; ``.npz`` members are loaded whole.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands._atomic import atomic_write

from ..stream import EventStream
from ._common import convert_polarity, convert_time, finalize_events, infer_size

__all__ = ["iter_numpy_blocks", "read_numpy", "write_npy", "write_npz"]

FIELD_ALIASES = {
    "x": ("x",),
    "y": ("y",),
    "t": ("t", "ts", "timestamp", "timestamps", "time"),
    "p": ("p", "polarity", "pol", "on"),
    "label": ("label", "labels"),
}
COLUMN_LETTERS = {"x": "x", "y": "y", "t": "t", "p": "p", "l": "label"}


def _pick(names: list[str] | tuple[str, ...], field: str) -> str | None:
    lower = {n.lower(): n for n in names}
    for alias in FIELD_ALIASES[field]:
        if alias in lower:
            return lower[alias]
    return None


def columns_from_structured(arr: np.ndarray | dict, names: list[str], source: str) -> dict[str, np.ndarray]:
    """Map aliased field names of a structured array (or dict of arrays) to ``x, y, t, p[, label]``."""
    out: dict[str, np.ndarray] = {}
    for field in ("x", "y", "t", "p", "label"):
        name = _pick(names, field)
        if name is None:
            if field == "label":
                continue
            raise ValueError(
                f"{source}: missing field '{field}' (accepted names: {', '.join(FIELD_ALIASES[field])}); "
                f"found fields {names}"
            )
        out[field] = np.asarray(arr[name]).reshape(-1) if isinstance(arr, dict) else arr[name]
    return out


def columns_from_plain(arr: np.ndarray, columns: str | None, source: str) -> dict[str, np.ndarray]:
    """Split a plain 2-D array into named columns following the ``columns`` letters."""
    if arr.ndim != 2:
        raise ValueError(f"{source}: a plain event array must be 2-D (N, k) or (k, N), got shape {arr.shape}")
    if columns is None:
        if 4 not in arr.shape:
            raise ValueError(
                f"{source}: array of shape {arr.shape} needs columns= "
                "(letters x, y, t, p, l, _ in column order)"
            )
        columns = "xytp"
    columns = columns.lower()
    bad = sorted(set(columns) - set("xytpl_"))
    if bad or any(columns.count(c) > 1 for c in "xytpl"):
        raise ValueError(
            f"{source}: columns={columns!r} must use each of x, y, t, p (and optional l, _) once"
        )
    missing = [c for c in "xytp" if c not in columns]
    if missing:
        raise ValueError(f"{source}: columns={columns!r} lacks column(s) {missing}")
    k = len(columns)
    if arr.shape[1] == k:
        rows = arr
    elif arr.shape[0] == k:
        rows = arr.T
    else:
        raise ValueError(
            f"{source}: array of shape {arr.shape} does not have {k} columns for columns={columns!r}"
        )
    return {COLUMN_LETTERS[c]: rows[:, i] for i, c in enumerate(columns) if c != "_"}


def columns_to_stream(
    cols: dict[str, np.ndarray],
    width: int,
    height: int,
    *,
    source: str,
    polarity_coding: str,
    time_unit: str,
    y_origin: str,
    out_of_bounds: str,
    sort: bool,
) -> EventStream:
    return finalize_events(
        np.asarray(cols["x"]),
        np.asarray(cols["y"]),
        convert_time(np.asarray(cols["t"]), time_unit, source),
        convert_polarity(np.asarray(cols["p"]), polarity_coding, source),
        width,
        height,
        None if "label" not in cols else np.asarray(cols["label"]),
        source=source,
        y_origin=y_origin,
        out_of_bounds=out_of_bounds,
        sort=sort,
    )


def _scalar(value: np.ndarray) -> int:
    return int(np.asarray(value).reshape(-1)[0])


def _declared_bytes(fh: Any, source: str) -> int:
    """Bytes of array data an ``.npy`` header at the current position declares (object dtypes refused)."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    except (ValueError, OSError, EOFError, SyntaxError) as err:
        raise ValueError(f"{source}: not a readable numpy file ({err})") from err
    if dtype.hasobject:
        raise ValueError(
            f"{source}: the array has dtype {dtype} (Python objects, stored as a pickle); event files must "
            "hold numbers only, pickled objects are never loaded"
        )
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


#: Largest ratio of declared array bytes to file bytes accepted for a compressed ``.npz`` (real event data
#: compresses below 10:1; deflate allows ~1032:1, so a 4 MB file could otherwise ask for 4 GB) …
MAX_NPZ_EXPANSION = 100
#: … above this floor of declared bytes (small files are always accepted).
NPZ_EXPANSION_FLOOR_BYTES = 64 << 20


def check_numpy_sizes(path: Path) -> None:
    """Compare every array header's declared size with the bytes the file (or zip member) really holds,
    so a corrupt header gives an error instead of a giant allocation; a compressed ``.npz`` may declare at
    most :data:`MAX_NPZ_EXPANSION` times its file size (or :data:`NPZ_EXPANSION_FLOOR_BYTES`) in all."""
    source = str(path)
    if path.suffix.lower() != ".npz":
        with open(path, "rb") as fh:
            need = _declared_bytes(fh, source)
            have = path.stat().st_size - fh.tell()
        if need > have:
            raise ValueError(
                f"{source}: the file is truncated or corrupt: its header declares {need:,} bytes of array "
                f"data but only {have:,} bytes follow"
            )
        return
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise ValueError(f"{source}: not a readable numpy file ({err})") from err
    total = 0
    with archive:
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            # deflate expands at most ~1032:1; a member claiming more than that is corrupt
            limit = info.compress_size * 1100 + 4096 if info.compress_type else info.compress_size
            where = f"{source} [member {info.filename}]"
            try:
                with archive.open(info) as fh:
                    need = _declared_bytes(fh, where)
                    header = fh.tell()
            except (zipfile.BadZipFile, OSError, EOFError) as err:
                raise ValueError(f"{where}: not a readable numpy member ({err})") from err
            if need + header > min(info.file_size, limit):
                raise ValueError(
                    f"{where}: the file is truncated or corrupt: the member's header declares {need:,} bytes "
                    f"of array data but the member holds {info.file_size - header:,}"
                )
            total += need
    file_bytes = path.stat().st_size
    if total > max(NPZ_EXPANSION_FLOOR_BYTES, MAX_NPZ_EXPANSION * file_bytes):
        raise ValueError(
            f"{source}: the archive's arrays declare {total:,} bytes in a {file_bytes:,}-byte file "
            f"(more than {MAX_NPZ_EXPANSION}:1 compression; event data compresses far less) — refused "
            "before decompressing"
        )


def _load_columns(
    path: Path, columns: str | None, key: str | None, mmap: bool
) -> tuple[dict[str, np.ndarray], int | None, int | None]:
    source = str(path)
    check_numpy_sizes(path)
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                members = {name: npz[name] for name in npz.files}
        else:
            members = {"": np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)}
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"{source}: not a readable numpy file ({err})") from err
    try:
        width = _scalar(members.pop("width")) if "width" in members else None
        height = _scalar(members.pop("height")) if "height" in members else None
        if "sensor_size" in members:
            size = np.asarray(members.pop("sensor_size")).reshape(-1)
            width, height = int(size[0]), int(size[1])
    except (ValueError, TypeError, IndexError, OverflowError) as err:
        raise ValueError(f"{source}: fields 'width'/'height'/'sensor_size' must be integers ({err})") from err
    if key is not None:
        if key not in members:
            raise ValueError(f"{source}: no array named {key!r}; found {sorted(members)}")
        members = {key: members[key]}
    if len(members) == 1:
        arr = next(iter(members.values()))
        if arr.dtype.names:
            return columns_from_structured(arr, list(arr.dtype.names), source), width, height
        return columns_from_plain(arr, columns, source), width, height
    if not members:
        raise ValueError(f"{source}: the file holds no event arrays")
    return columns_from_structured(members, list(members), source), width, height


def read_numpy(
    path: str | os.PathLike[str],
    *,
    columns: str | None = None,
    key: str | None = None,
    polarity_coding: str = "auto",
    time_unit: str = "us",
    y_origin: str = "top",
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
) -> EventStream:
    """Read a whole ``.npy``/``.npz`` file (layouts in the module docstring) into an :class:`EventStream`."""
    path = Path(path)
    cols, file_w, file_h = _load_columns(path, columns, key, mmap=False)
    w, h = infer_size(cols["x"], cols["y"], width or file_w, height or file_h, str(path))
    return columns_to_stream(
        cols, w, h, source=str(path), polarity_coding=polarity_coding, time_unit=time_unit,
        y_origin=y_origin, out_of_bounds=out_of_bounds, sort=sort,
    )  # fmt: skip


def iter_numpy_blocks(
    path: str | os.PathLike[str],
    *,
    block_events: int = 1 << 20,
    columns: str | None = None,
    key: str | None = None,
    polarity_coding: str = "auto",
    time_unit: str = "us",
    y_origin: str = "top",
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
) -> Iterator[EventStream]:
    """Blocks of ``block_events`` events; ``.npy`` files are memory-mapped, so memory is one block."""
    path = Path(path)
    source = str(path)
    cols, file_w, file_h = _load_columns(path, columns, key, mmap=True)
    w, h = infer_size(cols["x"], cols["y"], width or file_w, height or file_h, source)
    n = len(cols["t"])
    if polarity_coding == "auto" and n:
        polarity_coding = "pm1" if np.min(cols["p"]) < 0 else "01"
    for i0 in range(0, n, block_events):
        block = {name: np.array(arr[i0 : i0 + block_events]) for name, arr in cols.items()}
        yield columns_to_stream(
            block, w, h, source=f"{source} [events {i0}..]", polarity_coding=polarity_coding,
            time_unit=time_unit, y_origin=y_origin, out_of_bounds=out_of_bounds, sort=sort,
        )  # fmt: skip


def _structured(stream: EventStream) -> np.ndarray:
    fields = [("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")]
    if stream.label is not None:
        fields.append(("label", "u1"))
    arr = np.empty(len(stream), dtype=fields)
    for name, _ in fields:
        arr[name] = getattr(stream, name)
    return arr


def write_npz(path: str | os.PathLike[str], stream: EventStream, compress: bool = True) -> None:
    """Write ``x, y, t, p[, label], width, height`` arrays to ``path`` atomically."""
    arrays = {"x": stream.x, "y": stream.y, "t": stream.t, "p": stream.p}
    if stream.label is not None:
        arrays["label"] = stream.label
    arrays |= {"width": np.array(stream.width), "height": np.array(stream.height)}
    save = np.savez_compressed if compress else np.savez

    def _write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            save(fh, **arrays)

    atomic_write(path, _write)


def write_npy(path: str | os.PathLike[str], stream: EventStream) -> None:
    """Write a structured array (fields ``x, y, t, p[, label]``) to ``path`` atomically (no sensor size)."""

    def _write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.save(fh, _structured(stream))

    atomic_write(path, _write)
