"""The in-memory event stream type shared by readers, windows and datasets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["EventStream"]


@dataclass(frozen=True, eq=False)
class EventStream:
    """Events of one sensor, sorted by time.

    Attributes:
        x, y: pixel coordinates, ``uint16``, ``0 <= x < width``, ``0 <= y < height`` (origin top-left).
        t: timestamps, ``int64`` microseconds, non-decreasing.
        p: polarity, ``int8``, ``+1`` (ON) or ``-1`` (OFF).
        width, height: sensor size in pixels.
        label: optional per-event class, ``uint8`` (0 background/forearm, 1 left, 2 right, 3 noise).
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    width: int
    height: int
    label: np.ndarray | None = None

    @classmethod
    def from_arrays(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        t: np.ndarray,
        p: np.ndarray,
        width: int,
        height: int,
        label: np.ndarray | None = None,
        *,
        source: str = "events",
        validate: bool = True,
    ) -> EventStream:
        """Build a stream, casting to the canonical dtypes and checking lengths, ranges and order.

        ``source`` names the file or object in error messages.
        """
        arrays = {"x": np.asarray(x), "y": np.asarray(y), "t": np.asarray(t), "p": np.asarray(p)}
        if label is not None:
            arrays["label"] = np.asarray(label)
        n = len(arrays["t"])
        for name, arr in arrays.items():
            if arr.ndim != 1 or len(arr) != n:
                raise ValueError(
                    f"{source}: field '{name}' must be 1-D with {n} entries like 't', got shape {arr.shape}"
                )
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"{source}: sensor size must be positive, got width={width}, height={height}")
        if validate and n:
            xs, ys = arrays["x"], arrays["y"]
            if xs.min() < 0 or xs.max() >= width:
                raise ValueError(
                    f"{source}: field 'x' must lie in [0, {width}), got range [{xs.min()}, {xs.max()}]"
                )
            if ys.min() < 0 or ys.max() >= height:
                raise ValueError(
                    f"{source}: field 'y' must lie in [0, {height}), got range [{ys.min()}, {ys.max()}]"
                )
            ps = arrays["p"]
            if not np.all((ps == 1) | (ps == -1)):
                bad = np.unique(ps[(ps != 1) & (ps != -1)])[:5]
                raise ValueError(f"{source}: field 'p' must be +1 or -1, got values {bad.tolist()}")
            ts = arrays["t"]
            if np.any(np.diff(ts) < 0):
                raise ValueError(f"{source}: field 't' must be non-decreasing (sorted by time)")
        return cls(
            x=arrays["x"].astype(np.uint16, copy=False),
            y=arrays["y"].astype(np.uint16, copy=False),
            t=arrays["t"].astype(np.int64, copy=False),
            p=arrays["p"].astype(np.int8, copy=False),
            width=int(width),
            height=int(height),
            label=None if label is None else arrays["label"].astype(np.uint8, copy=False),
        )

    @classmethod
    def empty(cls, width: int, height: int, with_label: bool = False) -> EventStream:
        """A stream with no events."""
        return cls(
            x=np.zeros(0, np.uint16),
            y=np.zeros(0, np.uint16),
            t=np.zeros(0, np.int64),
            p=np.zeros(0, np.int8),
            width=int(width),
            height=int(height),
            label=np.zeros(0, np.uint8) if with_label else None,
        )

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, index: slice | np.ndarray) -> EventStream:
        """Select events by slice, index array or boolean mask (keeps the sensor size)."""
        return EventStream(
            x=self.x[index],
            y=self.y[index],
            t=self.t[index],
            p=self.p[index],
            width=self.width,
            height=self.height,
            label=None if self.label is None else self.label[index],
        )

    @property
    def t_start_us(self) -> int:
        """Timestamp of the first event (µs); raises on an empty stream."""
        if not len(self):
            raise ValueError("empty event stream has no start time")
        return int(self.t[0])

    @property
    def t_end_us(self) -> int:
        """Timestamp of the last event (µs); raises on an empty stream."""
        if not len(self):
            raise ValueError("empty event stream has no end time")
        return int(self.t[-1])

    @property
    def duration_us(self) -> int:
        """Time between the first and the last event (µs), 0 when empty."""
        return int(self.t[-1] - self.t[0]) if len(self) else 0

    def index_range(self, t_start_us: int, t_end_us: int) -> tuple[int, int]:
        """Index bounds ``[i0, i1)`` of events with ``t_start_us <= t < t_end_us`` (binary search)."""
        i0 = int(np.searchsorted(self.t, t_start_us, side="left"))
        i1 = int(np.searchsorted(self.t, t_end_us, side="left"))
        return i0, i1

    def time_slice(self, t_start_us: int, t_end_us: int) -> EventStream:
        """Events with ``t_start_us <= t < t_end_us`` as a view (no copy)."""
        i0, i1 = self.index_range(t_start_us, t_end_us)
        return self[i0:i1]

    def num_on(self) -> int:
        """Number of ON (+1) events."""
        return int(np.count_nonzero(self.p > 0))

    def num_off(self) -> int:
        """Number of OFF (-1) events."""
        return int(np.count_nonzero(self.p < 0))

    @staticmethod
    def concatenate(streams: Sequence[EventStream]) -> EventStream:
        """Join streams of the same sensor in the given order (caller keeps time order)."""
        if not streams:
            raise ValueError("concatenate needs at least one stream")
        w, h = streams[0].width, streams[0].height
        if any(s.width != w or s.height != h for s in streams):
            raise ValueError("concatenate: all streams must have the same sensor size")
        has_label = all(s.label is not None for s in streams)
        return EventStream(
            x=np.concatenate([s.x for s in streams]),
            y=np.concatenate([s.y for s in streams]),
            t=np.concatenate([s.t for s in streams]),
            p=np.concatenate([s.p for s in streams]),
            width=w,
            height=h,
            label=np.concatenate([s.label for s in streams]) if has_label else None,  # type: ignore[misc]
        )
