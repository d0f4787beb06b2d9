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
