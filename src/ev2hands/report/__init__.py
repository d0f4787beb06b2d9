"""Experiment report: run discovery, paper-form tables, seeds aggregated per experiment with Welch tests,
PCK and training curves (docs/report.md)."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "Run": "runs",
    "find_runs": "runs",
    "load_run": "runs",
    "ablation_table": "tables",
    "per_action_table": "tables",
    "pck_curves": "tables",
    "mean_pck_curves": "tables",
    "Experiment": "aggregate",
    "group_runs": "aggregate",
    "seed_stats": "aggregate",
    "welch_test": "aggregate",
    "summary_table": "aggregate",
    "claim_table": "aggregate",
    "build_report": "build",
    "report_data": "build",
    "ReportOutputs": "build",
    "PAPER_TABLE1": "paper",
    "PAPER_TABLE3": "paper",
    "PAPER_TABLE4": "paper",
    "paper_row": "paper",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
