"""What the synthetic and the real window datasets share: item seeds, epochs and the training re-cut."""

from __future__ import annotations

from typing import Any

import numpy as np
from torch.utils.data import Dataset

from ev2hands.events.stream import EventStream

from .encode import augment_window, jittered_window_us
from .windows import WindowIndex, item_seed

__all__ = ["WindowDataset", "progress", "recut_start"]


def progress(items: list, desc: str, unit: str, enabled: bool = True) -> Any:
    """``items`` wrapped in a tqdm bar (stderr) when ``enabled`` and there is more than one item."""
    from tqdm.auto import tqdm

    return tqdm(items, desc=desc, unit=unit, disable=not enabled or len(items) < 2, leave=False)


def recut_start(t: Any, seq_start: int, start: int, end: int, t_from: int, min_events: int | None) -> int:
    """Start index of the re-cut window ``[t_from, t_end)`` ending at event ``end`` (speed jitter).

    ``t`` is the source's sorted timestamps (a NumPy array or an HDF5 dataset; only ``t[lo:end]`` is read,
    ``lo = max(seq_start, start - (end - start))``: the search looks back at most the window's own number of
    events and never before the sequence's first event ``seq_start``). ``min_events`` keeps at least that
    many events (as far as the sequence allows); the window always keeps its last event.
    """
    lo = max(int(seq_start), int(start) - (int(end) - int(start)))
    new_start = lo + int(np.searchsorted(np.asarray(t[lo:end]), t_from, side="left"))
    if min_events is not None:
        new_start = min(new_start, max(int(end) - int(min_events), int(seq_start)))
    return min(new_start, int(end) - 1)


class WindowDataset(Dataset):
    """Base of the window datasets: ``__getitem__`` is a pure function of ``(index, seed)`` in evaluation
    and of ``(index, seed, epoch)`` in training (see :meth:`resolve`).

    Subclasses set ``index`` (:class:`~ev2hands.data.windows.WindowIndex`), ``seed``, ``train``, ``augment``,
    ``window`` (``"time"``/``"count"``), ``window_us``, ``min_events`` and ``representation``.
    """

    index: WindowIndex
    seed: int
    train: bool
    augment: Any
    window: str
    window_us: int
    min_events: int | None
    representation: str
    epoch: int = 0

    def __len__(self) -> int:
        return len(self.index)

    @property
    def num_empty_windows(self) -> int:
        """Empty windows dropped while building the index."""
        return self.index.num_empty

    def set_epoch(self, epoch: int) -> None:
        """Epoch used for training randomness when an item is asked for by a plain integer index."""
        self.epoch = int(epoch)

    def resolve(self, index: int | tuple[int, int]) -> tuple[int, int]:
        """``(i, seed)`` of item ``index`` (an int, or ``(epoch, index)`` from ``EpochSampler``).

        ``seed`` (for the representation's resampling) is ``item_seed(seed, i)`` in evaluation and
        ``item_seed(seed, i, epoch)`` in training. Raises ``IndexError`` outside ``[-len, len)``.
        """
        epoch, i = (int(index[0]), int(index[1])) if isinstance(index, tuple) else (self.epoch, int(index))
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} windows")
        i %= len(self)
        return i, item_seed(self.seed, i, epoch if self.train else None)

    def training_events(
        self, t: Any, read: Any, seq_start: int, start: int, end: int, t_end: int, seed: int
    ) -> EventStream:
        """The window's raw events, augmented when ``train=True`` and an augmentation is set.

        ``read(start, end) -> EventStream`` reads events; ``t`` holds their timestamps (for the re-cut).
        Time windows (not LNES) get the augmentation's speed jitter: the window is re-cut to
        ``[t_end - w', t_end)`` (:func:`recut_start`), and noise and time jitter stay inside
        ``(min(t_end - w', first event), t_end)``. The augmentation draws from its own generator, seeded
        from ``seed`` but independent of the representation's resampling stream, so an augmentation that
        keeps the events' number and pixels leaves the choice of resampled points unchanged.
        """
        augment = self.augment if self.train else None
        if augment is None:
            return read(start, end)
        rng = np.random.default_rng([int(seed), 0xA06])
        t_from = None
        if self.window == "time" and self.representation != "lnes":
            t_from = t_end - jittered_window_us(augment, self.window_us, rng)
            if t_from != t_end - self.window_us:
                start = recut_start(t, seq_start, start, end, t_from, self.min_events)
        stream = read(start, end)
        t_window = None if t_from is None else (min(t_from, int(stream.t[0])), t_end)
        return augment_window(augment, stream, rng, t_window)
