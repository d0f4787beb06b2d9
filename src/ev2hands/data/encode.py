"""Turn the raw events of one window into the network input (EC, raw points or LNES)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ev2hands.events.stream import EventStream

__all__ = ["REPRESENTATIONS", "augment_window", "encode_window", "jittered_window_us"]

REPRESENTATIONS = ("ec", "raw", "lnes")


def check_representation(representation: str) -> None:
    """Raise ``ValueError`` unless ``representation`` is one of :data:`REPRESENTATIONS`."""
    if representation not in REPRESENTATIONS:
        raise ValueError(f"representation must be one of {REPRESENTATIONS}, got {representation!r}")


def encode_window(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    width: int,
    height: int,
    representation: str = "ec",
    num_points: int = 2048,
    counts: str = "raw",
    seed: int = 0,
    labels: np.ndarray | None = None,
    lnes_window_us: int = 100_000,
    t_end_us: int | None = None,
    label_rule: str = "unanimous",
) -> tuple[np.ndarray, np.ndarray | None]:
    """Encode a window's events.

    Returns:
        ``(events, point_labels)``: ``events`` float32 ``(M, 5)`` (``ec``), ``(M, 4)`` (``raw``) or
        ``(2, H, W)`` (``lnes``); ``point_labels`` int64 ``(M,)`` aligned with the points, or ``None`` when
        no ``labels`` are given or for ``lnes`` (an image has no points). ``t_end_us`` is the time the
        LNES image is taken at (default: one µs after the last event). ``label_rule`` is the EC pixel-label
        rule (``"unanimous"`` or ``"majority"``, see :func:`ev2hands.events.representations.event_clouds`).
    """
    from ev2hands.events import representations as reps

    check_representation(representation)
    point_labels = None
    if representation == "ec":
        out = reps.event_cloud(
            x,
            y,
            t,
            p,
            width,
            height,
            num_points=num_points,
            counts=counts,
            seed=seed,
            labels=labels,
            label_rule=label_rule,
        )
        events, point_labels = out if labels is not None else (out, None)
    elif representation == "raw":
        out = reps.raw_points(x, y, t, p, width, height, num_points=num_points, seed=seed, labels=labels)
        events, point_labels = out if labels is not None else (out, None)
    else:
        events = reps.lnes(x, y, t, p, width, height, window_us=lnes_window_us, t_now_us=t_end_us)
    events = np.ascontiguousarray(events, dtype=np.float32)
    if point_labels is not None:
        point_labels = np.asarray(point_labels, dtype=np.int64)
    return events, point_labels


def augment_window(
    augment: Any, stream: EventStream, rng: np.random.Generator, t_window: tuple[int, int] | None
) -> EventStream:
    """Apply a training augmentation to a window's raw events.

    ``augment`` is an :class:`ev2hands.events.augment.EventAugmentation` (its ``apply(stream, rng, t_window)``
    is used, noise and time jitter bounded by ``t_window``) or any callable ``augment(stream, rng)``. If the
    augmentation leaves no event (e.g. dropout), the window's original events are kept.
    """
    out = augment.apply(stream, rng, t_window=t_window) if hasattr(augment, "apply") else augment(stream, rng)
    return out if len(out) else stream


def jittered_window_us(augment: Any, window_us: int, rng: np.random.Generator) -> int:
    """Window length (µs) after the augmentation's speed jitter (``EventAugmentation.window_us``), if any."""
    if augment is not None and hasattr(augment, "window_us"):
        return int(augment.window_us(window_us, rng))
    return int(window_us)
