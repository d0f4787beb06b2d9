"""Event file readers: one entry point, :func:`read_events`, and lazy :func:`iter_event_chunks`.

Formats (chosen from the extension unless ``format=`` is given):

=============  ====================  =====================================  ===========================
format         extensions            module                                 lazy (memory per chunk)
=============  ====================  =====================================  ===========================
``aedat4``     ``.aedat4``           :mod:`.aedat4` (dv-processing)          yes (per stored packet)
``evt3``       ``.raw``              :mod:`.evt3` (Prophesee EVT 3.0)        yes (per block of words)
``npy``        ``.npy``              :mod:`.numpy_io`                        yes (memory-mapped)
``npz``        ``.npz``              :mod:`.numpy_io`                        no (members load whole)
``hdf5``       ``.h5``, ``.hdf5``    :mod:`.hdf5_io`                         yes (dataset slices)
``text``       ``.txt``, ``.csv``    :mod:`.text`                            no
``ev2hands_r``  ``.pkl``, ``.pickle``  :mod:`.ev2hands_r`                      no
=============  ====================  =====================================  ===========================

Common options (every format): ``out_of_bounds="drop"|"raise"`` (events outside the sensor are dropped
with an :class:`EventReaderWarning` giving the count, or raise), ``sort=True`` (backward timestamps are
stably sorted with a warning; ``sort=False`` raises instead), ``width=``/``height=``,
``relative_time=False`` (``True`` subtracts the first event's timestamp) and ``flip_y=False``.
Everything else is a format option (see each module); an option the format does not take raises
``ValueError``.

**Pixel origin.** An :class:`EventStream` has its origin at the **top-left** pixel (``y = 0`` is the top
row, as in images and OpenCV). Files with a bottom-left origin (jAER exports such as the EDAT24 DAVIS240C
``.npy``: ``row = 179 - y``) are read with ``flip_y=True``, which maps ``y → height - 1 - y`` after the
format's own reading (for npy/npz/HDF5/text, ``y_origin="bottom"`` does the same; do not combine them).
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..stream import EventStream
from ._common import EventReaderWarning, rechunk

__all__ = [
    "FORMATS",
    "EventReaderWarning",
    "detect_format",
    "iter_event_chunks",
    "read_ev2hands_r",
    "read_events",
    "write_events",
]


@dataclass(frozen=True)
class _Format:
    name: str
    extensions: tuple[str, ...]
    read: Callable[..., EventStream]
    blocks: Callable[..., Iterator[EventStream]] | None  # lazy block reader, None = load whole
    options: Callable[..., Any]  # function whose keyword-only parameters are the accepted options


def _aedat4() -> tuple[Callable, Callable]:
    from . import aedat4

    return aedat4.read_aedat4, aedat4.iter_aedat4_blocks


def _evt3() -> tuple[Callable, Callable]:
    from . import evt3

    return evt3.read_evt3, evt3.iter_evt3_blocks


def _numpy() -> tuple[Callable, Callable]:
    from . import numpy_io

    return numpy_io.read_numpy, numpy_io.iter_numpy_blocks


def _hdf5() -> tuple[Callable, Callable]:
    from . import hdf5_io

    return hdf5_io.read_hdf5, hdf5_io.iter_hdf5_blocks


def _text() -> tuple[Callable, None]:
    from . import text

    return text.read_text, None


def _pickle() -> tuple[Callable, None]:
    from . import ev2hands_r

    return ev2hands_r.read_ev2hands_r_events, None


_LOADERS: dict[str, tuple[tuple[str, ...], Callable[[], tuple[Callable, Callable | None]], str]] = {
    # name: (extensions, loader, function whose signature lists the options)
    "aedat4": ((".aedat4",), _aedat4, "blocks"),
    "evt3": ((".raw",), _evt3, "read"),
    "npy": ((".npy",), _numpy, "read"),
    "npz": ((".npz",), _numpy, "read"),
    "hdf5": ((".h5", ".hdf5"), _hdf5, "blocks"),
    "text": ((".txt", ".csv"), _text, "read"),
    "ev2hands_r": ((".pkl", ".pickle"), _pickle, "read"),
}
FORMATS = {name: exts for name, (exts, _, _) in _LOADERS.items()}
_BLOCK_ONLY = {"block_events", "block_words", "_triggers", "return_triggers"}


def _get(name: str) -> _Format:
    exts, loader, opt_from = _LOADERS[name]
    read, blocks = loader()
    return _Format(name, exts, read, blocks, blocks if opt_from == "blocks" else read)


def detect_format(path: str | os.PathLike[str], format: str | None = None) -> str:
    """Format name for ``path`` (``format`` if given, else from the extension)."""
    if format is not None:
        if format not in _LOADERS:
            raise ValueError(f"{path}: unknown format {format!r}; known formats: {sorted(_LOADERS)}")
        return format
    suffix = Path(path).suffix.lower()
    for name, (exts, _, _) in _LOADERS.items():
        if suffix in exts:
            return name
    known = ", ".join(e for exts, _, _ in _LOADERS.values() for e in exts)
    raise ValueError(f"{path}: unknown event file extension {suffix!r} (known: {known}); pass format=")


def _keyword_options(func: Callable[..., Any]) -> set[str]:
    params = inspect.signature(func).parameters
    return {
        n for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY and not n.startswith("_")
    }


def _check_options(fmt: _Format, options: dict[str, Any], path: str, lazy: bool) -> None:
    accepted = _keyword_options(fmt.options) - _BLOCK_ONLY
    if lazy and fmt.blocks is not None and fmt.name != "npz":
        accepted |= _keyword_options(fmt.blocks) & {"block_events", "block_words"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise ValueError(
            f"{path}: format {fmt.name!r} does not accept option(s) {unknown}; accepted: {sorted(accepted)}"
        )


def _prepare(
    path: str | os.PathLike[str], format: str | None, options: dict[str, Any], lazy: bool = False
) -> tuple[_Format, Path]:
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected an event file (one recording)")
    name = detect_format(path, format)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such event file")
    if name != "text" and path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file (0 bytes), expected a {name} event file")
    fmt = _get(name)
    _check_options(fmt, options, str(path), lazy)
    return fmt, path


def _shift(stream: EventStream, t0: int) -> EventStream:
    return EventStream(stream.x, stream.y, stream.t - t0, stream.p, stream.width, stream.height, stream.label)


def _flip_y(stream: EventStream) -> EventStream:
    """Bottom-left origin → top-left: ``y → height - 1 - y`` (order, times and labels unchanged)."""
    y = (stream.height - 1 - stream.y.astype(np.int64)).astype(np.uint16)
    return EventStream(stream.x, y, stream.t, stream.p, stream.width, stream.height, stream.label)


def _check_flag(value: Any, name: str, path: Path) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{path}: {name} must be true or false, got {value!r}")
    return bool(value)


def read_events(
    path: str | os.PathLike[str],
    format: str | None = None,
    *,
    relative_time: bool = False,
    flip_y: bool = False,
    **format_options: Any,
) -> EventStream:
    """Read a whole event file into an :class:`EventStream` (x, y uint16; t int64 µs; p int8 ±1).

    ``format`` defaults to the one implied by the extension (see the module docstring); ``relative_time``
    subtracts the first event's timestamp; ``flip_y`` reads a bottom-left-origin file (``y → height - 1 -
    y``, module docstring); ``format_options`` go to the format's reader.
    """
    fmt, path = _prepare(path, format, format_options)
    stream = fmt.read(path, **format_options)
    if relative_time and len(stream):
        stream = _shift(stream, int(stream.t[0]))
    return _flip_y(stream) if _check_flag(flip_y, "flip_y", path) else stream


def iter_event_chunks(
    path: str | os.PathLike[str],
    format: str | None = None,
    *,
    chunk_events: int | None = None,
    chunk_us: int | None = None,
    relative_time: bool = False,
    flip_y: bool = False,
    **format_options: Any,
) -> Iterator[EventStream]:
    """Yield the file's events lazily in temporal order, ``chunk_events`` events (the last chunk may be
    shorter) or ``chunk_us`` µs per chunk (``[t0 + k·chunk_us, t0 + (k+1)·chunk_us)``, ``t0`` = first event;
    empty time chunks are skipped). Memory is bounded by a chunk plus one read block for AEDAT4, EVT3, HDF5
    and ``.npy``; ``.npz``, text and pickles are loaded whole first. Concatenating the chunks gives
    :func:`read_events`' result for time-sorted files; a file whose timestamps step back across read blocks
    raises ``ValueError`` (read it whole with :func:`read_events` to sort it). ``flip_y`` as in
    :func:`read_events`."""
    fmt, path = _prepare(path, format, format_options, lazy=True)
    flip = _check_flag(flip_y, "flip_y", path)
    if chunk_events is None and chunk_us is None:
        chunk_events = 1 << 20
    if fmt.blocks is not None and fmt.name != "npz":
        blocks = fmt.blocks(path, **format_options)
    else:
        blocks = iter([fmt.read(path, **format_options)])
    t0: int | None = None
    for chunk in rechunk(blocks, chunk_events, chunk_us, str(path)):
        if relative_time:
            t0 = int(chunk.t[0]) if t0 is None else t0
            chunk = _shift(chunk, t0)
        yield _flip_y(chunk) if flip else chunk


def write_events(path: str | os.PathLike[str], stream: EventStream, format: str | None = None) -> None:
    """Write ``stream`` atomically as ``.npz``, ``.npy`` (no sensor size), ``.h5``/``.hdf5`` or
    ``.txt``/``.csv`` (``width height`` line, ``t x y p`` columns, µs); readable by :func:`read_events`."""
    name = detect_format(path, format)
    if name == "npz":
        from .numpy_io import write_npz

        write_npz(path, stream)
    elif name == "npy":
        from .numpy_io import write_npy

        write_npy(path, stream)
    elif name == "hdf5":
        from .hdf5_io import write_hdf5

        write_hdf5(path, stream)
    elif name == "text":
        from .text import write_text

        write_text(path, stream)
    else:
        raise ValueError(f"{path}: writing format {name!r} is not supported (use .npz, .npy, .h5 or .txt)")


def read_ev2hands_r(path: str | os.PathLike[str], **options: Any) -> Any:
    """Ev2Hands-R pickle with GT (see :func:`ev2hands.events.readers.ev2hands_r.read_ev2hands_r`)."""
    from .ev2hands_r import read_ev2hands_r as _read

    return _read(path, **options)
