"""The experiment report on a fake multirun directory: numbers, paper figures, images, HTML, CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from PIL import Image

from ev2hands.metrics import pck_auc, per_action_metrics
from ev2hands.report import build_report, find_runs
from ev2hands.report.__main__ import main

from .conftest import predictions


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_find_runs_in_sweep_order(sweep) -> None:
    runs = find_runs(sweep)
    assert [r.name for r in runs] == ["ablation_ec", "ablation_seg", "finetune_real"]
    assert [r.dataset for r in runs] == ["synthetic", "synthetic", "real"]
    assert find_runs(sweep / "0_ablation_ec")[0].name == "ablation_ec"  # a single run dir
    h = runs[0].history
    assert np.nansum(np.isfinite(h["val/r_auc"])) == 2 and len(h["train/loss"]) == 12


def test_ablation_table_numbers_and_paper_figures(built) -> None:
    out = built
    rows = {r["run"]: r for r in _csv(out.files["runs.csv"])}
    ec, seg, ft = rows["ablation_ec"], rows["ablation_seg"], rows["finetune_real"]
    # ours from metrics.json
    assert float(ec["r_auc"]) == 0.5 and float(ec["rr_auc"]) == 0.4 and float(ec["coll_pct"]) == 9.0
    assert float(ft["r_auc"]) == pytest.approx(0.7) and float(ft["coll_pct"]) == 7.0
    # the paper's figures beside them (Table 3 EC row; Table 4 FT row)
    assert (ec["paper_table"], ec["paper_row"]) == ("Table 3", "Event Cloud (EC)")
    assert (float(ec["paper_r_auc"]), float(ec["paper_rr_auc"]), float(ec["paper_coll_pct"])) == (
        0.66,
        0.53,
        8.39,
    )
    assert (
        ft["paper_table"] == "Table 4"
        and float(ft["paper_r_auc"]) == 0.64
        and float(ft["paper_coll_pct"]) == 5.12
    )
    assert seg["paper_row"] == "EC+Attention+L_seg" and float(seg["paper_r_auc"]) == 0.75
    # a run without metrics.json: R-/RR-AUC recomputed from its test predictions; Coll% unknown
    p = predictions(1, 20.0)
    assert float(seg["r_auc"]) == pytest.approx(
        pck_auc(p["pred_joints"], p["gt_joints"], "relative"), abs=1e-9
    )
    assert float(seg["rr_auc"]) == pytest.approx(
        pck_auc(p["pred_joints"], p["gt_joints"], "right_relative"), abs=1e-9
    )
    assert seg["coll_pct"] == ""
    # one seed per preset: ablation.csv keeps one row per run, n = 1, no spread (empty std / ci95)
    summary = {r["experiment"]: r for r in _csv(out.files["ablation.csv"])}
    assert sorted(summary) == ["ablation_ec", "ablation_seg", "finetune_real"]
    assert {r["n"] for r in summary.values()} == {"1"}
    assert float(summary["ablation_ec"]["r_auc_mean"]) == 0.5 and summary["ablation_ec"]["r_auc_std"] == ""
    assert float(summary["ablation_seg"]["r_auc_mean"]) == pytest.approx(float(seg["r_auc"]), abs=1e-12)
    assert summary["finetune_real"]["paper_table"] == "Table 4" and summary["ablation_ec"]["r_auc_ci95"] == ""


def test_per_action_table_matches_the_metrics(built) -> None:
    out = built
    assert out.actions == ["palm_wave", "clap", "occlusion", "avg"]  # paper order, then the mean
    rows = {r["run"]: r for r in _csv(out.files["per_action.csv"])}
    p = predictions(0, 10.0)
    ref = per_action_metrics(p["pred_joints"], p["gt_joints"], p["action"], p["present"])
    row = rows["ablation_ec"]
    for a in ("palm_wave", "clap", "occlusion"):
        assert float(row[f"{a}/r_auc"]) == pytest.approx(ref[a]["r_auc"], abs=1e-9)
        assert float(row[f"{a}/rr_auc"]) == pytest.approx(ref[a]["rr_auc"], abs=1e-9)
        assert float(row[f"{a}/frames"]) == 20
    assert float(row["avg/r_auc"]) == pytest.approx(np.mean([ref[a]["r_auc"] for a in ref]), abs=1e-9)
    paper = next(r for name, r in rows.items() if name.startswith("paper"))
    assert float(paper["clap/r_auc"]) == 0.65 and float(paper["avg/rr_auc"]) == 0.52
    # the worse run (larger error) has the lower AUC everywhere
    assert float(rows["finetune_real"]["avg/r_auc"]) < float(row["avg/r_auc"])


def test_images_are_non_empty_and_the_html_is_self_contained(built) -> None:
    out = built
    for name in (
        "ablation_table.png",
        "per_action_table.png",
        "r_pck.png",
        "rr_pck.png",
        "training_curves.png",
    ):
        img = np.asarray(Image.open(out.files[name]).convert("L"), np.float64)
        assert img.shape[0] > 100 and img.shape[1] > 300, name
        assert img.std() > 5, f"{name} looks blank"
    page = out.files["report.html"].read_text()
    assert page.count("data:image/png;base64,") == 3
    assert 'src="' not in page.replace('src="data:image/png;base64,', "")
    assert "ablation_ec" in page and "Event Cloud (EC)" in page
    md = out.files["report.md"].read_text()
    assert "| run | seed | paper row | R-AUC" in md and "Event Cloud (EC)" in md and "0.66" in md
    assert sorted(p.name for p in out.out_dir.iterdir()) == sorted(out.files)


def test_pck_curves_per_run(built) -> None:
    """One curve per run with predictions; the run with the smaller error has the higher curve."""
    from ev2hands.report.tables import pck_curves

    curves = pck_curves(built.runs, "relative")
    assert [n for n, _ in curves] == ["ablation_ec", "ablation_seg", "finetune_real"]
    assert curves[0][1][20] > curves[2][1][20]


def test_wandb_offline_summary_fills_missing_metrics(sweep) -> None:
    run = sweep / "1_ablation_seg"
    files = run / "wandb" / "offline-run-20261216_070000-abc" / "files"
    files.mkdir(parents=True)
    (files / "wandb-summary.json").write_text(json.dumps({"test/coll_pct": 4.25, "_runtime": 12}))
    out = build_report(sweep)
    seg = next(r for r in out.ablation if r["run"] == "ablation_seg")
    assert seg["coll_pct"] == 4.25


def test_cli_and_errors(sweep, tmp_path, capsys) -> None:
    assert main([str(sweep), "--out", str(tmp_path / "rep")]) == 0
    printed = capsys.readouterr().out
    assert "report of 3 run(s)" in printed and (tmp_path / "rep" / "report.html").is_file()
    empty = tmp_path / "nothing"
    empty.mkdir()
    assert main([str(empty)]) == 2
    assert "holds no run" in capsys.readouterr().err
    bad = sweep / "0_ablation_ec" / "metrics.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"metrics\.json"):
        build_report(sweep)
