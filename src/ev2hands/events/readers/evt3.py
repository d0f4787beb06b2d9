"""Prophesee EVT 3.0 ``.raw`` files: ASCII header + a stream of 16-bit little-endian words.

Header: lines ``% key value`` up to the first line that does not start with ``%`` (or a ``% end`` line).
The sensor size comes from ``width=``/``height=``, else ``% format EVT3;height=H;width=W``, else
``% geometry WxH``, else the sensor named in ``% plugin_name`` / ``% sensor_generation`` (Gen4.1 / IMX636:
1280×720, Gen3.1: 640×480, GenX320: 320×320), else ``max + 1`` of the coordinates with a warning.

Words (type = bits 15..12), following the public EVT 3.0 specification:

======  ==============  =====================================================================
type    name            payload
======  ==============  =====================================================================
0x0     EVT_ADDR_Y      y = bits 10..0, system type (master/slave camera) = bit 11
0x2     EVT_ADDR_X      one CD event at x = bits 10..0, polarity = bit 11 (1 = ON)
0x3     VECT_BASE_X     base x = bits 10..0, polarity = bit 11 for the vectors that follow
0x4     VECT_12         validity mask bits 11..0: events at base x + i; then base x += 12
0x5     VECT_8          validity mask bits 7..0: events at base x + i; then base x += 8
0x6     EVT_TIME_LOW    the 12 low bits of the 24-bit µs timestamp
0x7     CONTINUED_4     4 extra data bits (ignored)
0x8     EVT_TIME_HIGH   the 12 high bits of the 24-bit µs timestamp
0xA     EXT_TRIGGER     edge value = bit 0, channel id = bits 11..8 (not a CD event)
0xE     OTHERS          12-bit subtype (ignored)
0xF     CONTINUED_12    12 extra data bits (ignored)
======  ==============  =====================================================================

Decoder rules: a TIME_HIGH that *changes* the high bits resets the low bits to 0, a repeated one (the
sensor's heartbeat) keeps the current time; a TIME_HIGH that drops by more than half its range (2048) is
a rollover of the 24-bit counter and adds 2^24 µs, so timestamps stay monotonic past 16.7 s. Trigger words
are returned separately by :func:`read_evt3` (``return_triggers=True``).

Damaged input (documented handling): an odd byte count (file cut mid-word) drops the last byte; CD events
seen before the first ADDR_Y / TIME_HIGH, or vectors before any VECT_BASE_X (file cut mid-stream), are
dropped; words of reserved types are skipped. Each of these gives one :class:`EventReaderWarning` with
the count, or a ``ValueError`` with ``strict=True``. Coordinates outside the sensor follow
``out_of_bounds=``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from ..stream import EventStream
from ._common import finalize_events, infer_size, warn

__all__ = ["Evt3Header", "decode_evt3_words", "iter_evt3_blocks", "read_evt3", "read_evt3_header"]

TRIGGER_DTYPE = np.dtype([("t", "<i8"), ("id", "u1"), ("value", "i1")])
KNOWN_SENSORS = {"gen41": (1280, 720), "imx636": (1280, 720), "gen31": (640, 480), "genx320": (320, 320)}
SENSOR_GENERATIONS = {"4.1": (1280, 720), "4.2": (1280, 720), "3.1": (640, 480), "3.0": (640, 480)}

# Decoder state slots (int64 array, carried across blocks).
_Y, _TIME_HIGH, _LOOPS, _TIME, _BASE_X, _BASE_POL, _ORPHANS, _UNKNOWN, _SYSTEM = range(9)
_STATE_SIZE = 9


@dataclass
class Evt3Header:
    """Parsed ``% key value`` header of a ``.raw`` file; ``data_offset`` = byte where the words start."""

    fields: dict[str, str] = field(default_factory=dict)
    data_offset: int = 0

    def sensor_size(self) -> tuple[int | None, int | None]:
        fmt = self.fields.get("format", "")
        w = re.search(r"width=(\d+)", fmt)
        h = re.search(r"height=(\d+)", fmt)
        if w and h:
            return int(w.group(1)), int(h.group(1))
        geometry = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", self.fields.get("geometry", ""))
        if geometry:
            return int(geometry.group(1)), int(geometry.group(2))
        names = " ".join(self.fields.get(k, "") for k in ("plugin_name", "sensor_name", "system_ID")).lower()
        for key, size in KNOWN_SENSORS.items():
            if key in names:
                return size
        generation = self.fields.get("sensor_generation", "").strip()
        if generation in SENSOR_GENERATIONS:
            return SENSOR_GENERATIONS[generation]
        return None, None

    def check_version(self, source: str) -> None:
        fmt = self.fields.get("format", "").split(";")[0].strip().upper()
        evt = self.fields.get("evt", "").strip()
        if fmt and fmt not in ("EVT3", "EVT3.0"):
            raise ValueError(f"{source}: header 'format' is {fmt!r}; this decoder reads EVT 3.0 only")
        if evt and evt not in ("3.0", "3"):
            raise ValueError(f"{source}: header 'evt' is {evt!r}; this decoder reads EVT 3.0 only")


def read_evt3_header(path: str | os.PathLike[str]) -> Evt3Header:
    """Parse the ASCII header (``% key value`` lines) of an EVT 3.0 file."""
    header = Evt3Header()
    with open(path, "rb") as fh:
        pos = 0
        while True:
            fh.seek(pos)
            if fh.read(1) != b"%":
                break
            fh.seek(pos)
            line = fh.readline()
            if not line.endswith(b"\n"):
                raise ValueError(f"{path}: header line at byte {pos} is not terminated (truncated file?)")
            pos += len(line)
            text = line[1:].decode("latin-1").strip()
            if text == "end":
                break
            key, _, value = text.partition(" ")
            if key:
                header.fields[key] = value.strip()
    header.data_offset = pos
    return header


@njit(cache=True)
def _decode_kernel(words, state, out_x, out_y, out_t, out_p, trig_t, trig_id, trig_v):  # pragma: no cover
    n_out = 0
    n_trig = 0
    y = state[_Y]
    time_high = state[_TIME_HIGH]
    loops = state[_LOOPS]
    time = state[_TIME]
    base_x = state[_BASE_X]
    base_pol = state[_BASE_POL]
    orphans = state[_ORPHANS]
    unknown = state[_UNKNOWN]
    system = state[_SYSTEM]
    for k in range(words.shape[0]):
        w = np.int64(words[k])
        kind = w >> 12
        payload = w & 0xFFF
        if kind == 0x0:
            y = payload & 0x7FF
            system = payload >> 11
        elif kind == 0x2:
            if y < 0 or time < 0:
                orphans += 1
            else:
                out_x[n_out] = payload & 0x7FF
                out_y[n_out] = y
                out_t[n_out] = time
                out_p[n_out] = payload >> 11
                n_out += 1
        elif kind == 0x3:
            base_x = payload & 0x7FF
            base_pol = payload >> 11
        elif kind == 0x4 or kind == 0x5:
            size = 12 if kind == 0x4 else 8
            mask = payload if kind == 0x4 else payload & 0xFF
            if base_x < 0 or y < 0 or time < 0:
                for i in range(size):
                    orphans += (mask >> i) & 1
                if base_x >= 0:
                    base_x += size
            else:
                for i in range(size):
                    if (mask >> i) & 1:
                        out_x[n_out] = base_x + i
                        out_y[n_out] = y
                        out_t[n_out] = time
                        out_p[n_out] = base_pol
                        n_out += 1
                base_x += size
        elif kind == 0x6:
            if time_high >= 0:
                time = (loops << 24) | (time_high << 12) | payload
        elif kind == 0x8:
            if time_high >= 0 and payload < time_high - 2048:
                loops += 1
            if payload != time_high:
                time = (loops << 24) | (payload << 12)
            time_high = payload
        elif kind == 0xA:
            if time >= 0:
                trig_t[n_trig] = time
                trig_id[n_trig] = (payload >> 8) & 0xF
                trig_v[n_trig] = payload & 1
                n_trig += 1
        elif kind == 0x7 or kind == 0xE or kind == 0xF:
            pass
        else:
            unknown += 1
    state[_Y] = y
    state[_TIME_HIGH] = time_high
    state[_LOOPS] = loops
    state[_TIME] = time
    state[_BASE_X] = base_x
    state[_BASE_POL] = base_pol
    state[_ORPHANS] = orphans
    state[_UNKNOWN] = unknown
    state[_SYSTEM] = system
    return n_out, n_trig


def new_decoder_state() -> np.ndarray:
    """Fresh decoder state: y, time, base x unknown (-1), no rollovers."""
    state = np.zeros(_STATE_SIZE, np.int64)
    state[[_Y, _TIME_HIGH, _TIME, _BASE_X]] = -1
    return state


def decode_evt3_words(
    words: np.ndarray, state: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Decode uint16 EVT 3.0 words → ``(x, y, t_us, p01, triggers, state)``.

    ``state`` (from :func:`new_decoder_state`, updated in place) carries y, time, vector base and
    rollovers from one block to the next. ``p01`` is 1 = ON, 0 = OFF; ``triggers`` has fields
    ``t, id, value``.
    """
    words = np.ascontiguousarray(words, dtype=np.uint16)
    state = new_decoder_state() if state is None else state
    kinds = words >> 12
    bound = int(np.count_nonzero(kinds == 0x2) + 12 * np.count_nonzero(kinds == 0x4))
    bound += 8 * int(np.count_nonzero(kinds == 0x5))
    n_trig_max = int(np.count_nonzero(kinds == 0xA))
    x = np.empty(bound, np.uint16)
    y = np.empty(bound, np.uint16)
    t = np.empty(bound, np.int64)
    p = np.empty(bound, np.int8)
    trig_t = np.empty(n_trig_max, np.int64)
    trig_id = np.empty(n_trig_max, np.uint8)
    trig_v = np.empty(n_trig_max, np.int8)
    n, n_trig = _decode_kernel(words, state, x, y, t, p, trig_t, trig_id, trig_v)
    triggers = np.empty(n_trig, TRIGGER_DTYPE)
    triggers["t"], triggers["id"], triggers["value"] = trig_t[:n_trig], trig_id[:n_trig], trig_v[:n_trig]
    return x[:n], y[:n], t[:n], p[:n], triggers, state


