"""``build_report(dir)``: aggregate the runs of a run or multirun directory into ``<dir>/report/``.

Writes (each file atomically): ``report.md`` (tables + image links), ``report.html`` (one self-contained
page, images inlined as base64), ``ablation.csv`` (one row per experiment, its seeds aggregated),
``runs.csv`` (one row per run), ``comparisons.csv`` (Welch tests: the paper's claims, every row against the
full model), ``per_action.csv`` and the PNGs ``ablation_table.png``, ``per_action_table.png``,
``r_pck.png``, ``rr_pck.png`` (mean over seeds per experiment), ``training_curves.png``.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev2hands.predict.outputs import atomic_file

from .aggregate import (
    COMPARISON_COLUMNS,
    FULL_MODEL_ROW,
    METRICS,
    SIGNIFICANCE_LEVEL,
    SUMMARY_COLUMNS,
    claim_table,
    group_runs,
    summary_table,
    vs_reference_table,
)
from .figures import mean_pck_figure, table_figure, training_figure
from .paper import ACTION_LABELS
from .runs import Run, find_runs
from .tables import (
    ABLATION_COLUMNS,
    ablation_table,
    format_value,
    mean_pck_curves,
    pck_curves,
    per_action_table,
)

__all__ = ["ReportOutputs", "build_report", "report_data"]

_ABLATION_SHOWN = (
    ("run", "run"), ("seed", "seed"), ("paper_row", "paper row"), ("r_auc", "R-AUC ↑"),
    ("rr_auc", "RR-AUC ↑"), ("coll_pct", "Coll% ↓"), ("paper_r_auc", "paper R-AUC"),
    ("paper_rr_auc", "paper RR-AUC"), ("paper_coll_pct", "paper Coll%"), ("mpjpe_mm", "MPJPE mm"),
)  # fmt: skip
_METRIC_LABELS = {
    "r_auc": "R-AUC ↑", "rr_auc": "RR-AUC ↑", "mpjpe_mm": "MPJPE mm ↓", "coll_pct": "Coll% ↓",
    "seg_miou": "seg mIoU ↑",
}  # fmt: skip
_DIGITS = {"r_auc": 3, "rr_auc": 3, "mpjpe_mm": 1, "coll_pct": 2, "seg_miou": 3}
#: The mark of a cell that differs from the full model's beyond the seed spread.
MARK = "*"


@dataclass
class ReportOutputs:
    """Paths written by :func:`build_report` and the tables behind them (``ablation``: one row per run;
    ``summary``: one row per experiment, as ``ablation.csv``; ``claims`` and ``vs_full``: Welch tests)."""

    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    ablation: list[dict[str, Any]] = field(default_factory=list)
    summary: list[dict[str, Any]] = field(default_factory=list)
    claims: list[dict[str, Any]] = field(default_factory=list)
    vs_full: list[dict[str, Any]] = field(default_factory=list)
    per_action: list[dict[str, Any]] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    runs: list[Run] = field(default_factory=list)


def report_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Everything the report shows, without writing: ``runs``, ``ablation`` rows (one per run),
    ``experiments`` (the runs grouped over seeds), ``summary`` rows (one per experiment, ``ablation.csv``),
    ``claims`` and ``vs_full`` (Welch tests), ``actions``, ``per_action`` rows, ``r_pck`` / ``rr_pck``
    curves per run and ``r_pck_mean`` / ``rr_pck_mean`` per experiment (used by the dashboard notebook)."""
    runs = find_runs(path)
    actions, per_action = per_action_table(runs)
    ablation = ablation_table(runs)
    experiments = group_runs(runs, ablation)
    summary = summary_table(experiments)
    return {
        "runs": runs,
        "ablation": ablation,
        "experiments": experiments,
        "summary": summary,
        "claims": claim_table(summary),
        "vs_full": vs_reference_table(summary),
        "actions": actions,
        "per_action": per_action,
        "r_pck": pck_curves(runs, "relative"),
        "rr_pck": pck_curves(runs, "right_relative"),
        "r_pck_mean": mean_pck_curves(experiments, "relative"),
        "rr_pck_mean": mean_pck_curves(experiments, "right_relative"),
    }


def _mean_ci(row: dict[str, Any], metric: str) -> str:
    mean, ci = row[f"{metric}_mean"], row[f"{metric}_ci95"]
    d = _DIGITS[metric]
    if isinstance(mean, float) and math.isnan(mean):
        return "–"
    text = format_value(mean, d) if math.isnan(ci) else f"{mean:.{d}f} ± {ci:.{d}f}"
    return text + (f" {MARK}" if metric in row["differs_from_full"].split() else "")


