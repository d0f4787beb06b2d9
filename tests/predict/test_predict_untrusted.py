"""``python -m ev2hands.predict`` on bad input (issue 18 §1, §6): one error line naming the file and the
field, no traceback, exit status 2 (like generate, evaluate and train)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ev2hands.events.readers import write_events

from .conftest import make_stream


def _predict(*overrides: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run(
        [sys.executable, "-m", "ev2hands.predict", *overrides, "progress=false", "outputs.video=null"],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip


def _assert_one_line(proc: subprocess.CompletedProcess[str], *expected: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("ev2hands.predict: error: ")]
    assert len(errors) == 1, proc.stderr[-2000:]
    for text in expected:
        assert text in errors[0], errors[0]


def _checkpoint(path: Path, nan: bool) -> Path:
    from ev2hands.model import build_network
    from ev2hands.training.checkpoint import save_network_checkpoint

    config = {"name": "ev2hands", "size": "small"}
    net = build_network(config)
    if nan:
        with torch.no_grad():
            net.prior_global_orient[0, 1] = float("nan")
    return save_network_checkpoint(path, net, {"name": "ec", "num_points": 256}, net_config=config)


def _hostile_inputs(tmp_path: Path) -> dict[str, tuple[Path, Path, tuple[str, ...]]]:
    """``{case: (recording, checkpoint, texts the error line must hold)}``."""
    recording = tmp_path / "rec.h5"
    write_events(recording, make_stream(duration_us=4000, rate_per_ms=500))
    nan = _checkpoint(tmp_path / "nan.ckpt", nan=True)
    good = _checkpoint(tmp_path / "good.ckpt", nan=False)
    foreign = tmp_path / "os_system.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"net": {"name": "os.system"}}}, foreign)
    missing = tmp_path / "missing.h5"
    return {
        "nan_checkpoint": (recording, nan, (str(nan), "state_dict['net.prior_global_orient']", "non-finite")),
        "unknown_network": (recording, foreign, (str(foreign), "'hyper_parameters.net.name'", "'os.system'")),
        "missing_input": (missing, good, (str(missing),)),
    }


@pytest.mark.parametrize("case", ["nan_checkpoint", "unknown_network", "missing_input"])
def test_main_prints_one_line_for_a_user_error(case: str, tmp_path: Path, capsys, monkeypatch) -> None:
    from hydra import compose, initialize_config_dir

    from ev2hands.paths import CONF_DIR
    from ev2hands.predict import cli

    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    recording, ckpt, expected = _hostile_inputs(tmp_path)[case]
    out = tmp_path / "out"
    overrides = [f"input={recording}", f"ckpt_path={ckpt}", f"output_dir={out}", "progress=false",
                 "outputs.video=null"]  # fmt: skip
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="predict", overrides=overrides)
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        cli.main(cfg)
    assert info.value.code == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ev2hands.predict: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in lines[0], lines[0]
    assert not (out / "predictions.npz").exists()


@pytest.mark.slow
def test_python_m_predict_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    for case, (recording, ckpt, expected) in _hostile_inputs(tmp_path).items():
        proc = _predict(f"input={recording}", f"ckpt_path={ckpt}", f"output_dir={tmp_path / case}")
        _assert_one_line(proc, *expected)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "representation",
            {"name": "os.system"},
            r"'hyper_parameters\.representation\.name' is 'os\.system'",
        ),
        ("representation", {"name": "raw"}, r"'hyper_parameters\.representation\.name' is 'raw' \(4 input"),
        ("representation", {"name": "ec", "num_points": "many"}, r"representation\.num_points' is 'many'"),
        ("representation", ["ec"], r"'hyper_parameters\.representation' is list: expected a mapping"),
        (
            "camera",
            {"width": -1, "height": 260, "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
            r"camera\.width' is -1",
        ),
        ("camera", {"width": 346, "height": 260, "K": [[1, 0], [0, 1]]}, r"camera\.K' must be a finite 3x3"),
        ("camera", {"width": 346, "height": 260, "K": "eye"}, r"camera\.K' is not a 3x3 matrix"),
    ],
)
def test_checkpoint_input_fields_name_the_file_and_field(field, value, message, tmp_path: Path) -> None:
    from ev2hands.predict import Tracker
    from ev2hands.training.checkpoint import CheckpointError

    ckpt = _checkpoint(tmp_path / "c.ckpt", nan=False)
    checkpoint = torch.load(ckpt, weights_only=True)
    checkpoint["hyper_parameters"][field] = value
    torch.save(checkpoint, ckpt)
    with pytest.raises(CheckpointError, match=rf"c\.ckpt: field .*{message}"):
        Tracker.from_checkpoint(ckpt)
