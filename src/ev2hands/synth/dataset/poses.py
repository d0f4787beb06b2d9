"""How many distinct hand poses a generated dataset holds, counted from its written shards.

Definition (``docs/generate.md``, "Distinct poses"): the poses are the **training targets**: per sequence,
the windows of ``count`` consecutive events every ``stride`` events (the quickstart's windowing: 2,048 /
512) and, as their targets, the last GT sample at or before each window's end (as
``ev2hands.data.synthetic`` reads them); ``count=None`` takes every ``step_ms``-th GT sample instead. Each
present hand gives its **root-relative joints** ``J − J_wrist`` (21 × 3, metres, camera frame, so the global
rotation counts, as in the RR metrics). Two hand poses are *distinct* when their mean per-joint distance
exceeds ``eps_mm``. The count is the size of the greedy ``eps`` cover, left and right hands counted
separately and summed: the targets are visited in file order and one is a new pose when it is more than
``eps`` from every pose counted so far.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["distinct_pose_count", "greedy_cover_size", "root_relative_poses"]


def greedy_cover_size(poses: np.ndarray, eps_m: float) -> int:
    """Size of the greedy ``eps_m`` cover of ``poses (N, 21, 3)`` under the mean per-joint distance (m)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (21, 3):
        raise ValueError(f"poses: expected shape (N, 21, 3), got {poses.shape}")
    centres = np.empty_like(poses)
    count = 0
    for pose in poses:
        if count:
            dist = np.linalg.norm(centres[:count] - pose, axis=-1).mean(axis=-1)
            if dist.min() <= eps_m:
                continue
        centres[count] = pose
        count += 1
    return count


def root_relative_poses(
    root: str | os.PathLike[str],
    split: str = "train",
    count: int | None = 2048,
    stride: int = 512,
    step_ms: int = 5,
) -> list[np.ndarray]:
    """``[left (N_l, 21, 3), right (N_r, 21, 3)]`` root-relative joints (metres) of the present hands at the
    targets of the split's windows (module docstring), shards in sorted file order."""
    import h5py

    from ev2hands._hdf5 import check_hdf5_self_contained

    files = sorted(Path(root).glob(f"{split}-*.h5"))
    if not files:
        raise ValueError(f"{root}: no {split}-*.h5 shards")
    out: list[list[np.ndarray]] = [[], []]
    for path in files:
        with h5py.File(path, "r") as f:
            check_hdf5_self_contained(f, path)
            joints = f["gt/joints"][()]
            present = f["gt/present"][()].astype(bool)
            gt_t = f["gt/t"][()]
            gt_offset = f["sequences/gt_offset"][()]
            event_offset = f["sequences/event_offset"][()]
            event_t = f["events/t"][()] if count is not None else None
        for s in range(len(gt_offset) - 1):
            g0, g1 = int(gt_offset[s]), int(gt_offset[s + 1])
            if g1 <= g0:
                continue
            if event_t is None:
                index = np.arange(g0, g1)[:: max(1, int(step_ms))]
            else:
                t = event_t[event_offset[s] : event_offset[s + 1]]
                ends = np.arange(int(count), len(t) + 1, int(stride))
                if not ends.size:
                    continue
                t_end = t[ends - 1] + 1
                index = g0 + np.clip(np.searchsorted(gt_t[g0:g1], t_end, side="right") - 1, 0, g1 - g0 - 1)
            rel = joints[index] - joints[index, :, :1]
            for hand in (0, 1):
                out[hand].append(rel[present[index, hand], hand])
    return [np.concatenate(parts) if parts else np.zeros((0, 21, 3)) for parts in out]


def distinct_pose_count(
    root: str | os.PathLike[str],
    split: str = "train",
    eps_mm: float = 20.0,
    count: int | None = 2048,
    stride: int = 512,
    step_ms: int = 5,
) -> dict[str, int]:
    """``{"left", "right", "total", "targets"}``: distinct hand poses of a split (module docstring)."""
    left, right = root_relative_poses(root, split, count, stride, step_ms)
    counts = [greedy_cover_size(p, eps_mm * 1e-3) for p in (left, right)]
    return {"left": counts[0], "right": counts[1], "total": sum(counts), "targets": len(left) + len(right)}
