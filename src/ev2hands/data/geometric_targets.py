"""The targets of a geometrically augmented window: GT moved by the same camera rotation / mirror as its
events (:mod:`ev2hands.events.geometric`).

Conventions of :mod:`ev2hands.data.targets`: metres, camera frame, hands ordered [left, right], absent hands
all zero. The math is in :mod:`ev2hands.hands.mirror` and docs/data.md ("Geometric augmentation").
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ev2hands.events.geometric import GeometricTransform
from ev2hands.hands.mirror import (
    MIRROR_X,
    HandParamSpace,
    mirror_hand_params,
    rotate_about_camera,
)

__all__ = ["hand_param_spaces", "transform_targets"]

MANO_PARAM_KEYS = ("global_orient", "hand_pose", "betas", "transl")


@functools.lru_cache(maxsize=8)
def _spaces(name: str, num_pca_comps: int, flat_hand_mean: bool, mano_dir: str | None) -> tuple:
    from ev2hands.hands.layer import STANDIN, load_hand_model

    model_path = STANDIN if name.startswith("standin") else mano_dir
    models = [
        load_hand_model(side, model_path, num_pca_comps=num_pca_comps, flat_hand_mean=flat_hand_mean)
        for side in ("left", "right")
    ]
    return tuple(HandParamSpace.from_model(model) for model in models)


def hand_param_spaces(hand_model: Mapping[str, Any], where: str = "manifest") -> tuple[HandParamSpace, ...]:
    """``(left, right)`` parameter spaces of the hand model a dataset's GT was made with.

    ``hand_model``: the manifest's ``hand_model`` (``name``, ``num_pca_comps``, ``flat_hand_mean``). The
    embedded stand-in is built in; genuine MANO (``name: mano``) needs ``EV2HANDS_MANO_DIR``.
    """
    name = str(hand_model.get("name", "standin-v1"))
    mano_dir = None
    if not name.startswith("standin"):
        mano_dir = os.environ.get("EV2HANDS_MANO_DIR")
        if name != "mano" or not mano_dir:
            raise ValueError(
                f"{where}: field 'hand_model.name' is {name!r}; moving and mirroring its MANO parameters "
                "needs that model (for 'mano': set EV2HANDS_MANO_DIR to the folder of MANO_LEFT.pkl / "
                "MANO_RIGHT.pkl), or switch the geometric augmentation off "
                "(augment.rotate_deg/tilt_deg/mirror_prob = 0)"
            )
    return _spaces(
        name, int(hand_model.get("num_pca_comps", 6)), bool(hand_model.get("flat_hand_mean", False)), mano_dir
    )


def transform_targets(
    hands: Mapping[str, np.ndarray],
    present: np.ndarray,
    transform: GeometricTransform,
    spaces: tuple[HandParamSpace, ...],
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """GT of the window seen through ``transform``.

    Args:
        hands: per-hand float arrays with a leading hand axis: ``joints (2,21,3)`` and, when present, the MANO
            parameters ``global_orient (2,3)``, ``hand_pose (2,P)``, ``betas (2,10)``, ``transl (2,3)``
            (absent hands zero).
        present: ``(2,)`` bool.
        transform: the drawn camera rotation (applied first) and mirror.
        spaces: ``(left, right)`` :class:`~ev2hands.hands.mirror.HandParamSpace`.

    Returns:
        ``(hands', present')`` float32 copies: joints ``A J``; ``global_orient``/``transl`` rotated about the
        camera centre (MANO's root-joint pivot handled); with the mirror, joints reflected, parameters
        converted to the other hand and the two hands (and ``present``) swapped. Absent hands stay zero.
    """
    present = np.asarray(present, dtype=bool)
    out = {key: np.array(value, dtype=np.float64, copy=True) for key, value in hands.items()}
    has_mano = all(key in out for key in MANO_PARAM_KEYS)
    rows = np.flatnonzero(present)
    rotation = transform.rotation
    out["joints"][rows] = out["joints"][rows] @ rotation.T
    if has_mano and len(rows):
        roots = np.stack([spaces[h].root_joint(out["betas"][h]) for h in rows])
        out["global_orient"][rows], out["transl"][rows] = rotate_about_camera(
            out["global_orient"][rows], out["transl"][rows], roots, rotation
        )
    if transform.mirror:
        out["joints"][rows] = out["joints"][rows] @ MIRROR_X
        if has_mano:
            for h in rows:
                mirrored = mirror_hand_params(
                    *(out[key][h] for key in MANO_PARAM_KEYS), source=spaces[h], target=spaces[1 - h]
                )
                for key in MANO_PARAM_KEYS:
                    out[key][h] = getattr(mirrored, key)
        out = {key: value[::-1] for key, value in out.items()}
        present = present[::-1]
    return {key: np.ascontiguousarray(value, dtype=np.float32) for key, value in out.items()}, present.copy()
