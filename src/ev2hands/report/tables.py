"""The report's tables: the ablation table (paper Tables 3/4 form) and the per-action table (Table 1 form)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .paper import ACTION_LABELS, PAPER_TABLE1, paper_row
from .runs import Run

__all__ = [
    "ABLATION_COLUMNS",
    "ablation_table",
    "format_value",
    "mean_pck_curves",
    "pck_curves",
    "per_action_table",
]

ABLATION_COLUMNS = (
    "run", "seed", "dataset", "paper_table", "paper_row", "r_auc", "rr_auc", "coll_pct",
    "paper_r_auc", "paper_rr_auc", "paper_coll_pct", "mpjpe_mm", "seg_miou", "num_windows", "switches",
)  # fmt: skip


def _from_predictions(run: Run) -> dict[str, float]:
    pred = run.predictions()
    if pred is None or not len(pred["gt_joints"]):
        return {}
    from ev2hands.metrics import pose_metrics

    return pose_metrics(pred["pred_joints"], pred["gt_joints"], pred.get("present"))


def ablation_table(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """One row per run (columns :data:`ABLATION_COLUMNS`): our R-AUC, RR-AUC (0–100 mm, official AUC
    normalisation) and Coll% from ``metrics.json`` (R-/RR-AUC recomputed from ``test_predictions.npz`` when
    absent), beside the paper's figures for the row with the same switches (NaN when the paper has none)."""
    rows = []
    for run in runs:
        r_auc, rr_auc = run.metric("test/r_auc"), run.metric("test/rr_auc")
        mpjpe = run.metric("test/mpjpe_mm")
        if math.isnan(r_auc) or math.isnan(rr_auc):
            computed = _from_predictions(run)
            r_auc = computed.get("r_auc", r_auc) if math.isnan(r_auc) else r_auc
            rr_auc = computed.get("rr_auc", rr_auc) if math.isnan(rr_auc) else rr_auc
            mpjpe = computed.get("mpjpe_mm", mpjpe) if math.isnan(mpjpe) else mpjpe
        paper = paper_row(run.switches, run.dataset)
        rows.append(
            {
                "run": run.name,
                "seed": "" if run.info.get("seed") is None else str(run.info.get("seed")),
                "dataset": run.dataset,
                "paper_table": paper[0] if paper else "",
                "paper_row": paper[1] if paper else "",
                "r_auc": r_auc,
                "rr_auc": rr_auc,
                "coll_pct": run.metric("test/coll_pct"),
                "paper_r_auc": paper[2] if paper else math.nan,
                "paper_rr_auc": paper[3] if paper else math.nan,
                "paper_coll_pct": paper[4] if paper else math.nan,
                "mpjpe_mm": mpjpe,
                "seg_miou": run.metric("test/seg_miou"),
                "num_windows": run.metric("test/num_windows"),
                "switches": " ".join(f"{k}={v}" for k, v in run.switches.items()),
            }
        )
    return rows


def per_action_table(runs: Sequence[Run]) -> tuple[list[str], list[dict[str, Any]]]:
    """Table 1 form: per run, R-AUC and RR-AUC of every action in its ``test_predictions.npz`` and their
    mean over actions ("Avg.", as the paper's); plus the paper's Ev2Hands row. Returns ``(actions, rows)``
    with row keys ``run``, ``<action>/r_auc``, ``<action>/rr_auc``, ``<action>/frames``."""
    from ev2hands.metrics import per_action_metrics

    per_run = []
    actions: set[str] = set()
    for run in runs:
        pred = run.predictions()
        if pred is None or "action" not in pred or not len(pred["gt_joints"]):
            continue
        res = per_action_metrics(pred["pred_joints"], pred["gt_joints"], pred["action"], pred.get("present"))
        per_run.append((run.name, res))
        actions |= set(res)
    order = [a for a in ACTION_LABELS if a in actions and a != "avg"] + sorted(actions - set(ACTION_LABELS))
    rows = []
    for name, res in per_run:
        row: dict[str, Any] = {"run": name}
        for a in order:
            m = res.get(a, {})
            row[f"{a}/r_auc"] = m.get("r_auc", math.nan)
            row[f"{a}/rr_auc"] = m.get("rr_auc", math.nan)
            row[f"{a}/frames"] = m.get("frames", 0.0)
        for key in ("r_auc", "rr_auc"):
            vals = [row[f"{a}/{key}"] for a in order if not math.isnan(row[f"{a}/{key}"])]
            row[f"avg/{key}"] = float(np.mean(vals)) if vals else math.nan
        rows.append(row)
    paper: dict[str, Any] = {"run": "paper: Ev2Hands (Table 1, Ev2Hands-R)"}
    for a in [*order, "avg"]:
        r, rr = PAPER_TABLE1.get(a, (math.nan, math.nan))
        paper[f"{a}/r_auc"], paper[f"{a}/rr_auc"], paper[f"{a}/frames"] = r, rr, math.nan
    rows.append(paper)
    return [*order, "avg"], rows


def pck_curves(runs: Sequence[Run], mode: str, max_mm: int = 100) -> list[tuple[str, np.ndarray]]:
    """``(run name, PCK curve (max_mm+1,))`` for every run with test predictions (``mode`` as in
    :func:`ev2hands.metrics.pck_curve`)."""
    from ev2hands.metrics import pck_curve

    out = []
    for run in runs:
        pred = run.predictions()
        if pred is None or not len(pred["gt_joints"]):
            continue
        out.append(
            (run.name, pck_curve(pred["pred_joints"], pred["gt_joints"], mode, max_mm, pred.get("present")))
        )
    return out


def mean_pck_curves(
    groups: Sequence[Any], mode: str, max_mm: int = 100
) -> list[tuple[str, np.ndarray, np.ndarray, int]]:
    """Per experiment (:class:`~.aggregate.Experiment`) with test predictions: ``(label, mean PCK curve,
    standard deviation over its runs (zeros for one run), number of runs)``; the mean curve's AUC is the
    mean of the runs' AUCs."""
    out = []
    for g in groups:
        curves = [c for _, c in pck_curves(g.runs, mode, max_mm)]
        if not curves:
            continue
        stack = np.stack(curves)
        std = stack.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(stack.shape[1])
        out.append((g.label, stack.mean(axis=0), std, len(curves)))
    return out


def format_value(value: Any, digits: int = 3) -> str:
    """Numbers with ``digits`` decimals, NaN as an en dash, everything else as text."""
    if isinstance(value, (float, np.floating)):
        return "–" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)
