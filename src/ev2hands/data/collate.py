"""Batching of dataset items (synthetic and real, with or without MANO / segmentation targets)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from .targets import IGNORE_INDEX, MANO_KEYS

__all__ = ["collate_event_batch"]

#: Tensors an item may lack, and the value that fills them (masked by ``has_mano`` / ``has_seg``).
FILL_VALUES: dict[str, float | int] = {"point_labels": IGNORE_INDEX, **{key: 0.0 for key in MANO_KEYS}}
#: Scalars batched as int64 tensors ``(B,)``.
INT_KEYS = ("t_end_us", "index")
#: Flags batched as bool tensors ``(B,)``; an item without the flag counts as ``False``.
FLAG_KEYS = ("has_mano", "has_seg")


def collate_event_batch(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of items into a batch.

    * Tensors are stacked to ``(B, ...)``; all items must agree in shape (``ValueError`` naming the key).
    * Missing hands need nothing special: their rows are zero and ``present (B, 2)`` is False.
    * MANO parameters / ``point_labels`` absent from some items (real data) are filled with 0 /
      :data:`~ev2hands.data.targets.IGNORE_INDEX`, and ``has_mano`` / ``has_seg`` ``(B,)`` bool say which
      rows are real targets. Keys absent from every item stay absent.
    * ``t_end_us`` and ``index`` become int64 ``(B,)``; other metadata (shard, sequence, action, recording,
      subject, ...) stay lists (``None`` where an item lacks the key).
    """
    if not items:
        raise ValueError("collate_event_batch needs at least one item")
    keys: list[str] = []
    for item in items:
        keys.extend(k for k in item if k not in keys)
    batch: dict[str, Any] = {}
    for key in keys:
        values = [item.get(key) for item in items]
        if key in FLAG_KEYS:
            batch[key] = torch.tensor([bool(v) for v in values], dtype=torch.bool)
        elif key in INT_KEYS and all(v is not None for v in values):
            batch[key] = torch.tensor([int(v) for v in values], dtype=torch.int64)
        elif any(isinstance(v, torch.Tensor) for v in values):
            batch[key] = _stack(key, values)
        else:
            batch[key] = list(values)
    for key in FLAG_KEYS:
        batch.setdefault(key, torch.zeros(len(items), dtype=torch.bool))
    return batch


def _stack(key: str, values: list[Any]) -> torch.Tensor:
    template = next(v for v in values if isinstance(v, torch.Tensor))
    if any(v is None for v in values):
        if key not in FILL_VALUES:
            raise ValueError(f"collate: key '{key}' is missing from some items and has no fill value")
        values = [torch.full_like(template, FILL_VALUES[key]) if v is None else v for v in values]
    shapes = {tuple(v.shape) for v in values}
    if len(shapes) > 1:
        raise ValueError(f"collate: key '{key}' has different shapes across items: {sorted(shapes)}")
    return torch.stack(values)
