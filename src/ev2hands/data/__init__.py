"""Datasets and LightningDataModules over synthetic shards and real recordings."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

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

__getattr__ = lazy_exports(__name__, _EXPORTS)
