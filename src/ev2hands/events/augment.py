"""Seeded training augmentations on raw events, applied to a window before its representation.

Every function returns a new :class:`EventStream` (inputs are never modified in place) sorted by time, and
draws only from the ``np.random.Generator`` it is given, so the same generator state gives the same result.
Noise events get label 3 ("no class") when the stream has labels; a stream without labels stays without.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometric import GeometricAugmentation
from .representations import check_t_window
from .stream import EventStream

__all__ = [
    "NOISE_LABEL",
    "EventAugmentation",
    "add_noise_events",
    "drop_events",
    "flip_polarity",
    "jitter_positions",
    "jitter_times",
    "jitter_window_us",
    "swap_polarities",
]

NOISE_LABEL = 3


def _window_of(events: EventStream, t_window: tuple[int, int] | None) -> tuple[int, int]:
    if t_window is not None:
        return check_t_window(t_window)
    if not len(events):
        raise ValueError("t_window is needed for an empty window (its time span is unknown)")
    return int(events.t.min()), int(events.t.max()) + 1


def _check_prob(name: str, value: float) -> float:
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value}")
    return float(value)


def _sorted(events: EventStream) -> EventStream:
    order = np.argsort(events.t, kind="stable")
    return events[order]


def _copy(events: EventStream, **changes: np.ndarray | None) -> EventStream:
    fields = {"x": events.x, "y": events.y, "t": events.t, "p": events.p, "label": events.label}
    fields.update(changes)
    return EventStream(
        x=np.array(fields["x"], np.uint16),
        y=np.array(fields["y"], np.uint16),
        t=np.array(fields["t"], np.int64),
        p=np.array(fields["p"], np.int8),
        width=events.width,
        height=events.height,
        label=None if fields["label"] is None else np.array(fields["label"], np.uint8),
    )


def add_noise_events(
    events: EventStream, rng: np.random.Generator, num_noise: int, t_window: tuple[int, int] | None = None
) -> EventStream:
    """Add ``num_noise`` events uniform over the sensor, with times uniform in ``t_window = [t0, t1)`` µs
    (default: the events' span ``[t_min, t_max + 1)``), random polarity, label 3; merged in time order."""
    if int(num_noise) != num_noise or num_noise < 0:
        raise ValueError(f"num_noise must be a non-negative integer, got {num_noise}")
    t0, t1 = _window_of(events, t_window)
    n = int(num_noise)
    noise = EventStream(
        x=rng.integers(0, events.width, n).astype(np.uint16),
        y=rng.integers(0, events.height, n).astype(np.uint16),
        t=rng.integers(t0, t1, n).astype(np.int64),
        p=np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8),
        width=events.width,
        height=events.height,
        label=None if events.label is None else np.full(n, NOISE_LABEL, np.uint8),
    )
    return _sorted(EventStream.concatenate([_copy(events), noise]))


def jitter_positions(events: EventStream, rng: np.random.Generator, max_px: int) -> EventStream:
    """Move each event by independent integer offsets in ``[-max_px, max_px]`` along x and y, clipped to the
    sensor."""
    if int(max_px) != max_px or max_px < 0:
        raise ValueError(f"max_px must be a non-negative integer, got {max_px}")
    n = len(events)
    x = np.clip(events.x.astype(np.int64) + rng.integers(-max_px, max_px + 1, n), 0, events.width - 1)
    y = np.clip(events.y.astype(np.int64) + rng.integers(-max_px, max_px + 1, n), 0, events.height - 1)
    return _copy(events, x=x, y=y)


def jitter_times(
    events: EventStream, rng: np.random.Generator, max_us: int, t_window: tuple[int, int] | None = None
) -> EventStream:
    """Shift each timestamp by an integer in ``[-max_us, max_us]`` µs, clipped to ``[t0, t1 - 1]`` of the
    window (default: the events' own span), then re-sort by time (stable)."""
    if int(max_us) != max_us or max_us < 0:
        raise ValueError(f"max_us must be a non-negative integer, got {max_us}")
    if not len(events):
        return _copy(events)
    t0, t1 = _window_of(events, t_window)
    t = np.clip(events.t + rng.integers(-max_us, max_us + 1, len(events)), t0, t1 - 1)
    return _sorted(_copy(events, t=t))


def swap_polarities(events: EventStream, rng: np.random.Generator, prob: float) -> EventStream:
    """Flip the polarity of each event independently with probability ``prob``."""
    prob = _check_prob("prob", prob)
    swap = rng.random(len(events)) < prob
    return _copy(events, p=np.where(swap, -events.p, events.p))


def flip_polarity(events: EventStream, rng: np.random.Generator, prob: float) -> EventStream:
    """With probability ``prob`` flip the polarity of *all* events of the window (one draw)."""
    prob = _check_prob("prob", prob)
    flip = rng.random() < prob
    return _copy(events, p=-events.p if flip else events.p)


def drop_events(events: EventStream, rng: np.random.Generator, prob: float) -> EventStream:
    """Remove each event independently with probability ``prob``."""
    prob = _check_prob("prob", prob)
    keep = rng.random(len(events)) >= prob
    return _copy(events[keep])


