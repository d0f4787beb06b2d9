"""PCK-curve figure of a test run (matplotlib, headless)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["plot_pck_curves"]


def plot_pck_curves(
    path: str | os.PathLike[str],
    predictions: Mapping[str, np.ndarray],
    baseline_joints: np.ndarray | None = None,
    max_mm: int = 100,
) -> Path:
    """R-PCK and RR-PCK (and absolute PCK) of the model, and of the mean-pose baseline, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ev2hands.metrics import auc_from_curve, pck_curve

    thresholds = np.arange(max_mm + 1)
    modes = (("relative", "R-PCK"), ("right_relative", "RR-PCK"), ("absolute", "absolute PCK"))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    gt, present = predictions["gt_joints"], predictions["present"]
    for ax, (mode, title) in zip(axes, modes):
        curves = [("model", predictions["pred_joints"], "C0")]
        if baseline_joints is not None:
            curves.append(("mean-pose baseline", baseline_joints, "C7"))
        for label, pred, color in curves:
            curve = pck_curve(pred, gt, mode, max_mm=max_mm, present=present)
            ax.plot(thresholds, curve, color=color, label=f"{label} (AUC {auc_from_curve(curve):.3f})")
        ax.set(
            title=title, xlabel="threshold (mm)", ylabel="fraction of joints", xlim=(0, max_mm), ylim=(0, 1)
        )
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path
