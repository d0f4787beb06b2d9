"""Hand joint orders and converters between them.

Orders (per hand, 21 joints unless noted):

==== ====================  ==================  ======================
 idx  ours = OpenPose/       MANO-16 + tips      InterHand2.6M (per hand)
      manopth (``joints``)   (skeleton + 5 tips)
==== ====================  ==================  ======================
  0   wrist                 wrist               thumb_tip
  1   thumb_cmc             index_mcp           thumb_ip
  2   thumb_mcp             index_pip           thumb_mcp
  3   thumb_ip              index_dip           thumb_cmc
  4   thumb_tip             middle_mcp          index_tip
  5   index_mcp             middle_pip          index_dip
  6   index_pip             middle_dip          index_pip
  7   index_dip             pinky_mcp           index_mcp
  8   index_tip             pinky_pip           middle_tip
  9   middle_mcp            pinky_dip           middle_dip
 10   middle_pip            ring_mcp            middle_pip
 11   middle_dip            ring_pip            middle_mcp
 12   middle_tip            ring_dip            ring_tip
 13   ring_mcp              thumb_cmc           ring_dip
 14   ring_pip              thumb_mcp           ring_pip
 15   ring_dip              thumb_ip            ring_mcp
 16   ring_tip              thumb_tip           pinky_tip
 17   pinky_mcp             index_tip           pinky_dip
 18   pinky_pip             middle_tip          pinky_pip
 19   pinky_dip             ring_tip            pinky_mcp
 20   pinky_tip             pinky_tip           wrist
==== ====================  ==================  ======================

MANO-16 is rows 0..15 of the middle column (MANO's native skeleton order). InterHand2.6M stores both hands in
one (42,3) array: right hand 0..20, left hand 21..41. This project orders hands [left, right].
Index maps ``A_TO_B`` satisfy ``joints_B = joints_A[..., A_TO_B, :]``.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

__all__ = [
    "INTERHAND_JOINT_NAMES",
    "INTERHAND_TO_OPENPOSE",
    "MANO16_JOINT_NAMES",
    "MANO21_JOINT_NAMES",
    "MANO21_TO_OPENPOSE",
    "OPENPOSE_JOINT_NAMES",
    "OPENPOSE_PARENTS",
    "OPENPOSE_TO_INTERHAND",
    "OPENPOSE_TO_MANO21",
    "interhand42_to_pair",
    "interhand_to_openpose",
    "mano21_to_openpose",
    "openpose_to_interhand",
    "openpose_to_mano21",
    "pair_to_interhand42",
    "reorder",
]

_FINGERS = ("index", "middle", "ring", "pinky")
_PARTS = ("mcp", "pip", "dip", "tip")
_THUMB = ("thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip")

OPENPOSE_JOINT_NAMES: tuple[str, ...] = ("wrist", *_THUMB, *(f"{f}_{p}" for f in _FINGERS for p in _PARTS))
MANO16_JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    *(f"{f}_{p}" for f in ("index", "middle", "pinky", "ring") for p in _PARTS[:3]),
    *_THUMB[:3],
)
MANO21_JOINT_NAMES: tuple[str, ...] = (*MANO16_JOINT_NAMES, "thumb_tip", *(f"{f}_tip" for f in _FINGERS))
INTERHAND_JOINT_NAMES: tuple[str, ...] = (
    *_THUMB[::-1],
    *(f"{f}_{p}" for f in _FINGERS for p in _PARTS[::-1]),
    "wrist",
)
#: Parent of each joint in our (OpenPose) order; -1 for the wrist.
OPENPOSE_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)


def _index_map(source: tuple[str, ...], target: tuple[str, ...]) -> tuple[int, ...]:
    return tuple(source.index(name) for name in target)


MANO21_TO_OPENPOSE = _index_map(MANO21_JOINT_NAMES, OPENPOSE_JOINT_NAMES)
OPENPOSE_TO_MANO21 = _index_map(OPENPOSE_JOINT_NAMES, MANO21_JOINT_NAMES)
INTERHAND_TO_OPENPOSE = _index_map(INTERHAND_JOINT_NAMES, OPENPOSE_JOINT_NAMES)
OPENPOSE_TO_INTERHAND = _index_map(OPENPOSE_JOINT_NAMES, INTERHAND_JOINT_NAMES)

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def reorder(joints: ArrayT, index: tuple[int, ...], axis: int = -2) -> ArrayT:
    """Select ``joints`` (numpy or torch, joints on ``axis``) in the order ``index``."""
    n_in = joints.shape[axis]
    if n_in != len(index) or max(index) >= n_in:
        raise ValueError(
            f"joints must have {len(index)} entries on axis {axis}, got shape {tuple(joints.shape)}"
        )
    if isinstance(joints, torch.Tensor):
        return joints.index_select(axis % joints.ndim, torch.as_tensor(index, device=joints.device))
    return np.take(joints, index, axis=axis)


def mano21_to_openpose(joints: ArrayT) -> ArrayT:
    """(...,21,3) MANO-16 + tips → our OpenPose order."""
    return reorder(joints, MANO21_TO_OPENPOSE)


def openpose_to_mano21(joints: ArrayT) -> ArrayT:
    """(...,21,3) our OpenPose order → MANO-16 + tips."""
    return reorder(joints, OPENPOSE_TO_MANO21)


def interhand_to_openpose(joints: ArrayT) -> ArrayT:
    """(...,21,3) one InterHand2.6M hand → our OpenPose order."""
    return reorder(joints, INTERHAND_TO_OPENPOSE)


def openpose_to_interhand(joints: ArrayT) -> ArrayT:
    """(...,21,3) our OpenPose order → one InterHand2.6M hand."""
    return reorder(joints, OPENPOSE_TO_INTERHAND)


def interhand42_to_pair(joints42: ArrayT) -> ArrayT:
    """(...,42,D) InterHand2.6M (right 0..20, left 21..41) → (...,2,21,D) ours, hands [left, right]."""
    if joints42.shape[-2] != 42:
        raise ValueError(f"joints42 must have shape (..., 42, D), got {tuple(joints42.shape)}")
    right = interhand_to_openpose(joints42[..., :21, :])
    left = interhand_to_openpose(joints42[..., 21:, :])
    if isinstance(joints42, torch.Tensor):
        return torch.stack([left, right], dim=-3)
    return np.stack([left, right], axis=-3)


def pair_to_interhand42(pair: ArrayT) -> ArrayT:
    """(...,2,21,D) ours, hands [left, right] → (...,42,D) InterHand2.6M (right first)."""
    if pair.shape[-3:-1] != (2, 21):
        raise ValueError(f"pair must have shape (..., 2, 21, D), got {tuple(pair.shape)}")
    left = openpose_to_interhand(pair[..., 0, :, :])
    right = openpose_to_interhand(pair[..., 1, :, :])
    if isinstance(pair, torch.Tensor):
        return torch.cat([right, left], dim=-2)
    return np.concatenate([right, left], axis=-2)
