"""Seeds aggregated per preset: the study table (``ablation.csv``), Welch tests between its rows and the
paper's claims (``docs/report.md``, "Over seeds").

Runs are one *experiment* when they differ only in their seed: the same run name (the preset's), dataset
and switches, and the same command-line overrides once the seed and the keys that do not change what is
trained (:data:`IGNORED_OVERRIDES`, ``hydra.*``) are left out. A metric's mean, standard deviation
(``ddof=1``) and 95 % half-width (Student t, ``n - 1`` degrees of freedom) use the runs where it is known;
with fewer than 2 values the standard deviation and the half-width are NaN (empty in the CSV): one seed
says nothing about the spread.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .paper import PAPER_TABLE3
from .runs import Run

__all__ = [
    "CLAIMS",
    "FULL_MODEL_ROW",
    "HIGHER_IS_BETTER",
    "METRICS",
    "SIGNIFICANCE_LEVEL",
    "SUMMARY_COLUMNS",
    "Experiment",
    "claim_table",
    "group_runs",
    "seed_stats",
    "summary_table",
    "vs_reference_table",
    "welch_test",
]

#: The metrics aggregated over seeds (``ablation.csv`` columns ``<metric>_mean|_std|_ci95``).
METRICS = ("r_auc", "rr_auc", "mpjpe_mm", "coll_pct", "seg_miou")
HIGHER_IS_BETTER = {"r_auc": True, "rr_auc": True, "mpjpe_mm": False, "coll_pct": False, "seg_miou": True}
#: Two-sided Welch t-test level at which a difference "exceeds the seed spread".
SIGNIFICANCE_LEVEL = 0.05
#: The paper row every other synthetic row is compared with.
FULL_MODEL_ROW = "EC+Attention+L_seg+IAL"
#: Override keys that do not change what a run trains (left out when grouping seeds).
IGNORED_OVERRIDES = frozenset(
    {"seed", "experiment", "trainer", "logger", "callbacks", "data.root", "data.num_workers",
     "trainer.enable_progress_bar", "trainer.max_time"}
)  # fmt: skip
#: The largest ``.hydra/overrides.yaml`` read (bytes).
MAX_OVERRIDES_BYTES = 1 << 20
#: The paper's Table 3 claims: (claim, better row, worse row, metrics), rows by Table 3 label.
CLAIMS: tuple[tuple[str, str, str, tuple[str, ...]], ...] = (
    ("EC > raw", "Event Cloud (EC)", "Raw events", ("r_auc", "rr_auc")),
    ("raw > LNES", "Raw events", "LNES", ("r_auc", "rr_auc")),
    ("+Att", "EC+Attention", "Event Cloud (EC)", ("r_auc", "rr_auc")),
    ("+L_seg", "EC+Attention+L_seg", "EC+Attention", ("r_auc", "rr_auc")),
    ("IAL lowers Coll%", FULL_MODEL_ROW, "EC+Attention+L_seg", ("coll_pct",)),
)
_PAPER_METRIC_INDEX = {"r_auc": 1, "rr_auc": 2, "coll_pct": 3}

SUMMARY_COLUMNS = (
    "experiment", "n", "dataset", "paper_table", "paper_row",
    *(f"{m}_{s}" for m in METRICS for s in ("mean", "std", "ci95")),
    "paper_r_auc", "paper_rr_auc", "paper_coll_pct", "differs_from_full", "seeds", "runs", "switches",
)  # fmt: skip
COMPARISON_COLUMNS = (
    "comparison", "metric", "better", "worse", "a", "b", "a_mean", "b_mean", "diff", "paper_diff",
    "t", "df", "p", "exceeds_spread", "verdict",
)  # fmt: skip


@dataclass
class Experiment:
    """The runs of one preset (or one set of overrides) that differ only in their seed."""

    label: str
    name: str
    dataset: str
    switches: dict[str, str]
    runs: list[Run] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)  # their per-run ablation rows

    def values(self, metric: str) -> np.ndarray:
        """The finite values of ``metric`` over the runs (seed order)."""
        v = np.asarray([float(r[metric]) for r in self.rows], np.float64)
        return v[np.isfinite(v)]


def _task_overrides(run: Run) -> list[str]:
    """``.hydra/overrides.yaml`` (Hydra's command-line overrides) as strings; [] when absent. Safe YAML
    of at most :data:`MAX_OVERRIDES_BYTES`, a list of strings, else ``ValueError`` naming the file."""
    path = Path(run.path) / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return []
    import yaml

    try:
        if path.stat().st_size > MAX_OVERRIDES_BYTES:
            raise ValueError(f"larger than {MAX_OVERRIDES_BYTES} bytes")
        data = yaml.safe_load(path.read_text())
    except (OSError, ValueError, RecursionError, yaml.YAMLError) as err:
        raise ValueError(f"{path}: not readable YAML ({err})") from err
    if data is None:
        return []
    if not isinstance(data, list) or not all(isinstance(x, str) for x in data):
        raise ValueError(f"{path}: expected a list of override strings")
    return data


def _grouping_overrides(run: Run) -> frozenset[str]:
    out = set()
    for item in _task_overrides(run):
        key = item.split("=", 1)[0].lstrip("+~")
        if key in IGNORED_OVERRIDES or key.startswith("hydra") or key.startswith("experiment"):
            continue
        out.add(item.lstrip("+~") if "=" in item else item)
    return frozenset(out)


def group_runs(runs: Sequence[Run], rows: Sequence[dict[str, Any]]) -> list[Experiment]:
    """Group ``runs`` (with their per-run ``rows`` from :func:`~.tables.ablation_table`) by experiment, in
    the order each experiment first appears; runs without any test metric (not tested, or crashed) are left
    out. The label is the run name, followed by the overrides that set it apart when some overrides differ
    across the sweep."""
    tested = [
        (run, row) for run, row in zip(runs, rows) if any(math.isfinite(float(row[m])) for m in METRICS)
    ]
    overrides = [_grouping_overrides(run) for run, _ in tested]
    common = frozenset.intersection(*overrides) if overrides else frozenset()
    groups: dict[tuple[Any, ...], Experiment] = {}
    for (run, row), ov in zip(tested, overrides):
        extra = sorted(ov - common)
        key = (run.name, run.dataset, tuple(sorted(run.switches.items())), tuple(extra))
        if key not in groups:
            label = run.name + (f" [{' '.join(extra)}]" if extra else "")
            groups[key] = Experiment(label, run.name, run.dataset, dict(run.switches))
        groups[key].runs.append(run)
        groups[key].rows.append(row)
    out = list(groups.values())
    labels = [g.label for g in out]
    for g in out:  # same name and overrides, other switches (set by a config file): show the switches
        if labels.count(g.label) > 1:
            g.label += " {" + " ".join(f"{k}={v}" for k, v in g.switches.items()) + "}"
    return out


def seed_stats(values: Sequence[float]) -> tuple[float, float, float, int]:
    """``(mean, std, ci95, k)`` over the finite ``values``: sample standard deviation (``ddof=1``) and the
    Student-t 95 % half-width ``t(0.975, k-1) · std / √k``; std and ci95 are NaN for ``k < 2``, all NaN
    for ``k = 0``."""
    from scipy.stats import t as student_t

    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    k = int(v.size)
    if k == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(v.mean())
    if k < 2:
        return mean, math.nan, math.nan, k
    std = float(v.std(ddof=1))
    return mean, std, float(student_t.ppf(0.975, k - 1) * std / math.sqrt(k)), k


def welch_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Two-sided Welch t-test of ``mean(a) - mean(b)``: ``diff``, ``t``, ``df`` (Welch–Satterthwaite), ``p``.
    ``t``/``df``/``p`` are NaN when either side has fewer than 2 values; two spread-free samples give
    ``p`` 0 (different means) or 1 (equal means)."""
    from scipy.stats import t as student_t

    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    diff = float(x.mean() - y.mean()) if x.size and y.size else math.nan
    out = {"diff": diff, "t": math.nan, "df": math.nan, "p": math.nan}
    if x.size < 2 or y.size < 2:
        return out
    va, vb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se2 = va + vb
    if se2 == 0.0:
        out.update(t=math.copysign(math.inf, diff) if diff else 0.0, df=float(x.size + y.size - 2))
        out["p"] = 0.0 if diff else 1.0
        return out
    t = diff / math.sqrt(se2)
    df = se2**2 / (va**2 / (x.size - 1) + vb**2 / (y.size - 1))
    out.update(t=float(t), df=float(df), p=float(2.0 * student_t.sf(abs(t), df)))
    return out


def _paper_rank(row: dict[str, Any]) -> tuple[int, int]:
    order = [v[0] for v in PAPER_TABLE3.values()]
    if row["paper_table"] == "Table 3" and row["paper_row"] in order:
        return 0, order.index(row["paper_row"])
    return (1, 0) if row["paper_table"] else (2, 0)


def _row_of(rows: Sequence[dict[str, Any]], paper_row: str, preferred: str) -> dict[str, Any] | None:
    """The synthetic Table 3 row labelled ``paper_row`` (the one named ``preferred`` if several)."""
    hits = [r for r in rows if r["paper_table"] == "Table 3" and r["paper_row"] == paper_row]
    named = [r for r in hits if r["experiment"] == preferred]
    return (named or hits or [None])[0]


_PRESET_OF_ROW = {
    "LNES": "ablation_lnes", "Raw events": "ablation_raw", "Event Cloud (EC)": "ablation_ec",
    "EC+Attention": "ablation_att", "EC+Attention+L_seg": "ablation_seg", FULL_MODEL_ROW: "ablation_ial",
}  # fmt: skip


def summary_table(groups: Sequence[Experiment]) -> list[dict[str, Any]]:
    """One row per experiment (:data:`SUMMARY_COLUMNS`), Table 3 rows first in the paper's order; the
    private key ``_group`` holds the :class:`Experiment`. ``differs_from_full`` lists the metrics in which a
    synthetic row differs from the full model's row beyond the seed spread (Welch p < 0.05)."""
    rows = []
    for g in groups:
        first = g.rows[0]
        row: dict[str, Any] = {
            "experiment": g.label, "n": len(g.runs), "dataset": g.dataset,
            "paper_table": first["paper_table"], "paper_row": first["paper_row"],
        }  # fmt: skip
        for m in METRICS:
            row[f"{m}_mean"], row[f"{m}_std"], row[f"{m}_ci95"], _ = seed_stats(g.values(m))
        for k in ("paper_r_auc", "paper_rr_auc", "paper_coll_pct"):
            row[k] = first[k]
        seeds = [r.info.get("seed") for r in g.runs]
        row["seeds"] = " ".join("?" if s is None else str(s) for s in seeds)
        row["runs"] = " ".join(Path(r.path).name for r in g.runs)
        row["switches"] = first["switches"]
        row["_group"] = g
        rows.append(row)
    rows.sort(key=_paper_rank)  # stable: sweep order within a rank
    full = _row_of(rows, FULL_MODEL_ROW, _PRESET_OF_ROW[FULL_MODEL_ROW])
    for row in rows:
        row["differs_from_full"] = ""
        row["_reference"] = row is full
        if full is None or row is full or row["dataset"] != "synthetic":
            continue
        hits = [
            m
            for m in METRICS
            if welch_test(row["_group"].values(m), full["_group"].values(m))["p"] < SIGNIFICANCE_LEVEL
        ]
        row["differs_from_full"] = " ".join(hits)
    return rows


def _comparison(name: str, metric: str, a: dict[str, Any], b: dict[str, Any], claimed: bool) -> dict:
    """``a`` against ``b`` on ``metric``; with ``claimed`` the paper claims ``a`` is the better one."""
    test = welch_test(a["_group"].values(metric), b["_group"].values(metric))
    higher = HIGHER_IS_BETTER[metric]
    better, worse = (a, b) if (test["diff"] > 0) == higher else (b, a)
    exceeds = test["p"] < SIGNIFICANCE_LEVEL
    if math.isnan(test["diff"]):
        verdict = "n/a (not measured)"
    elif math.isnan(test["p"]):
        verdict = "n/a (fewer than 2 seeds)"
    elif not exceeds:
        verdict = "within the seed spread"
    elif claimed:
        verdict = "holds" if better is a else "reversed"
    else:
        verdict = f"{better['experiment']} better"
    paper_diff = math.nan
    idx = _PAPER_METRIC_INDEX.get(metric)
    pa = next((v for v in PAPER_TABLE3.values() if v[0] == a["paper_row"]), None)
    pb = next((v for v in PAPER_TABLE3.values() if v[0] == b["paper_row"]), None)
    if idx is not None and pa is not None and pb is not None and a["paper_table"] == b["paper_table"]:
        paper_diff = round(float(pa[idx] - pb[idx]), 6)
    return {
        "comparison": name, "metric": metric,
        "better": better["experiment"] if not math.isnan(test["diff"]) and test["diff"] != 0 else "",
        "worse": worse["experiment"] if not math.isnan(test["diff"]) and test["diff"] != 0 else "",
        "a": a["experiment"], "b": b["experiment"],
        "a_mean": a[f"{metric}_mean"], "b_mean": b[f"{metric}_mean"], "diff": test["diff"],
        "paper_diff": paper_diff, "t": test["t"], "df": test["df"], "p": test["p"],
        "exceeds_spread": bool(exceeds), "verdict": verdict,
    }  # fmt: skip


def claim_table(summary: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claims (:data:`CLAIMS`) tested on the study's rows: per claim and metric the Welch test
    of "better row − worse row" and a verdict: ``holds`` / ``reversed`` (the difference exceeds the seed
    spread, in the claimed / the other direction), ``within the seed spread``, ``n/a (fewer than 2
    seeds)``, ``n/a (not measured)`` (the metric is missing in a row) or ``n/a (row missing: ...)``."""
    out = []
    for name, better_row, worse_row, metrics in CLAIMS:
        a = _row_of(summary, better_row, _PRESET_OF_ROW[better_row])
        b = _row_of(summary, worse_row, _PRESET_OF_ROW[worse_row])
        for metric in metrics:
            if a is None or b is None:
                missing = " and ".join(r for r, x in ((better_row, a), (worse_row, b)) if x is None)
                out.append({"comparison": name, "metric": metric, "a": better_row, "b": worse_row,
                            "exceeds_spread": False, "verdict": f"n/a (row missing: {missing})"})  # fmt: skip
                continue
            out.append(_comparison(name, metric, a, b, claimed=True))
    return out


def vs_reference_table(summary: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every other synthetic row against the full model's row, on every metric (Welch tests)."""
    full = _row_of(summary, FULL_MODEL_ROW, _PRESET_OF_ROW[FULL_MODEL_ROW])
    if full is None:
        return []
    return [
        _comparison("vs full model", m, row, full, claimed=False)
        for row in summary
        if row is not full and row["dataset"] == "synthetic"
        for m in METRICS
    ]
