"""Event streams in, event clouds out: readers, windows, representations, augmentations."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

from .stream import EventStream

_EXPORTS = {
    "read_events": "readers",
    "iter_event_chunks": "readers",
    "write_events": "readers",
    "read_ev2hands_r": "readers",
    "iter_windows": "windows",
    "window_bounds": "windows",
    "count_window_bounds": "windows",
    "Window": "windows",
    "event_cloud": "representations",
    "raw_points": "representations",
    "event_clouds": "representations",
    "EventClouds": "representations",
    "EventAugmentation": "augment",
    "GeometricAugmentation": "geometric",
    "GeometricTransform": "geometric",
    "warp_events": "geometric",
    "lnes": "representations",
}

__all__ = ["EventStream", *sorted(_EXPORTS)]

__getattr__ = lazy_exports(__name__, _EXPORTS)
