"""The report over a multi-seed sweep: seeds aggregated per preset, Welch tests, marks, mean PCK curves."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy.stats import ttest_ind

from ev2hands.metrics import pck_curve
from ev2hands.report import build_report
from ev2hands.report.aggregate import seed_stats, welch_test
from ev2hands.report.build import report_data

from .conftest import STUDY, make_study_sweep, predictions, write_study_run

T_975_DF2 = 4.302652729749464  # Student t quantile 0.975 with 2 degrees of freedom (tables: 4.303)


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return build_report(make_study_sweep(tmp_path_factory.mktemp("study")))


def test_ablation_csv_one_row_per_preset_with_mean_std_ci95(study) -> None:
    rows = _csv(study.files["ablation.csv"])
    assert [r["experiment"] for r in rows] == ["ablation_seg", "ablation_ial"]  # the paper's row order
    seg, ial = rows
    assert seg["n"] == ial["n"] == "3" and ial["seeds"] == "0 1 2"
    assert ial["runs"] == "3_ablation_ial 4_ablation_ial 5_ablation_ial"
    for metric in ("r_auc", "rr_auc", "mpjpe_mm", "coll_pct", "seg_miou"):
        for col in ("mean", "std", "ci95"):
            assert f"{metric}_{col}" in rows[0]
    assert float(ial["r_auc_mean"]) == pytest.approx(0.62, abs=1e-12)
    assert float(ial["r_auc_std"]) == pytest.approx(0.02, abs=1e-12)
    assert float(ial["r_auc_ci95"]) == pytest.approx(T_975_DF2 * 0.02 / math.sqrt(3), abs=1e-12)
    assert float(ial["mpjpe_mm_mean"]) == pytest.approx(31.0)
    assert float(ial["mpjpe_mm_std"]) == pytest.approx(1.0)
    assert float(seg["coll_pct_mean"]) == pytest.approx(6.2)
    assert float(seg["coll_pct_std"]) == pytest.approx(0.2)
    assert float(seg["coll_pct_ci95"]) == pytest.approx(T_975_DF2 * 0.2 / math.sqrt(3), abs=1e-12)
    assert float(seg["seg_miou_mean"]) == pytest.approx(0.41)
    assert float(seg["seg_miou_std"]) == pytest.approx(0.01)
    assert (seg["paper_row"], float(seg["paper_r_auc"])) == ("EC+Attention+L_seg", 0.75)
    assert (ial["paper_row"], float(ial["paper_coll_pct"])) == ("EC+Attention+L_seg+IAL", 6.69)


def test_differences_beyond_the_seed_spread_are_marked(study) -> None:
    seg, ial = _csv(study.files["ablation.csv"])
    # against the full model: R-AUC (0.71 vs 0.62) and Coll% (6.2 vs 2.5) differ; RR-AUC, MPJPE, mIoU do not
    assert seg["differs_from_full"] == "r_auc coll_pct" and ial["differs_from_full"] == ""
    vs = {r["metric"]: r for r in _csv(study.files["comparisons.csv"]) if r["comparison"] == "vs full model"}
    for metric, exceeds in (
        ("r_auc", True), ("rr_auc", False), ("mpjpe_mm", False), ("coll_pct", True), ("seg_miou", False)
    ):  # fmt: skip
        a = STUDY["ablation_seg"][1][metric]
        b = STUDY["ablation_ial"][1][metric]
        assert vs[metric]["exceeds_spread"] == str(exceeds), metric
        assert float(vs[metric]["diff"]) == pytest.approx(np.mean(a) - np.mean(b), abs=1e-12)
        ref = ttest_ind(a, b, equal_var=False)
        assert float(vs[metric]["p"]) == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-12), metric
    md = study.files["report.md"].read_text()
    assert "| ablation_seg | 3 | EC+Attention+L_seg | 0.710 ± 0.025 * | 0.530 ± 0.050 |" in md
    assert "6.20 ± 0.50 *" in md and "EC+Attention+L_seg+IAL (ref.)" in md
    assert "0.620 ± 0.050 |" in md  # the reference row carries no mark


def test_paper_claims(study) -> None:
    claims = [r for r in _csv(study.files["comparisons.csv"]) if r["comparison"] != "vs full model"]
    by = {(r["comparison"], r["metric"]): r for r in claims}
    ial = by[("IAL lowers Coll%", "coll_pct")]
    assert ial["verdict"] == "holds" and ial["better"] == "ablation_ial" and ial["exceeds_spread"] == "True"
    assert float(ial["diff"]) == pytest.approx(2.5 - 6.2) and float(ial["paper_diff"]) == pytest.approx(-1.7)
    assert by[("+L_seg", "r_auc")]["verdict"] == "n/a (row missing: EC+Attention)"
    assert by[("EC > raw", "rr_auc")]["verdict"] == "n/a (row missing: Event Cloud (EC) and Raw events)"
    md = study.files["report.md"].read_text()
    assert "| IAL lowers Coll% | Coll% ↓ | ablation_ial vs ablation_seg | -3.70 | -1.70 |" in md


def test_a_reversed_claim_and_a_difference_within_the_spread(tmp_path) -> None:
    values = {name: (sw, dict(m)) for name, (sw, m) in STUDY.items()}
    values["ablation_seg"][1]["coll_pct"], values["ablation_ial"][1]["coll_pct"] = (
        STUDY["ablation_ial"][1]["coll_pct"],
        STUDY["ablation_seg"][1]["coll_pct"],
    )
    data = report_data(make_study_sweep(tmp_path, values=values))
    claim = next(r for r in data["claims"] if r["comparison"] == "IAL lowers Coll%")
    assert claim["verdict"] == "reversed" and claim["better"] == "ablation_seg"
    values["ablation_ial"][1]["coll_pct"] = (2.0, 2.6, 3.1)  # now on top of the other row's 2.0-3.0
    values["ablation_seg"][1]["coll_pct"] = STUDY["ablation_ial"][1]["coll_pct"]
    data = report_data(make_study_sweep(tmp_path / "b", values=values))
    claim = next(r for r in data["claims"] if r["comparison"] == "IAL lowers Coll%")
    assert claim["verdict"] == "within the seed spread" and claim["p"] > 0.05


def test_one_seed_per_preset_keeps_one_row_per_run(tmp_path) -> None:
    out = build_report(make_study_sweep(tmp_path, seeds=(0,)))
    rows = _csv(out.files["ablation.csv"])
    assert [(r["experiment"], r["n"]) for r in rows] == [("ablation_seg", "1"), ("ablation_ial", "1")]
    for r in rows:
        assert all(r[f"{m}_std"] == "" and r[f"{m}_ci95"] == "" for m in ("r_auc", "coll_pct", "seg_miou"))
    assert float(rows[0]["r_auc_mean"]) == 0.70 and float(rows[1]["coll_pct_mean"]) == 2.0
    assert rows[0]["differs_from_full"] == ""  # no spread, no mark
    claim = next(r for r in out.claims if r["comparison"] == "IAL lowers Coll%")
    assert claim["verdict"] == "n/a (fewer than 2 seeds)" and claim["diff"] == pytest.approx(-4.0)
    md = out.files["report.md"].read_text()
    assert "| ablation_seg | 1 | EC+Attention+L_seg | 0.700 | 0.510 |" in md


def test_runs_differing_in_more_than_the_seed_are_other_experiments(tmp_path) -> None:
    root = make_study_sweep(tmp_path)
    sw, m = STUDY["ablation_seg"]
    write_study_run(root / "6_ablation_seg", "ablation_seg", sw, 0, {k: v[0] for k, v in m.items()},
                    extra_overrides=["loss.weights.seg=2"])  # fmt: skip
    data = report_data(root)
    assert [(r["experiment"], r["n"]) for r in data["summary"]] == [
        ("ablation_seg", 3), ("ablation_seg [loss.weights.seg=2]", 1), ("ablation_ial", 3)
    ]  # fmt: skip
    assert [r["seed"] for r in data["ablation"]] == ["0", "1", "2", "0", "1", "2", "0"]


def test_pck_curves_are_the_mean_over_seeds(study) -> None:
    data = report_data(study.out_dir.parent)
    curves = {label: (mean, std, n) for label, mean, std, n in data["r_pck_mean"]}
    assert sorted(curves) == ["ablation_ial", "ablation_seg"]
    mean, std, n = curves["ablation_ial"]
    per_seed = []
    for seed, mpjpe in zip((0, 1, 2), STUDY["ablation_ial"][1]["mpjpe_mm"]):
        p = predictions(seed, mpjpe / 2)
        per_seed.append(pck_curve(p["pred_joints"], p["gt_joints"], "relative", 100, p["present"]))
    assert n == 3
    np.testing.assert_allclose(mean, np.mean(per_seed, axis=0), atol=1e-12)
    np.testing.assert_allclose(std, np.std(per_seed, axis=0, ddof=1), atol=1e-12)
    assert std.max() > 0


def test_seed_stats_and_welch_edge_cases() -> None:
    mean, std, ci, k = seed_stats([0.5])
    assert (mean, k) == (0.5, 1) and math.isnan(std) and math.isnan(ci)
    mean, std, ci, k = seed_stats([1.0, math.nan, 3.0])
    assert (mean, k) == (2.0, 2) and std == pytest.approx(math.sqrt(2))
    assert ci == pytest.approx(12.706204736174696 * math.sqrt(2) / math.sqrt(2))  # t(0.975, 1)
    assert all(math.isnan(x) for x in seed_stats([])[:3])
    assert math.isnan(welch_test([1.0], [2.0, 3.0])["p"])
    assert welch_test([1.0, 1.0], [2.0, 2.0])["p"] == 0.0 and welch_test([1.0, 1.0], [1.0, 1.0])["p"] == 1.0


def test_a_run_without_test_metrics_is_left_out_of_its_experiment(tmp_path) -> None:
    root = make_study_sweep(tmp_path)
    crashed = root / "6_ablation_seg"
    crashed.mkdir()
    info = {"name": "ablation_seg", "switches": STUDY["ablation_seg"][0], "seed": 3}
    (crashed / "run_info.json").write_text(json.dumps(info))
    out = build_report(root)
    rows = {r["experiment"]: r for r in _csv(out.files["ablation.csv"])}
    assert rows["ablation_seg"]["n"] == "3" and rows["ablation_seg"]["seeds"] == "0 1 2"
    assert float(rows["ablation_seg"]["r_auc_std"]) == pytest.approx(0.01)
    md = out.files["report.md"].read_text()
    assert "7 run(s) in 2 experiment(s), 1 without test metrics" in md
    assert f"{crashed} (synthetic): no test metrics" in md


@pytest.mark.parametrize(
    "text, match",
    [("{a: 1}\n", "a list of override strings"), ("- [nested]\n", "a list of override strings"),
     ("- a: [\n", "not readable YAML"), ("[" * 5000 + "]" * 5000, "not readable YAML")],
)  # fmt: skip
def test_a_bad_overrides_file_is_named(tmp_path, text, match) -> None:
    root = make_study_sweep(tmp_path, seeds=(0,))
    bad = root / "0_ablation_seg" / ".hydra" / "overrides.yaml"
    bad.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        build_report(root)
    assert str(bad) in str(info.value)


def test_a_metric_missing_in_a_row_is_not_measured(tmp_path) -> None:
    values = {name: (sw, dict(m)) for name, (sw, m) in STUDY.items()}
    values["ablation_seg"][1]["coll_pct"] = (None, None, None)
    data = report_data(make_study_sweep(tmp_path, values=values))
    claim = next(r for r in data["claims"] if r["comparison"] == "IAL lowers Coll%")
    assert claim["verdict"] == "n/a (not measured)" and not claim["exceeds_spread"]
    seg = data["summary"][0]
    assert seg["experiment"] == "ablation_seg" and math.isnan(seg["coll_pct_mean"])
    assert seg["differs_from_full"] == "r_auc"
