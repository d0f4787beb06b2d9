"""Locations of the project's configuration and caches."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CONF_DIR", "cache_dir"]

#: Hydra config directory (top-level ``conf/`` of the checkout; editable install). Override with
#: ``EV2HANDS_CONF_DIR``.
CONF_DIR = Path(os.environ.get("EV2HANDS_CONF_DIR", Path(__file__).resolve().parents[2] / "conf"))


def cache_dir() -> Path:
    """Cache folder (``EV2HANDS_CACHE_DIR`` or ``~/.cache/ev2hands``), created on demand."""
    path = Path(os.environ.get("EV2HANDS_CACHE_DIR", Path.home() / ".cache" / "ev2hands"))
    path.mkdir(parents=True, exist_ok=True)
    return path