def jitter_window_us(
    window_us: int, rng: np.random.Generator, scale_range: tuple[float, float] = (0.8, 1.25)
) -> int:
    """Window-length (speed) jitter for the window sampler: ``round(window_us * s)`` µs, ``s`` log-uniform in
    ``scale_range`` (so 0.8 and 1.25 are equally likely), at least 1 µs."""
    lo, hi = float(scale_range[0]), float(scale_range[1])
    if not 0 < lo <= hi:
        raise ValueError(f"scale_range must satisfy 0 < low <= high, got {scale_range}")
    scale = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    return max(round(int(window_us) * scale), 1)


@dataclass(frozen=True)
class EventAugmentation:
    """A composable set of raw-event augmentations; all off by default.

    Applied in this order by :meth:`apply`: dropout → per-event polarity swaps → window polarity flip →
    position jitter → time jitter → noise events (noise is added last, so it is not jittered or dropped).

    The geometric options (``rotate_deg``, ``tilt_deg``, ``mirror_prob``: :attr:`geometric`) are *not*
    applied by :meth:`apply`: they move the targets too, so the dataset that builds an item applies them to
    the raw window first (before :meth:`apply`) and to its GT
    (:class:`~ev2hands.data.SyntheticEventsDataset`).

    Attributes:
        noise_fraction: expected noise events per (remaining) real event; the count is Poisson distributed
            (the official Ev2Hands-S code adds K/32, i.e. 1/32 per point).
        noise_rate_hz_per_pixel: additional sensor-style background rate: Poisson with mean
            ``rate * width * height * window_s``.
        position_jitter_px: max |Δx|, |Δy| in pixels (uniform integers, clipped to the sensor).
        time_jitter_us: max |Δt| in µs (uniform integers, clipped to the window).
        polarity_swap_prob: per-event polarity flip probability.
        polarity_flip_prob: probability to flip all polarities of the window.
        dropout_prob: per-event removal probability.
        window_scale_range: ``(low, high)`` factor for :func:`jitter_window_us` (used by window samplers via
            :meth:`window_us`), or ``None``.
        rotate_deg: camera roll about the optical axis, uniform in ``±rotate_deg`` degrees (0: off).
        tilt_deg: camera pitch and yaw, each uniform in ``±tilt_deg`` degrees (0: off).
        mirror_prob: probability of a horizontal mirror that swaps the hands (0: off).
    """

    noise_fraction: float = 0.0
    noise_rate_hz_per_pixel: float = 0.0
    position_jitter_px: int = 0
    time_jitter_us: int = 0
    polarity_swap_prob: float = 0.0
    polarity_flip_prob: float = 0.0
    dropout_prob: float = 0.0
    window_scale_range: tuple[float, float] | None = None
    rotate_deg: float = 0.0
    tilt_deg: float = 0.0
    mirror_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("polarity_swap_prob", "polarity_flip_prob", "dropout_prob"):
            _check_prob(name, getattr(self, name))
        for name in ("noise_fraction", "noise_rate_hz_per_pixel", "position_jitter_px", "time_jitter_us"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        GeometricAugmentation(self.rotate_deg, self.tilt_deg, self.mirror_prob)  # checks the ranges

    @property
    def geometric(self) -> GeometricAugmentation | None:
        """The camera rotation / mirror part, or ``None`` when all three options are 0."""
        geometric = GeometricAugmentation(self.rotate_deg, self.tilt_deg, self.mirror_prob)
        return geometric if geometric.enabled else None

    def window_us(self, window_us: int, rng: np.random.Generator) -> int:
        """The (jittered) window length a sampler should use; unchanged without ``window_scale_range``."""
        if self.window_scale_range is None:
            return int(window_us)
        return jitter_window_us(window_us, rng, self.window_scale_range)

    def apply(
        self, events: EventStream, rng: np.random.Generator, t_window: tuple[int, int] | None = None
    ) -> EventStream:
        """Augmented copy of ``events`` (time-sorted). ``t_window = (t0, t1)`` µs bounds noise and time jitter
        (default: the events' span); it is required for noise on an empty window."""
        out = _copy(events)
        if self.dropout_prob > 0:
            out = drop_events(out, rng, self.dropout_prob)
        if self.polarity_swap_prob > 0:
            out = swap_polarities(out, rng, self.polarity_swap_prob)
        if self.polarity_flip_prob > 0:
            out = flip_polarity(out, rng, self.polarity_flip_prob)
        if self.position_jitter_px > 0:
            out = jitter_positions(out, rng, int(self.position_jitter_px))
        if self.time_jitter_us > 0 and len(out):
            out = jitter_times(out, rng, int(self.time_jitter_us), t_window or _window_of(events, None))
        if self.noise_fraction > 0 or self.noise_rate_hz_per_pixel > 0:
            t0, t1 = _window_of(events, t_window)
            mean = self.noise_fraction * len(out) + (
                self.noise_rate_hz_per_pixel * events.width * events.height * (t1 - t0) * 1e-6
            )
            out = add_noise_events(out, rng, int(rng.poisson(mean)), (t0, t1))
        return out
