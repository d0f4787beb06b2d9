"""Hand model (MANO layer, embedded stand-in, real-MANO loader), joint orders and hand geometry."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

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
    "HandParamSpace": "mirror",
    "mirror_axis_angle": "mirror",
    "mirror_hand_params": "mirror",
    "rotate_hand_params": "mirror",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
