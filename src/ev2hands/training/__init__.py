"""Training: the LightningModule that wires network, losses and metrics, and the train/evaluate runs."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "Ev2HandsModule": "module",
    "train": "run",
    "evaluate": "run",
    "CheckpointError": "checkpoint",
    "LoadedNetwork": "checkpoint",
    "load_network": "checkpoint",
    "save_network_checkpoint": "checkpoint",
    "read_checkpoint": "checkpoint",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
