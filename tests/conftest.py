"""Shared test configuration."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")

REPO_ROOT = Path(__file__).resolve().parents[1]
# Real recordings live next to the checkout (../shared/real_events); tests skip cleanly without them.
REAL_EVENTS_DIR = Path(
    os.environ.get("EV2HANDS_REAL_EVENTS_DIR", REPO_ROOT.parent / "shared" / "real_events")
)


@pytest.fixture(scope="session")
def real_events_dir() -> Path:
    """Folder of the shared real recordings; skips the test when absent."""
    if not REAL_EVENTS_DIR.is_dir():
        pytest.skip(f"real recordings not found at {REAL_EVENTS_DIR}")
    return REAL_EVENTS_DIR
