"""Shared conversion and checking steps used by every reader.

Every reader produces raw columns (any integer/float dtype, any polarity coding) and hands them to
:func:`finalize_events`, which applies the documented policy:

* polarity coding (``"01"``, ``"pm1"`` or ``"auto"``) → ``int8`` ±1;
* time unit (``"us"``, ``"ns"``, ``"ms"``, ``"s"``) → ``int64`` µs;
* ``y_origin="bottom"`` → flip to the top-left origin;
* events outside ``[0, width) × [0, height)`` → dropped with a :class:`EventReaderWarning` giving the count
  (``out_of_bounds="drop"``, default) or a ``ValueError`` (``out_of_bounds="raise"``);
* timestamps that step backwards → stable sort with a warning (``sort=True``, default) or a
  ``ValueError`` (``sort=False``).
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterator

import numpy as np

from ..stream import EventStream

__all__ = [
    "MAX_SENSOR_SIDE",
    "TIME_LIMIT_US",
    "EventReaderWarning",
    "check_coordinates",
    "check_sensor_size",
    "convert_polarity",
    "convert_time",
    "finalize_events",
    "infer_size",
]

TIME_UNITS_TO_US = {"us": 1.0, "ns": 1e-3, "ms": 1e3, "s": 1e6}
POLARITY_CODINGS = ("auto", "01", "pm1")


class EventReaderWarning(UserWarning):
    """Data was repaired while reading (events dropped, re-sorted, sensor size guessed, ...)."""


def warn(message: str) -> None:
    warnings.warn(message, EventReaderWarning, stacklevel=3)


def convert_time(t: np.ndarray, time_unit: str, source: str, field: str = "t") -> np.ndarray:
    """Timestamps in ``time_unit`` → ``int64`` µs (floats are rounded, ns are floored)."""
    if time_unit not in TIME_UNITS_TO_US:
        raise ValueError(f"{source}: time_unit must be one of {sorted(TIME_UNITS_TO_US)}, got {time_unit!r}")
    t = np.asarray(t)
    if t.dtype.kind not in "iuf":
        raise ValueError(f"{source}: field '{field}' must be numeric, got dtype {t.dtype}")
    if t.dtype.kind == "f":
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{source}: field '{field}' contains NaN or infinite timestamps")
        if time_unit == "us" and len(t) and np.any(t != np.round(t)):
            raise ValueError(
                f"{source}: field '{field}' holds fractional values but time_unit='us'; "
                "pass time_unit='s' (or 'ms', 'ns') to say what unit the timestamps are in"
            )
        us = np.round(t.astype(np.float64) * TIME_UNITS_TO_US[time_unit])
        if len(us) and not np.all(np.abs(us) < TIME_LIMIT_US):
            _time_out_of_range(source, field, t[np.abs(us) >= TIME_LIMIT_US][0], time_unit)
        return us.astype(np.int64)
    if t.dtype.kind == "u" and len(t) and int(t.max()) >= TIME_LIMIT_US:
        _time_out_of_range(source, field, t.max(), time_unit)  # uint64 >= 2^63 would wrap negative
    t = t.astype(np.int64)
    if time_unit == "ns":
        return np.floor_divide(t, 1000)
    if time_unit == "us":
        if len(t) and (int(t.max()) >= TIME_LIMIT_US or int(t.min()) <= -TIME_LIMIT_US):
            _time_out_of_range(source, field, t[(t >= TIME_LIMIT_US) | (t <= -TIME_LIMIT_US)][0], time_unit)
        return t
    scale = int(TIME_UNITS_TO_US[time_unit])
    limit = TIME_LIMIT_US // scale
    if len(t) and (int(t.max()) >= limit or int(t.min()) <= -limit):
        _time_out_of_range(source, field, t[(t >= limit) | (t <= -limit)][0], time_unit)
    return t * scale


#: Timestamps must fit int64 µs with room for window arithmetic: |t| < 2^62 µs (about 146,000 years).
TIME_LIMIT_US = 1 << 62
#: Largest sensor side an :class:`EventStream` can hold (uint16 coordinates).
MAX_SENSOR_SIDE = 1 << 16


def _time_out_of_range(source: str, field: str, value: object, time_unit: str) -> None:
    raise ValueError(
        f"{source}: field '{field}' holds {value} {time_unit}, outside the range this reader accepts "
        "(|t| < 2^62 µs in int64); the file is corrupt or the time unit is wrong"
    )


def check_coordinates(arr: np.ndarray, source: str, field: str) -> np.ndarray:
    """Pixel coordinates (any numeric dtype) → int64; NaN/Inf, fractions and values that would wrap raise."""
    arr = np.asarray(arr)
    if arr.dtype == np.bool_ or arr.dtype.kind not in "iuf":
        raise ValueError(
            f"{source}: field '{field}' must hold integer pixel coordinates, got dtype {arr.dtype}"
        )
    if arr.dtype.kind == "f":
        if len(arr) and not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ValueError(
                f"{source}: field '{field}' holds a non-finite value ({arr[bad]}) at event {bad}; "
                "expected integer pixel coordinates"
            )
        if np.any(arr != np.round(arr)):
            raise ValueError(
                f"{source}: field '{field}' must hold integer pixel coordinates, got fractional values "
                f"(dtype {arr.dtype})"
            )
        if len(arr) and not np.all(np.abs(arr) < 2.0**62):
            raise ValueError(f"{source}: field '{field}' holds values beyond the int64 range")
    elif arr.dtype.kind == "u" and arr.dtype.itemsize == 8 and len(arr) and int(arr.max()) >= 1 << 63:
        raise ValueError(f"{source}: field '{field}' holds values beyond the int64 range")
    return arr.astype(np.int64, copy=False)


def check_sensor_size(width: int, height: int, source: str) -> tuple[int, int]:
    """``width``/``height`` as ints in ``1..65536`` (coordinates are stored as uint16)."""
    out = []
    for name, value in (("width", width), ("height", height)):
        try:
            number = int(value)
        except (TypeError, ValueError, OverflowError) as err:
            raise ValueError(f"{source}: {name} must be a positive integer, got {value!r}") from err
        if number != value or not 1 <= number <= MAX_SENSOR_SIDE:
            raise ValueError(
                f"{source}: {name}={value!r} is outside 1..{MAX_SENSOR_SIDE} (event coordinates are stored "
                "as uint16)"
            )
        out.append(number)
    return out[0], out[1]


def convert_polarity(p: np.ndarray, coding: str, source: str, field: str = "p") -> np.ndarray:
    """Polarity in 0/1 (``"01"``: 1 = ON, 0 = OFF) or ±1 (``"pm1"``) coding → ``int8`` ±1.

    ``"auto"`` picks ``"01"`` when all values are in {0, 1}, ``"pm1"`` when all are in {-1, 1}; booleans
    are 0/1.
    """
    if coding not in POLARITY_CODINGS:
        raise ValueError(f"{source}: polarity_coding must be one of {POLARITY_CODINGS}, got {coding!r}")
    p = np.asarray(p)
    if p.dtype == np.bool_:
        p = p.astype(np.int8)
    if p.dtype.kind not in "iuf":
        raise ValueError(f"{source}: field '{field}' must be numeric, got dtype {p.dtype}")
    if not len(p):
        return np.zeros(0, np.int8)
    values = np.unique(p)
    if coding == "auto":
        if np.all(np.isin(values, (0, 1))):
            coding = "01"
        elif np.all(np.isin(values, (-1, 1))):
            coding = "pm1"
        else:
            raise ValueError(
                f"{source}: field '{field}' must hold 0/1 or -1/+1 polarities, "
                f"got values {values[:6].tolist()}"
            )
    allowed = (0, 1) if coding == "01" else (-1, 1)
    if not np.all(np.isin(values, allowed)):
        bad = values[~np.isin(values, allowed)][:6].tolist()
        raise ValueError(
            f"{source}: field '{field}' with polarity_coding={coding!r} must be in {allowed}, got {bad}"
        )
    if coding == "01":
        return np.where(p > 0, 1, -1).astype(np.int8)
    return p.astype(np.int8)


def infer_size(
    x: np.ndarray, y: np.ndarray, width: int | None, height: int | None, source: str
) -> tuple[int, int]:
    """Fill a missing width/height from ``max + 1`` of the coordinates, with a warning."""
    if width is not None and height is not None:
        return int(width), int(height)
    if not len(x):
        raise ValueError(f"{source}: the file has no events, so width and height must be given")
    x, y = check_coordinates(x, source, "x"), check_coordinates(y, source, "y")
    guessed_w = int(np.max(x)) + 1 if width is None else int(width)
    guessed_h = int(np.max(y)) + 1 if height is None else int(height)
    warn(
        f"{source}: sensor size not stored in the file; inferred width={guessed_w}, height={guessed_h} from "
        "the largest coordinates (pass width=/height= to set it)"
    )
    return guessed_w, guessed_h


def finalize_events(
    x: np.ndarray,
    y: np.ndarray,
    t_us: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    label: np.ndarray | None = None,
    *,
    source: str,
    y_origin: str = "top",
    out_of_bounds: str = "drop",
    sort: bool = True,
    return_index: bool = False,
) -> EventStream | tuple[EventStream, np.ndarray]:
    """Checked, canonical :class:`EventStream` from columns already in µs and ±1 polarity.

    With ``return_index=True`` also returns, for each output event, its index in the input (int64), so
    per-event side data can follow the drops and the sort.
    """
    if y_origin not in ("top", "bottom"):
        raise ValueError(f"{source}: y_origin must be 'top' or 'bottom', got {y_origin!r}")
    if out_of_bounds not in ("drop", "raise"):
        raise ValueError(f"{source}: out_of_bounds must be 'drop' or 'raise', got {out_of_bounds!r}")
    n = len(t_us)
    columns = {"x": x, "y": y, "p": p} | ({} if label is None else {"label": label})
    for name, arr in columns.items():
        if np.ndim(arr) != 1 or len(arr) != n:
            raise ValueError(
                f"{source}: field '{name}' must be 1-D with {n} entries like 't', got {np.shape(arr)}"
            )
    width, height = check_sensor_size(width, height, source)
    xs = check_coordinates(x, source, "x")
    ys = check_coordinates(y, source, "y")
    if label is not None:
        label = check_coordinates(label, source, "label")
        if n and (int(label.min()) < 0 or int(label.max()) > 255):
            raise ValueError(
                f"{source}: field 'label' holds values in [{int(label.min())}, {int(label.max())}], "
                "expected class ids in 0..255 (uint8)"
            )
    if y_origin == "bottom":
        ys = height - 1 - ys
    index = np.arange(n, dtype=np.int64) if return_index else None
    inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
    num_outside = n - int(np.count_nonzero(inside))
    if num_outside:
        bad = np.flatnonzero(~inside)[0]
        detail = f"e.g. event {bad} at (x={xs[bad]}, y={ys[bad]})"
        if out_of_bounds == "raise":
            raise ValueError(
                f"{source}: {num_outside} event(s) lie outside the {width}x{height} sensor ({detail}); "
                "fields 'x'/'y' must satisfy 0 <= x < width, 0 <= y < height"
            )
        warn(
            f"{source}: dropped {num_outside} of {n} event(s) outside the {width}x{height} sensor ({detail})"
        )
        xs, ys, t_us, p = xs[inside], ys[inside], t_us[inside], p[inside]
        label = None if label is None else np.asarray(label)[inside]
        index = None if index is None else index[inside]
    t_us = np.asarray(t_us, dtype=np.int64)
    backward = int(np.count_nonzero(np.diff(t_us) < 0)) if len(t_us) > 1 else 0
    if backward:
        if not sort:
            raise ValueError(
                f"{source}: field 't' steps backwards {backward} time(s); events must be sorted by time "
                "(pass sort=True to sort them)"
            )
        warn(f"{source}: timestamps step backwards {backward} time(s); events were stably sorted by time")
        order = np.argsort(t_us, kind="stable")
        xs, ys, t_us, p = xs[order], ys[order], t_us[order], np.asarray(p)[order]
        label = None if label is None else np.asarray(label)[order]
        index = None if index is None else index[order]
    stream = EventStream(
        x=xs.astype(np.uint16),
        y=ys.astype(np.uint16),
        t=t_us,
        p=np.asarray(p, dtype=np.int8),
        width=int(width),
        height=int(height),
        label=None if label is None else np.asarray(label).astype(np.uint8),
    )
    return (stream, index) if return_index else stream


def rechunk(
    blocks: Iterator[EventStream], chunk_events: int | None, chunk_us: int | None, source: str
) -> Iterator[EventStream]:
    """Re-cut a stream of blocks into chunks of ``chunk_events`` events or ``chunk_us`` µs.

    Time chunks are ``[t0 + k·chunk_us, t0 + (k+1)·chunk_us)`` with ``t0`` the first event's time; empty
    time chunks are skipped. Raises if a block starts before the previous one ended (files must be sorted
    for lazy reading). Memory: one block plus one chunk.
    """
    if (chunk_events is None) == (chunk_us is None):
        raise ValueError("iter_event_chunks: give exactly one of chunk_events= or chunk_us=")
    if chunk_events is not None and int(chunk_events) <= 0:
        raise ValueError(f"iter_event_chunks: chunk_events must be positive, got {chunk_events}")
    if chunk_us is not None and int(chunk_us) <= 0:
        raise ValueError(f"iter_event_chunks: chunk_us must be positive, got {chunk_us}")
    pending: list[EventStream] = []
    pending_len = 0
    last_t: int | None = None
    t0: int | None = None
    for block in blocks:
        if not len(block):
            continue
        if last_t is not None and int(block.t[0]) < last_t:
            raise ValueError(
                f"{source}: field 't' steps backwards across read blocks ({int(block.t[0])} < {last_t} µs); "
                "lazy chunked reading needs a time-sorted file, use read_events() to sort it in memory"
            )
        last_t = int(block.t[-1])
        pending.append(block)
        pending_len += len(block)
        if chunk_events is not None:
            if pending_len < chunk_events:
                continue
            merged = EventStream.concatenate(pending)
            n_full = (len(merged) // chunk_events) * chunk_events
            for i in range(0, n_full, chunk_events):
                yield merged[i : i + chunk_events]
            rest = merged[n_full:]
        else:
            if t0 is None:
                t0 = int(pending[0].t[0])
            first_chunk = (int(pending[0].t[0]) - t0) // chunk_us
            if last_t < t0 + (first_chunk + 1) * chunk_us:
                continue
            merged = EventStream.concatenate(pending) if len(pending) > 1 else pending[0]
            # Chunk k holds t0 + k*chunk_us <= t < t0 + (k+1)*chunk_us; the last (open) chunk stays pending.
            k = (merged.t - t0) // chunk_us
            cuts = np.flatnonzero(np.diff(k)) + 1
            bounds = [0, *cuts.tolist(), len(merged)]
            for i0, i1 in itertools.pairwise(bounds[:-1]):
                yield merged[i0:i1]
            rest = merged[bounds[-2] :]
        pending = [rest] if len(rest) else []
        pending_len = len(rest)
    if pending_len:
        yield EventStream.concatenate(pending) if len(pending) > 1 else pending[0]
