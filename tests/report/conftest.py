"""A fake multirun directory in the layout training runs write (docs/report.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest


def _switches(rep: str, att: str, seg: str, ial: str, ft: str) -> dict[str, str]:
    return {"representation": rep, "attention": att, "seg": seg, "ial": ial, "finetune": ft}


SWEEP = {
    "0_ablation_ec": _switches("ec", "none", "none", "disabled", "none"),
    "1_ablation_seg": _switches("ec", "feature_wise", "supervised", "disabled", "none"),
    "2_finetune_real": _switches("ec", "feature_wise", "supervised", "enabled", "real"),
}
ACTIONS = np.array(["palm_wave", "clap", "occlusion"])


def predictions(seed: int, offset_mm: float, n: int = 60) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(-0.1, 0.1, (n, 2, 21, 3)) + np.array([0, 0, 0.5])
    pred = gt + rng.normal(0, offset_mm / 1000, gt.shape)
    return {
        "pred_joints": pred.astype(np.float32),
        "gt_joints": gt.astype(np.float32),
        "present": np.ones((n, 2), bool),
        "t_end_us": np.arange(n, dtype=np.int64) * 1000,
        "action": ACTIONS[np.arange(n) % 3],
    }


def write_run(run_dir: Path, name: str, switches: dict, k: int, with_metrics: bool = True) -> None:
    run_dir.mkdir(parents=True)
    target = (
        "ev2hands.data.RealEventsDataModule"
        if switches["finetune"] == "real"
        else "ev2hands.data.SyntheticEventsDataModule"
    )
    (run_dir / "run_info.json").write_text(
        json.dumps({"name": name, "switches": switches, "data": {"target": target}})
    )
    if with_metrics:
        metrics = {
            "test/r_auc": 0.5 + 0.1 * k,
            "test/rr_auc": 0.4 + 0.1 * k,
            "test/coll_pct": 9.0 - k,
            "test/mpjpe_mm": 30.0 - k,
            "test/seg_miou": None,
        }
        (run_dir / "metrics.json").write_text(json.dumps(metrics))
    (run_dir / "csv").mkdir()
    lines = ["step,epoch,train/loss,val/r_auc"]
    for s in range(10):
        lines.append(f"{s * 10},{s // 5},{2.0 / (s + 1) + k:.4f},")
        if s % 5 == 4:
            lines.append(f"{s * 10},{s // 5},,{0.3 + 0.02 * s:.3f}")
    (run_dir / "csv" / "metrics.csv").write_text("\n".join(lines) + "\n")
    np.savez(run_dir / "test_predictions.npz", **predictions(k, 10.0 + 10 * k))


def make_sweep(base: Path) -> Path:
    root = base / "multirun" / "2026-12-16" / "07-00-00"
    for k, (dirname, switches) in enumerate(SWEEP.items()):
        write_run(root / dirname, dirname.split("_", 1)[1], switches, k, with_metrics=k != 1)
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


@pytest.fixture
def sweep(tmp_path) -> Path:
    """A fresh fake sweep (for tests that change it)."""
    return make_sweep(tmp_path)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One report built on a fake sweep, shared by the read-only tests."""
    from ev2hands.report import build_report

    return build_report(make_sweep(tmp_path_factory.mktemp("sweep")))


# A multi-seed study sweep: 2 presets x 3 seeds with known test metrics (r_auc, rr_auc, mpjpe_mm,
# coll_pct, seg_miou per seed).
STUDY = {
    "ablation_seg": (
        _switches("ec", "feature_wise", "supervised", "disabled", "none"),
        {
            "r_auc": (0.70, 0.71, 0.72),
            "rr_auc": (0.51, 0.53, 0.55),
            "mpjpe_mm": (30.5, 31.5, 29.5),
            "coll_pct": (6.0, 6.2, 6.4),
            "seg_miou": (0.40, 0.42, 0.41),
        },
    ),
    "ablation_ial": (
        _switches("ec", "feature_wise", "supervised", "enabled", "none"),
        {
            "r_auc": (0.60, 0.62, 0.64),
            "rr_auc": (0.50, 0.52, 0.54),
            "mpjpe_mm": (30.0, 31.0, 32.0),
            "coll_pct": (2.0, 2.5, 3.0),
            "seg_miou": (0.40, 0.41, 0.42),
        },
    ),
}


def write_study_run(
    run_dir: Path, name: str, switches: dict, seed: int, metrics: dict, extra_overrides=()
) -> None:
    """One run directory as training/run.py writes it (run_info.json, metrics.json, .hydra/, csv/,
    test_predictions.npz); the predictions' error grows with the run's MPJPE."""
    (run_dir / ".hydra").mkdir(parents=True)
    overrides = [f"+experiment={name}", f"seed={seed}", "scale=cpu_study", *extra_overrides]
    (run_dir / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (run_dir / ".hydra" / "config.yaml").write_text(f"name: {name}\nseed: {seed}\n")
    info = {
        "name": name,
        "switches": switches,
        "seed": seed,
        "data": {"target": "ev2hands.data.SyntheticEventsDataModule", "root": "data/synthetic/quick"},
    }
    (run_dir / "run_info.json").write_text(json.dumps(info))
    values = {f"test/{k}": v for k, v in metrics.items()}
    values["test/num_windows"] = 60.0
    (run_dir / "metrics.json").write_text(json.dumps(values))
    (run_dir / "csv").mkdir()
    (run_dir / "csv" / "metrics.csv").write_text("step,train/loss\n0,2.0\n10,1.0\n")
    np.savez(run_dir / "test_predictions.npz", **predictions(seed, metrics["mpjpe_mm"] / 2))


def make_study_sweep(base: Path, seeds=(0, 1, 2), values=STUDY) -> Path:
    """The sweep ``-m '+experiment=ablation_seg,ablation_ial' seed=...`` (jobs numbered preset-major)."""
    root = base / "study"
    num = 0
    for name, (switches, metrics) in values.items():
        for i, seed in enumerate(seeds):
            run_metrics = {k: v[i] for k, v in metrics.items()}
            write_study_run(root / f"{num}_{name}", name, switches, seed, run_metrics)
            num += 1
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root
