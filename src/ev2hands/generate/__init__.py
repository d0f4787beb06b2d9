"""``python -m ev2hands.generate``: dataset generation (logic in :mod:`ev2hands.generate.dataset`)."""

from __future__ import annotations

__all__ = ["main"]


def main() -> None:
    """Hydra entry point (see :mod:`ev2hands.generate.cli`)."""
    from ev2hands.generate.cli import main as _main

    _main()
