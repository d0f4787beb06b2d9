"""Text event files (``.txt``, ``.csv``): one event per line.

* Columns: ``t x y p`` by default (RPG / Event Camera Dataset order); ``columns="xytp"`` or any order of the
  letters ``x, y, t, p, l`` (label) and ``_`` (ignored). A first non-comment line of words (``t,x,y,p``)
  names the columns instead.
* Separators: whitespace or commas. Lines starting with ``#`` are comments.
* An optional first line with exactly two integers is the sensor size ``width height`` (RPG / ECD style);
  it may come before or after the line of column names.
* ``time_unit="auto"`` (default): timestamps written with a decimal point/exponent are seconds (ECD
  style), integers are µs; or give ``"s"``, ``"ms"``, ``"us"``, ``"ns"``.
The whole file is loaded (text is not read lazily).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import numpy as np

from ev2hands._atomic import atomic_write

from ..stream import EventStream
from ._common import convert_polarity, convert_time, finalize_events, infer_size
from .numpy_io import COLUMN_LETTERS

__all__ = ["read_text", "write_text"]

_SPLIT = re.compile(r"[\s,;]+")
_SEPARATORS = re.compile(r"[ \t,;]+")
_HEADER_NAMES = {"x": "x", "y": "y", "t": "t", "ts": "t", "timestamp": "t", "time": "t", "p": "p",
                 "polarity": "p", "pol": "p", "label": "l", "l": "l"}  # fmt: skip


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_text(
    path: str | os.PathLike[str],
    *,
    columns: str = "txyp",
    time_unit: str = "auto",
    polarity_coding: str = "auto",
    y_origin: str = "top",
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
) -> EventStream:
    """Read a text event file (format in the module docstring) into an :class:`EventStream`."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as err:
        raise ValueError(f"{source}: not a text event file ({err})") from err
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    file_w = file_h = None
    named = False
    for _ in range(2):
        if not lines:
            break
        first = [tok for tok in _SPLIT.split(lines[0].strip()) if tok]
        if not named and not all(_is_number(tok) for tok in first):
            names = "".join(_HEADER_NAMES.get(tok.lower(), "_") for tok in first)
            if not set(names) & set("xytp"):
                raise ValueError(
                    f"{source}: the content is not numeric event rows: the first line {lines[0][:60]!r} is "
                    "neither numbers nor a line of column names (t, x, y, p); expected one event per line "
                    "as 't x y p'"
                )
            columns = names
            named = True
        elif file_w is None and len(first) == 2 and all(tok.isdigit() for tok in first):
            file_w, file_h = int(first[0]), int(first[1])
        else:
            break
        lines = lines[1:]
    columns = columns.lower()
    named_letters = [c for c in columns if c != "_"]
    if (
        len(set(named_letters)) != len(named_letters)
        or not set("xytp") <= set(named_letters)
        or not set(named_letters) <= set("xytpl")
    ):
        raise ValueError(f"{source}: columns={columns!r} must name x, y, t and p once each (l, _ optional)")
    k = len(columns)
    if not lines:
        if width is None and height is None and file_w is None:
            raise ValueError(f"{source}: the file has no events, so width and height must be given")
        return EventStream.empty(width or file_w, height or file_h)  # type: ignore[arg-type]
    body = _SEPARATORS.sub(" ", "\n".join(ln.strip() for ln in lines))
    try:
        table = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise ValueError(
            f"{source}: the content is not numeric event rows ({err}); expected {k} numbers per line "
            f"({columns!r})"
        ) from err
    if table.shape[1] != k:
        raise ValueError(f"{source}: expected {k} columns ({columns!r}) per line, found {table.shape[1]}")
    cols = {COLUMN_LETTERS[c]: table[:, i] for i, c in enumerate(columns) if c != "_"}
    t_index = columns.index("t")
    if time_unit == "auto":
        t_tokens = [_SPLIT.split(ln.strip())[t_index] for ln in lines[:1000]]
        time_unit = "s" if any(("." in tok or "e" in tok.lower()) for tok in t_tokens) else "us"
    for name in ("x", "y", "p") + (("label",) if "label" in cols else ()):
        if np.any(cols[name] != np.round(cols[name])):
            raise ValueError(f"{source}: field '{name}' must hold integers")
    w, h = infer_size(cols["x"], cols["y"], width or file_w, height or file_h, source)
    return finalize_events(
        cols["x"],
        cols["y"],
        convert_time(cols["t"], time_unit, source),
        convert_polarity(cols["p"].astype(np.int64), polarity_coding, source),
        w,
        h,
        None if "label" not in cols else cols["label"],
        source=source,
        y_origin=y_origin,
        out_of_bounds=out_of_bounds,
        sort=sort,
    )


def write_text(path: str | os.PathLike[str], stream: EventStream, columns: str = "txyp") -> None:
    """Write ``width height`` then one ``t x y p`` line per event (µs integers, p as 0/1) atomically."""
    columns = columns.lower()
    arrays = {"t": stream.t, "x": stream.x, "y": stream.y, "p": (stream.p > 0).astype(np.int8)}
    if "l" in columns:
        if stream.label is None:
            raise ValueError("write_text: columns include 'l' but the stream has no labels")
        arrays["l"] = stream.label
    table = np.stack([arrays[c].astype(np.int64) for c in columns], axis=1)

    def _write(tmp: Path) -> None:
        with open(tmp, "w") as fh:
            fh.write(
                "# ev2hands events: sensor width height, column names, then t in us, p 1 = ON / 0 = OFF\n"
            )
            fh.write(f"{stream.width} {stream.height}\n")
            fh.write(" ".join({"l": "label"}.get(c, c) for c in columns) + "\n")
            np.savetxt(fh, table, fmt="%d")

    atomic_write(path, _write)