def _report(source: str, state: np.ndarray, odd_byte: bool, strict: bool) -> None:
    problems = []
    if odd_byte:
        problems.append("the data has an odd number of bytes (cut mid-word); the last byte was ignored")
    if state[_ORPHANS]:
        problems.append(
            f"{int(state[_ORPHANS])} CD event(s) came before the first ADDR_Y/TIME_HIGH/VECT_BASE_X word "
            "(file cut mid-stream) and were dropped"
        )
    if state[_UNKNOWN]:
        problems.append(f"{int(state[_UNKNOWN])} word(s) of reserved types were skipped (corrupt data?)")
    if not problems:
        return
    message = f"{source}: " + "; ".join(problems)
    if strict:
        raise ValueError(message + " (strict=True)")
    warn(message)


def iter_evt3_blocks(
    path: str | os.PathLike[str],
    *,
    block_words: int = 1 << 22,
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
    strict: bool = False,
    _triggers: list[np.ndarray] | None = None,
) -> Iterator[EventStream]:
    """Decode ``block_words`` words at a time (memory: one block of words and its events)."""
    path = Path(path)
    source = str(path)
    header = read_evt3_header(path)
    header.check_version(source)
    if not header.fields and (width is None or height is None):
        with open(path, "rb") as fh:
            start = fh.read(24)
        raise ValueError(
            f"{source}: the content is not EVT 3.0: no '% key value' header (the file starts with {start!r});"
            " a Prophesee .raw file starts with a header such as '% evt 3.0' (pass width= and height= to "
            "decode a headerless word stream)"
        )
    w, h = header.sensor_size()
    w, h = width or w, height or h
    n_bytes = path.stat().st_size - header.data_offset
    n_words = n_bytes // 2
    if w is None or h is None:
        if n_words == 0:
            raise ValueError(f"{source}: no events and no sensor size in the header; pass width= and height=")
        # The size is needed before the first block is returned: decode once to find the largest x, y.
        xmax = ymax = 0
        scan_state = new_decoder_state()
        for block in _iter_word_blocks(path, header.data_offset, n_words, block_words):
            x, y, *_ = decode_evt3_words(block, scan_state)
            if len(x):
                xmax, ymax = max(xmax, int(x.max())), max(ymax, int(y.max()))
        w, h = infer_size(np.array([xmax]), np.array([ymax]), w, h, source)
    state = new_decoder_state()
    emitted = False
    num_decoded = 0
    for i, block in enumerate(_iter_word_blocks(path, header.data_offset, n_words, block_words)):
        x, y, t, p, triggers, state = decode_evt3_words(block, state)
        if _triggers is not None:
            _triggers.append(triggers)
        emitted = True
        num_decoded += len(x) + len(triggers)
        yield finalize_events(
            x, y, t, np.where(p > 0, 1, -1).astype(np.int8), w, h,
            source=f"{source} [word block {i}]", out_of_bounds=out_of_bounds, sort=sort,
        )  # fmt: skip
    if not emitted:
        yield EventStream.empty(w, h)
    if n_words and not num_decoded and (state[_ORPHANS] or state[_UNKNOWN]):
        raise ValueError(
            f"{source}: the content is not EVT 3.0 data: {n_words} word(s) decoded to 0 events "
            f"({int(state[_UNKNOWN])} of reserved types, {int(state[_ORPHANS])} without an address or time)"
        )
    _report(source, state, n_bytes % 2 == 1, strict)


def _iter_word_blocks(path: Path, offset: int, n_words: int, block_words: int) -> Iterator[np.ndarray]:
    with open(path, "rb") as fh:
        fh.seek(offset)
        for i0 in range(0, n_words, block_words):
            count = min(block_words, n_words - i0)
            yield np.fromfile(fh, dtype="<u2", count=count)


def read_evt3(
    path: str | os.PathLike[str],
    *,
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
    strict: bool = False,
    return_triggers: bool = False,
) -> EventStream | tuple[EventStream, np.ndarray]:
    """Read a whole EVT 3.0 file; with ``return_triggers=True`` also the trigger events (fields
    ``t`` µs, ``id``, ``value``)."""
    triggers: list[np.ndarray] = []
    blocks = list(
        iter_evt3_blocks(
            path,
            block_words=1 << 62,
            width=width,
            height=height,
            out_of_bounds=out_of_bounds,
            sort=sort,
            strict=strict,
            _triggers=triggers,
        )
    )
    stream = blocks[0] if len(blocks) == 1 else EventStream.concatenate(blocks)
    if return_triggers:
        return stream, np.concatenate(triggers) if triggers else np.empty(0, TRIGGER_DTYPE)
    return stream
