"""The shipped pretrained model: a weights-only ev2hands checkpoint in the package (``MODEL_CARD.md``).

:func:`pretrained_checkpoint` is the default of ``python -m ev2hands.predict`` and ``python -m
ev2hands.evaluate`` when no ``ckpt_path`` is given; ``python -m ev2hands.export_pretrained CKPT`` writes it
(see ``docs/pretrained.md``).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["MODEL_CARD", "MODEL_FILE", "checkpoint_label", "pretrained_checkpoint"]

#: File name of the shipped weights, next to this module.
MODEL_FILE = "model.pt"
#: File name of its model card, next to this module.
MODEL_CARD = "MODEL_CARD.md"


def pretrained_checkpoint() -> Path:
    """Path of the shipped pretrained checkpoint (weights only: ``torch.load(path, weights_only=True)``).

    Raises:
        FileNotFoundError: the package was installed without it (naming the expected path).
    """
    path = Path(__file__).resolve().with_name(MODEL_FILE)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the shipped pretrained model is missing from this installation; give ckpt_path=... "
            "or reinstall ev2hands (python -m ev2hands.export_pretrained CKPT writes it)"
        )
    return path


def checkpoint_label(path: str | os.PathLike[str]) -> str:
    """``<path> (sha256 <first 12 hex digits>)``, saying so when it is the shipped model (what the CLIs
    print); just the path when it is not a file."""
    path = Path(path)
    if not path.is_file():
        return str(path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    shipped = path.resolve() == Path(__file__).resolve().with_name(MODEL_FILE)
    return f"{path} ({'the shipped pretrained model, ' if shipped else ''}sha256 {digest})"
