"""``export_pretrained(..., presence=FILE)`` / ``--presence``: the shipped file carries per-hand presence
thresholds the tracker uses, and says so in the model card."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ev2hands.predict.presence import HPARAM_KEY, calibrate_presence
from ev2hands.pretrained.export import export_pretrained
from ev2hands.training.checkpoint import read_checkpoint, save_network_checkpoint


def _checkpoint(path):
    from ev2hands.model import build_network

    config = {"name": "ev2hands", "size": "small"}
    torch.manual_seed(0)
    return save_network_checkpoint(
        path, build_network(config), {"name": "ec", "num_points": 256}, None, config
    )


def test_export_stores_the_calibration_and_the_tracker_reads_it(tmp_path) -> None:
    from ev2hands.predict import Tracker

    logits = np.array([[-2.0, -1.0], [-1.0, 0.0], [3.0, 2.0], [4.0, 3.0]])
    present = np.array([[0, 0], [0, 0], [1, 1], [1, 1]], bool)
    cal = calibrate_presence(logits, present, source={"split": "val", "num_windows": 4, "data_root": "D"})
    cal_file = tmp_path / "presence_calibration.json"
    cal_file.write_text(json.dumps(cal.to_dict()))
    out = export_pretrained(
        _checkpoint(tmp_path / "src.ckpt"), tmp_path / "pkg" / "model.pt", presence=cal_file
    )
    stored = read_checkpoint(out["path"])["hyper_parameters"][HPARAM_KEY]
    assert stored["on"] == pytest.approx(list(cal.on)) and stored["rule"] == "balanced_accuracy"
    tracker = Tracker.from_checkpoint(out["path"])
    assert tracker.presence_on == pytest.approx(cal.on) and tracker.presence_off == pytest.approx(cal.off)
    assert "calibrated per hand, rule `balanced_accuracy` on 4 `val` windows" in out["card"].read_text()
    # re-exporting the calibrated file keeps its calibration without --presence
    again = export_pretrained(out["path"], tmp_path / "pkg2" / "model.pt")
    assert read_checkpoint(again["path"])["hyper_parameters"][HPARAM_KEY] == stored


def test_export_refuses_a_malformed_calibration_before_writing(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"thresholds": [0.5, 2.0], "on": [0.6, 0.6], "off": [0.4, 0.4], "rule": "x"}))
    with pytest.raises(ValueError, match=r"bad\.json\.thresholds"):
        export_pretrained(_checkpoint(tmp_path / "src.ckpt"), tmp_path / "out" / "model.pt", presence=bad)
    assert not (tmp_path / "out" / "model.pt").exists()
