"""``python -m ev2hands.generate``: dataset generation.

Thin entry point: the logic is in :mod:`ev2hands.synth.dataset.dataset`, previews in
:mod:`ev2hands.synth.dataset.preview`.
"""

from __future__ import annotations

__all__ = ["main"]


def main() -> None:
    """Hydra entry point (see :mod:`ev2hands.generate.cli`)."""
    from ev2hands.generate.cli import main as _main

    _main()