def _summary_cells(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["experiment", "n", "paper row", *(_METRIC_LABELS[m] for m in METRICS)]
    header += ["paper R-AUC", "paper RR-AUC", "paper Coll%"]
    cells = []
    for r in rows:
        ref = " (ref.)" if r.get("_reference") else ""
        cells.append(
            [r["experiment"], str(r["n"]), r["paper_row"] + ref, *(_mean_ci(r, m) for m in METRICS)]
            + [format_value(r[k], 2) for k in ("paper_r_auc", "paper_rr_auc", "paper_coll_pct")]
        )
    return header, cells


def _p_text(p: float) -> str:
    if isinstance(p, float) and math.isnan(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _claim_cells(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["claim", "metric", "rows (a vs b)", "ours a − b", "paper a − b", "p (Welch)", "verdict"]
    cells = []
    for r in rows:
        d = _DIGITS[r["metric"]]
        cells.append([
            r["comparison"], _METRIC_LABELS[r["metric"]], f"{r['a']} vs {r['b']}",
            format_value(r.get("diff", math.nan), d), format_value(r.get("paper_diff", math.nan), 2),
            _p_text(r.get("p", math.nan)), r["verdict"],
        ])  # fmt: skip
    return header, cells


def _vs_full_cells(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["experiment", *(f"{_METRIC_LABELS[m]} Δ (p)" for m in METRICS)]
    by_row: dict[str, dict[str, dict[str, Any]]] = {}
    for r in rows:
        by_row.setdefault(r["a"], {})[r["metric"]] = r
    cells = []
    for name, per_metric in by_row.items():
        line = [name]
        for m in METRICS:
            r = per_metric[m]
            if math.isnan(r["diff"]):
                line.append("–")
                continue
            mark = f" {MARK}" if r["exceeds_spread"] else ""
            line.append(f"{r['diff']:+.{_DIGITS[m]}f} ({_p_text(r['p'])}){mark}")
        cells.append(line)
    return header, cells


def _ablation_cells(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = [label for _, label in _ABLATION_SHOWN]
    digits = {"coll_pct": 2, "paper_coll_pct": 2, "mpjpe_mm": 1, "paper_r_auc": 2, "paper_rr_auc": 2}
    cells = [[format_value(r[k], digits.get(k, 3)) for k, _ in _ABLATION_SHOWN] for r in rows]
    return header, cells


def _per_action_cells(actions: list[str], rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    header = ["run"]
    for a in actions:
        label = ACTION_LABELS.get(a, a)
        header += [f"{label} R", f"{label} RR"]
    cells = [
        [r["run"]] + [format_value(r[f"{a}/{k}"], 2) for a in actions for k in ("r_auc", "rr_auc")]
        for r in rows
    ]
    return header, cells


def _md_table(header: list[str], cells: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in cells]
    return "\n".join(lines)


def _html_table(header: list[str], cells: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in cells)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _csv_text(columns: list[str], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if isinstance(r.get(c), float) and r[c] != r[c] else r.get(c, "") for c in columns])
    return buf.getvalue()


def build_report(
    path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None
) -> ReportOutputs:
    """Build the report of the run or multirun directory ``path`` into ``out_dir`` (default
    ``<path>/report``). Raises ``ValueError`` naming the folder when it holds no run."""
    path = Path(path)
    data = report_data(path)
    out = ReportOutputs(Path(out_dir) if out_dir else path / "report", runs=data["runs"])
    out.ablation, out.actions, out.per_action = data["ablation"], data["actions"], data["per_action"]
    out.summary, out.claims, out.vs_full = data["summary"], data["claims"], data["vs_full"]
    out.out_dir.mkdir(parents=True, exist_ok=True)

    sm_header, sm_cells = _summary_cells(out.summary)
    cl_header, cl_cells = _claim_cells(out.claims)
    vs_header, vs_cells = _vs_full_cells(out.vs_full)
    ab_header, ab_cells = _ablation_cells(out.ablation)
    pa_header, pa_cells = _per_action_cells(out.actions, out.per_action)
    images = {
        "ablation_table.png": table_figure(
            sm_header, sm_cells, "Ablation over seeds (mean ± 95 % CI; * differs from the full model)"
        ),
        "per_action_table.png": table_figure(
            pa_header, pa_cells, "Per action (paper Table 1 form): R-AUC / RR-AUC"
        ),
        "r_pck.png": mean_pck_figure(
            data["r_pck_mean"], "R-PCK (each hand relative to its wrist), mean over seeds"
        ),
        "rr_pck.png": mean_pck_figure(
            data["rr_pck_mean"], "RR-PCK (relative to the right wrist), mean over seeds"
        ),
        "training_curves.png": training_figure(out.runs),
    }
    for name, png in images.items():
        out.files[name] = atomic_file(out.out_dir / name, lambda tmp, png=png: tmp.write_bytes(png))
    pa_columns = ["run"] + [f"{a}/{k}" for a in out.actions for k in ("r_auc", "rr_auc", "frames")]
    texts = {
        "ablation.csv": _csv_text(list(SUMMARY_COLUMNS), out.summary),
        "runs.csv": _csv_text(list(ABLATION_COLUMNS), out.ablation),
        "comparisons.csv": _csv_text(list(COMPARISON_COLUMNS), out.claims + out.vs_full),
        "per_action.csv": _csv_text(pa_columns, out.per_action),
    }
    seeds_note = (
        "Over seeds: runs that differ only in their seed are one experiment (same name, switches and "
        "overrides); each cell is the mean ± the 95 % half-width of Student's t over its n seeds (n = 1: the "
        f"value alone, no spread). {MARK} marks a metric that differs from the full model's row "
        f"({FULL_MODEL_ROW}, ref.) beyond the seed spread: two-sided Welch t-test, p < {SIGNIFICANCE_LEVEL}. "
        "The claims are the paper's Table 3 comparisons, a − b with a the row the paper finds better: "
        "'holds' / 'reversed' when the difference exceeds the seed spread in / against the claimed "
        "direction, else 'within the seed spread'."
    )
    notes = (
        "R-AUC / RR-AUC: area under the PCK curve over 0–100 mm (official normalisation: trapezoid / 101, a "
        "perfect score is 0.985 with the strict <); Coll%: collision percentage of the predicted meshes. "
        "Paper figures: "
        "Table 3 (Ev2Hands-S) for synthetic runs, Table 4 (Ev2Hands-R) for real / fine-tuned runs, matched "
        "by the run's switches; Table 1 is the paper's Ev2Hands row on Ev2Hands-R (our per-action rows use "
        "each run's own test set, synthetic actions for synthetic runs)."
    )
    grouped = {id(run) for row in out.summary for run in row["_group"].runs}
    untested = [r for r in out.runs if id(r) not in grouped]

    def run_line(r: Run) -> str:
        return f"* `{r.name}` — {r.path} ({r.dataset}){'' if id(r) in grouped else ': no test metrics'}"

    runs_md = "\n".join(run_line(r) for r in out.runs)
    md = [
        f"# Experiment report: {path.name}",
        "",
        f"{len(out.runs)} run(s) in {len(out.summary)} experiment(s)"
        + (f", {len(untested)} without test metrics (left out of the experiments):" if untested else ":"),
        "",
        runs_md,
        "",
        "## Ablation over seeds",
        "",
        _md_table(sm_header, sm_cells),
        "",
        "![ablation](ablation_table.png)",
        "",
        seeds_note,
        "",
        "## The paper's claims",
        "",
        _md_table(cl_header, cl_cells) if cl_cells else "No Table 3 rows.",
        "",
        "## Against the full model",
        "",
        _md_table(vs_header, vs_cells) if vs_cells else f"No {FULL_MODEL_ROW} row.",
        "",
        "## Runs",
        "",
        _md_table(ab_header, ab_cells),
        "",
        "## Per action",
        "",
        _md_table(pa_header, pa_cells),
        "",
        "## PCK curves (mean over seeds, ±1 std band)",
        "",
        "![R-PCK](r_pck.png) ![RR-PCK](rr_pck.png)",
        "",
        "## Training curves",
        "",
        "![training](training_curves.png)",
        "",
        notes,
        "",
    ]
    texts["report.md"] = "\n".join(md)

    def img(name: str) -> str:
        b64 = base64.b64encode(images[name]).decode("ascii")
        return f'<img alt="{name}" src="data:image/png;base64,{b64}">'

    def table_or(header: list[str], cells: list[list[str]], empty: str) -> str:
        return _html_table(header, cells) if cells else f"<p>{html.escape(empty)}</p>"

    runs_html = "".join(
        f"<li><code>{html.escape(r.name)}</code> — {html.escape(str(r.path))} ({r.dataset})"
        f"{'' if id(r) in grouped else ': no test metrics'}</li>"
        for r in out.runs
    )
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>Experiment report: {html.escape(path.name)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;}} table{{border-collapse:collapse;
font-size:13px;margin:1em 0;}} td,th{{border:1px solid #ccc;padding:3px 6px;text-align:center;}}
th{{background:#eee;}} img{{max-width:100%;}}</style></head><body>
<h1>Experiment report: {html.escape(path.name)}</h1>
<p>{len(out.runs)} run(s) in {len(out.summary)} experiment(s):</p>
<ul>{runs_html}</ul>
<h2>Ablation over seeds</h2>{_html_table(sm_header, sm_cells)}
<p>{html.escape(seeds_note)}</p>
<h2>The paper's claims</h2>{table_or(cl_header, cl_cells, "No Table 3 rows.")}
<h2>Against the full model</h2>{table_or(vs_header, vs_cells, f"No {FULL_MODEL_ROW} row.")}
<h2>Runs</h2>{_html_table(ab_header, ab_cells)}
<h2>Per action</h2>{_html_table(pa_header, pa_cells)}
<h2>PCK curves (mean over seeds, ±1 std band)</h2>{img("r_pck.png")}{img("rr_pck.png")}
<h2>Training curves</h2>{img("training_curves.png")}
<p>{html.escape(notes)}</p>
</body></html>
"""
    texts["report.html"] = page
    for name, text in texts.items():
        out.files[name] = atomic_file(
            out.out_dir / name, lambda tmp, text=text: tmp.write_text(text, encoding="utf-8")
        )
    return out
