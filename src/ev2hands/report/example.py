"""A small illustrative sweep (made-up numbers, labelled as such) for the dashboard notebook and docs.

It has the layout of a real multirun directory (``docs/report.md``) so every part of the report can be
tried without training; its metrics are synthetic and mean nothing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["write_example_sweep"]

_RUNS = (
    ("ablation_lnes", ("lnes", "none", "none", "disabled", "none"), 24.0),
    ("ablation_ec", ("ec", "none", "none", "disabled", "none"), 18.0),
    ("ablation_seg", ("ec", "feature_wise", "supervised", "disabled", "none"), 12.0),
)
_ACTIONS = np.array(["palm_wave", "dorsal_wave", "clap", "intersection"])


def write_example_sweep(path: str | os.PathLike[str], seed: int = 0, frames: int = 120) -> Path:
    """Write an example sweep ``<path>/<k>_<name>/`` (run_info.json, metrics.json, csv/metrics.csv,
    test_predictions.npz) whose predictions are GT plus Gaussian noise of a per-run size (mm)."""
    from ev2hands.metrics import pose_metrics

    root = Path(path)
    rng = np.random.default_rng(seed)
    for k, (name, sw, noise_mm) in enumerate(_RUNS):
        run = root / f"{k}_{name}"
        (run / "csv").mkdir(parents=True, exist_ok=True)
        switches = dict(zip(("representation", "attention", "seg", "ial", "finetune"), sw))
        info = {"name": name, "switches": switches, "data": {"target": "example (made-up numbers)"}}
        (run / "run_info.json").write_text(json.dumps(info, indent=1))
        gt = rng.uniform(-0.08, 0.08, (frames, 2, 21, 3)) + np.array([0.0, 0.0, 0.45])
        pred = gt + rng.normal(0.0, noise_mm / 1000.0, gt.shape)
        present = np.ones((frames, 2), bool)
        m = pose_metrics(pred, gt, present)
        metrics = {f"test/{key}": float(v) for key, v in m.items()}
        metrics["test/coll_pct"] = float(8.0 + rng.uniform(-1, 1))
        (run / "metrics.json").write_text(json.dumps(metrics, indent=1))
        lines = ["step,epoch,train/loss,val/r_auc,val/mpjpe_mm"]
        for s in range(1, 21):
            lines.append(f"{s * 50},{s // 10},{noise_mm / 10 + 3.0 / s:.4f},,")
            if s % 5 == 0:
                lines.append(
                    f"{s * 50},{s // 10},,{m['r_auc'] * (1 - 0.5 / s):.4f},{m['mpjpe_mm'] * (1 + 2 / s):.2f}"
                )
        (run / "csv" / "metrics.csv").write_text("\n".join(lines) + "\n")
        np.savez(
            run / "test_predictions.npz",
            pred_joints=pred.astype(np.float32), gt_joints=gt.astype(np.float32), present=present,
            t_end_us=np.arange(frames, dtype=np.int64) * 1000,
            action=_ACTIONS[np.arange(frames) % len(_ACTIONS)],
        )  # fmt: skip
    (root / "multirun.yaml").write_text("# example sweep written by ev2hands.report.example\n")
    return root
