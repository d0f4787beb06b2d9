"""ev2hands: 3D two-hand tracking from a single event camera."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path

__version__ = "0.1.0"
__all__ = ["__version__", "pretrained_checkpoint"]


def pretrained_checkpoint() -> Path:
    """Path of the shipped pretrained model (weights only; ``ev2hands/pretrained/MODEL_CARD.md``): the
    default checkpoint of ``python -m ev2hands.predict`` and ``python -m ev2hands.evaluate``."""
    from ev2hands.pretrained import pretrained_checkpoint as _path

    return _path()
