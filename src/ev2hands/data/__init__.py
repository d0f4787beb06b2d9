"""Datasets and LightningDataModules over synthetic shards and real recordings."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SyntheticEventsDataset": "synthetic",
    "DatasetNotFoundError": "synthetic",
    "load_manifest": "synthetic",
    "RealEventsDataset": "real",
    "load_recording": "real",
    "SyntheticEventsDataModule": "datamodules",
    "RealEventsDataModule": "datamodules",
    "EpochSampler": "datamodules",
    "collate_event_batch": "collate",
    "IGNORE_INDEX": "targets",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
