"""Event streams in, event clouds out: readers, windows, representations, augmentations."""

from __future__ import annotations

import importlib
from typing import Any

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
    "lnes": "representations",
}

__all__ = sorted([*_EXPORTS, "EventStream"])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
