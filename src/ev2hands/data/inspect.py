"""Summaries of a DataModule: split sizes and the shapes of its first batches."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["describe_batch", "describe_datamodule"]


def describe_batch(batch: dict[str, Any]) -> dict[str, str]:
    """``{key: "dtype (shape)"}`` for tensors, ``"list[n]"`` for metadata lists."""
    out: dict[str, str] = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            out[key] = f"{str(value.dtype).removeprefix('torch.')} {tuple(value.shape)}"
        elif isinstance(value, list | tuple):
            out[key] = f"list[{len(value)}]"
        else:
            out[key] = type(value).__name__
    return out


def describe_datamodule(datamodule: Any, num_batches: int = 1, stage: str = "fit") -> dict[str, Any]:
    """Set up ``datamodule`` and return the size of each split and the layout of ``num_batches`` batches."""
    datamodule.prepare_data()
    datamodule.setup(stage)
    summary: dict[str, Any] = {"splits": {}, "batches": []}
    loaders = {"train": datamodule.train_dataloader, "val": datamodule.val_dataloader}
    for split, make_loader in loaders.items():
        loader = make_loader()
        if not hasattr(loader, "dataset"):  # a split with no data (an empty list, which Lightning skips)
            summary["splits"][split] = 0
            continue
        summary["splits"][split] = len(loader.dataset)
        if split == "train":
            for index, batch in enumerate(loader):
                if index >= num_batches:
                    break
                summary["batches"].append(describe_batch(batch))
    return summary
