"""``build_report(dir)``: aggregate the runs of a run or multirun directory into ``<dir>/report/``.

Writes (each file atomically): ``report.md`` (tables + image links), ``report.html`` (one self-contained
page, images inlined as base64), ``ablation.csv``, ``per_action.csv`` and the PNGs ``ablation_table.png``,
``per_action_table.png``, ``r_pck.png``, ``rr_pck.png``, ``training_curves.png``.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev2hands.predict.outputs import atomic_file

from .figures import pck_figure, table_figure, training_figure
from .paper import ACTION_LABELS
from .runs import Run, find_runs
from .tables import ABLATION_COLUMNS, ablation_table, format_value, pck_curves, per_action_table

__all__ = ["ReportOutputs", "build_report", "report_data"]

_ABLATION_SHOWN = (
    ("run", "run"), ("paper_row", "paper row"), ("r_auc", "R-AUC ↑"), ("rr_auc", "RR-AUC ↑"),
    ("coll_pct", "Coll% ↓"), ("paper_r_auc", "paper R-AUC"), ("paper_rr_auc", "paper RR-AUC"),
    ("paper_coll_pct", "paper Coll%"), ("mpjpe_mm", "MPJPE mm"),
)  # fmt: skip


@dataclass
class ReportOutputs:
    """Paths written by :func:`build_report` and the tables behind them."""

    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    ablation: list[dict[str, Any]] = field(default_factory=list)
    per_action: list[dict[str, Any]] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    runs: list[Run] = field(default_factory=list)


def report_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Everything the report shows, without writing: ``runs``, ``ablation`` rows, ``actions``,
    ``per_action`` rows, ``r_pck`` / ``rr_pck`` curves (used by the dashboard notebook)."""
    runs = find_runs(path)
    actions, per_action = per_action_table(runs)
    return {
        "runs": runs,
        "ablation": ablation_table(runs),
        "actions": actions,
        "per_action": per_action,
        "r_pck": pck_curves(runs, "relative"),
        "rr_pck": pck_curves(runs, "right_relative"),
    }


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
    out.out_dir.mkdir(parents=True, exist_ok=True)

    ab_header, ab_cells = _ablation_cells(out.ablation)
    pa_header, pa_cells = _per_action_cells(out.actions, out.per_action)
    images = {
        "ablation_table.png": table_figure(ab_header, ab_cells, "Ablation (paper Tables 3/4 form)"),
        "per_action_table.png": table_figure(
            pa_header, pa_cells, "Per action (paper Table 1 form): R-AUC / RR-AUC"
        ),
        "r_pck.png": pck_figure(data["r_pck"], "R-PCK (each hand relative to its wrist)"),
        "rr_pck.png": pck_figure(data["rr_pck"], "RR-PCK (relative to the right wrist)"),
        "training_curves.png": training_figure(out.runs),
    }
    for name, png in images.items():
        out.files[name] = atomic_file(out.out_dir / name, lambda tmp, png=png: tmp.write_bytes(png))
    pa_columns = ["run"] + [f"{a}/{k}" for a in out.actions for k in ("r_auc", "rr_auc", "frames")]
    texts = {
        "ablation.csv": _csv_text(list(ABLATION_COLUMNS), out.ablation),
        "per_action.csv": _csv_text(pa_columns, out.per_action),
    }
    notes = (
        "R-AUC / RR-AUC: area under the PCK curve over 0–100 mm (official normalisation: trapezoid / 101, a "
        "perfect score is 0.985 with the strict <); Coll%: collision percentage of the predicted meshes. "
        "Paper figures: "
        "Table 3 (Ev2Hands-S) for synthetic runs, Table 4 (Ev2Hands-R) for real / fine-tuned runs, matched "
        "by the run's switches; Table 1 is the paper's Ev2Hands row on Ev2Hands-R (our per-action rows use "
        "each run's own test set, synthetic actions for synthetic runs)."
    )
    runs_md = "\n".join(f"* `{r.name}` — {r.path} ({r.dataset})" for r in out.runs)
    md = [
        f"# Experiment report: {path.name}",
        "",
        f"{len(out.runs)} run(s):",
        "",
        runs_md,
        "",
        "## Ablation",
        "",
        _md_table(ab_header, ab_cells),
        "",
        "![ablation](ablation_table.png)",
        "",
        "## Per action",
        "",
        _md_table(pa_header, pa_cells),
        "",
        "## PCK curves",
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

    runs_html = "".join(
        f"<li><code>{html.escape(r.name)}</code> — {html.escape(str(r.path))} ({r.dataset})</li>"
        for r in out.runs
    )
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>Experiment report: {html.escape(path.name)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;}} table{{border-collapse:collapse;
font-size:13px;margin:1em 0;}} td,th{{border:1px solid #ccc;padding:3px 6px;text-align:center;}}
th{{background:#eee;}} img{{max-width:100%;}}</style></head><body>
<h1>Experiment report: {html.escape(path.name)}</h1>
<ul>{runs_html}</ul>
<h2>Ablation</h2>{_html_table(ab_header, ab_cells)}
<h2>Per action</h2>{_html_table(pa_header, pa_cells)}
<h2>PCK curves</h2>{img("r_pck.png")}{img("rr_pck.png")}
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
