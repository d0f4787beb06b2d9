"""Hand model (MANO layer, embedded stand-in, real-MANO loader), joint orders and hand geometry."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "load_hand_model": "layer",
    "HandModel": "layer",
    "HandOutput": "layer",
    "find_collisions": "collisions",
    "find_collisions_bruteforce": "collisions",
    "fuse_hands": "collisions",
    "fuse_meshes": "collisions",
    "CollisionStats": "penetration",
    "standin_params": "standin",
    "closed_faces": "standin",
    "write_standin_pickle": "standin",
    "collision_percentage": "penetration",
    "PenetrationLoss": "penetration",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
