"""Content summary of a shard: what ``verify="quick"`` compares when a dataset is opened.

Written by the generator into each shard record (and so the manifest's ``shards[i].summary``) from the very
file that is renamed into place; recomputed by :mod:`ev2hands.data.verify` on open. It covers what opening a
dataset reads anyway (so checking it costs little more than indexing):

* ``sha256``: one sha256 per dataset (name, dtype, shape and bytes) for every dataset under ``sequences/``
  and ``camera/`` and for ``events/t``, ``gt/t`` and ``gt/present``, plus ``attrs`` (the root attributes
  ``split`` and ``format_version``) — a one-byte change in ``sequences/event_offset`` or ``camera/K`` is
  caught and named;
* ``num_events``, ``num_gt``.

The whole-file ``sha256`` (``verify="full"``) covers everything else.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

__all__ = ["SUMMARY_VERSION", "content_summary"]

SUMMARY_VERSION = 1


def _hash_array(digest: Any, name: str, arr: np.ndarray) -> None:
    arr = np.ascontiguousarray(arr)
    digest.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
    digest.update(arr.tobytes())


def _small_datasets(f: Any) -> list[str]:
    import h5py

    names: list[str] = []
    for group in ("sequences", "camera"):
        if group in f:
            f[group].visititems(
                lambda name, obj, g=group: (
                    names.append(f"{g}/{name}") if isinstance(obj, h5py.Dataset) else None
                )
            )
    return sorted(names)


def _sha(arr: np.ndarray, name: str) -> str:
    digest = hashlib.sha256()
    _hash_array(digest, name, arr)
    return digest.hexdigest()


def content_summary(f: Any, arrays: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Summary of an open ``h5py.File`` shard: ``{"version", "sha256": {dataset name (or "attrs"): hex},
    "num_events", "num_gt"}`` (datasets in the module docstring), so a mismatch names the dataset.

    ``arrays`` may hold ``events/t``, ``gt/t``, ``gt/present`` already read (they are not read again).
    """
    arrays = dict(arrays or {})
    for name in ("events/t", "gt/t", "gt/present"):
        if name not in arrays:
            arrays[name] = f[name][:]
    hashes = {name: _sha(np.asarray(f[name][()]), name) for name in _small_datasets(f)}
    hashes["events/t"] = _sha(np.asarray(arrays["events/t"], dtype="<i8"), "events/t")
    hashes["gt/t"] = _sha(np.asarray(arrays["gt/t"], dtype="<i8"), "gt/t")
    hashes["gt/present"] = _sha(np.asarray(arrays["gt/present"], dtype=bool), "gt/present")
    attrs = "|".join(f"{key}={f.attrs.get(key)!s}" for key in ("split", "format_version"))
    hashes["attrs"] = hashlib.sha256(attrs.encode()).hexdigest()
    return {
        "version": SUMMARY_VERSION,
        "sha256": hashes,
        "num_events": len(arrays["events/t"]),
        "num_gt": len(arrays["gt/t"]),
    }
