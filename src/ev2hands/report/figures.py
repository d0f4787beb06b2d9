"""The report's PNGs (matplotlib, headless Agg): PCK curves, training curves and table images."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .runs import Run

__all__ = ["mean_pck_figure", "pck_figure", "table_figure", "training_figure"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    _plt().close(fig)
    return buf.getvalue()


def pck_figure(curves: Sequence[tuple[str, np.ndarray]], title: str) -> bytes:
    """PNG bytes: one PCK curve per run over 0..max_mm mm, AUC (official normalisation) in the legend."""
    return mean_pck_figure([(name, curve, np.zeros_like(curve), 1) for name, curve in curves], title)


def mean_pck_figure(curves: Sequence[tuple[str, np.ndarray, np.ndarray, int]], title: str) -> bytes:
    """PNG bytes: per experiment its mean PCK curve over seeds with a ±1 standard deviation band; the
    legend gives the number of seeds (when more than one) and the mean curve's AUC (official
    normalisation)."""
    from ev2hands.metrics import auc_from_curve

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.8, 4.6), constrained_layout=True)
    for label, mean, std, n in curves:
        x = np.arange(len(mean))
        seeds = f"n={n}, " if n > 1 else ""
        (line,) = ax.plot(x, mean, label=f"{label} ({seeds}AUC {auc_from_curve(mean):.3f})")
        if n > 1:
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.18, linewidth=0)
    if not curves:
        ax.text(0.5, 0.5, "no test_predictions.npz", ha="center", va="center", transform=ax.transAxes)
    ax.set(title=title, xlabel="threshold (mm)", ylabel="fraction of joints", ylim=(0, 1.0))
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=7, loc="lower right")
    return _png(fig)


def _series(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    h = run.history
    if key not in h:
        return np.zeros(0), np.zeros(0)
    y = h[key]
    x = h.get("step", np.arange(len(y), dtype=np.float64))
    ok = np.isfinite(y) & np.isfinite(x)
    return x[ok], y[ok]


def training_figure(
    runs: Sequence[Run], keys: Sequence[str] = ("train/loss", "val/r_auc", "val/mpjpe_mm")
) -> bytes:
    """PNG bytes: one panel per logged key (vs. step) with a line per run."""
    plt = _plt()
    fig, axes = plt.subplots(
        1, len(keys), figsize=(4.6 * len(keys), 3.8), constrained_layout=True, squeeze=False
    )
    for ax, key in zip(axes[0], keys):
        drawn = False
        for run in runs:
            x, y = _series(run, key)
            if len(x):
                ax.plot(x, y, label=run.name, marker="." if len(x) < 30 else None)
                drawn = True
        ax.set(title=key, xlabel="step")
        ax.grid(alpha=0.3)
        if drawn:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not logged", ha="center", va="center", transform=ax.transAxes)
    return _png(fig)


def table_figure(header: Sequence[str], rows: Sequence[Sequence[str]], title: str) -> bytes:
    """PNG bytes of a table (already formatted cells)."""
    plt = _plt()
    width = max(6.0, 0.95 * len(header))
    fig, ax = plt.subplots(figsize=(width, 0.6 + 0.32 * (len(rows) + 1)), constrained_layout=True)
    ax.axis("off")
    ax.set_title(title, fontsize=10)
    if rows:
        table = ax.table(
            cellText=[list(r) for r in rows], colLabels=list(header), loc="center", cellLoc="center"
        )
        table.auto_set_font_size(False)
        table.set_fontsize(7)
        table.auto_set_column_width(list(range(len(header))))
    else:
        ax.text(0.5, 0.5, "no rows", ha="center", va="center")
    return _png(fig)


def finite_or_nan(value: Any) -> float:
    """``float(value)``, NaN when it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v if math.isfinite(v) else math.nan
