"""Window index of a dataset: every window of every sequence, built once, vectorised per sequence.

A window is an event index range ``[start, end)`` inside one sequence (windows never cross a sequence
boundary) and the timestamp it predicts, ``t_end_us``. The bounds come from
:func:`ev2hands.events.windows.window_bounds` (time windows) and its count-window sibling, so datasets and
``iter_windows`` cut the same windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WindowIndex", "item_seed", "sequence_windows"]

WINDOW_KINDS = ("time", "count")


@dataclass(frozen=True)
class WindowIndex:
    """Flat table of windows, one row each (all arrays ``(W,)``).

    Attributes:
        source: shard / recording number.
        sequence: sequence number inside the source.
        start, end: global event indices ``[start, end)`` inside the source.
        t_end_us: time each window predicts (µs).
        target: row of the GT table used as the window's target (−1: none).
        num_empty: windows dropped at index time because they held no event.
    """

    source: np.ndarray
    sequence: np.ndarray
    start: np.ndarray
    end: np.ndarray
    t_end_us: np.ndarray
    target: np.ndarray
    num_empty: int = 0

    def __len__(self) -> int:
        return len(self.start)

    @staticmethod
    def concatenate(parts: list[WindowIndex]) -> WindowIndex:
        """Join indices in order (an empty list gives an empty index)."""
        if not parts:
            empty = np.zeros(0, np.int64)
            return WindowIndex(empty.astype(np.int32), empty.astype(np.int32), empty, empty, empty, empty, 0)
        return WindowIndex(
            source=np.concatenate([p.source for p in parts]).astype(np.int32),
            sequence=np.concatenate([p.sequence for p in parts]).astype(np.int32),
            start=np.concatenate([p.start for p in parts]).astype(np.int64),
            end=np.concatenate([p.end for p in parts]).astype(np.int64),
            t_end_us=np.concatenate([p.t_end_us for p in parts]).astype(np.int64),
            target=np.concatenate([p.target for p in parts]).astype(np.int64),
            num_empty=sum(p.num_empty for p in parts),
        )


def sequence_windows(
    t_us: np.ndarray,
    window: str = "time",
    window_us: int = 2000,
    stride_us: int = 1000,
    min_events: int | None = None,
    count: int = 2048,
    count_stride: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Windows of one sequence.

    Args:
        t_us: ``(N,)`` event times of the sequence, non-decreasing (µs).
        window: ``"time"`` (``window_us`` long every ``stride_us``, extended to ``min_events`` events) or
            ``"count"`` (``count`` consecutive events every ``count_stride`` events, default ``count // 2``).

    Returns:
        ``(start (W,), end (W,), t_end_us (W,), num_empty)``: local event indices and predicted times of the
        non-empty windows, and how many empty windows were dropped.
    """
    from ev2hands.events import windows as event_windows

    if window == "time":
        start, end, t_end = event_windows.window_bounds(
            t_us, window_us=window_us, stride_us=stride_us, min_events=min_events
        )
    elif window == "count":
        start, end, t_end = event_windows.count_window_bounds(t_us, count=count, stride=count_stride)
    else:
        raise ValueError(f"window must be one of {WINDOW_KINDS}, got {window!r}")
    start, end, t_end = (np.asarray(a, dtype=np.int64) for a in (start, end, t_end))
    keep = end > start
    return start[keep], end[keep], t_end[keep], int(np.count_nonzero(~keep))


def item_seed(seed: int, index: int, epoch: int | None = None) -> int:
    """Seed of one item: a pure function of ``(seed, index)`` (evaluation) or ``(seed, epoch, index)``."""
    entropy = [int(seed), int(index)] if epoch is None else [int(seed), int(epoch), int(index), 1]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])
