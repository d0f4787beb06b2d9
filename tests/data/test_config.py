"""The data config groups compose, instantiate and serve batches for every representation."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from ev2hands.data.inspect import describe_datamodule
from ev2hands.paths import CONF_DIR

EXPECTED_EVENTS_SHAPE = {"ec": (2, 64, 5), "raw": (2, 64, 4), "lnes": (2, 2, 260, 346)}


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="data_path", overrides=overrides)


@pytest.mark.parametrize("representation", ["ec", "raw", "lnes"])
def test_synthetic_datamodule_from_config(tiny_dataset: Path, representation: str) -> None:
    cfg = _compose(
        [f"representation={representation}", f"data.root={tiny_dataset}", "data.batch_size=2",
         "representation.num_points=64", "augment=default"]
    )  # fmt: skip
    datamodule = instantiate(cfg.data)
    assert datamodule.augment is not None and datamodule.augment.noise_fraction == cfg.augment.noise_fraction
    summary = describe_datamodule(datamodule, num_batches=1)
    assert summary["splits"]["train"] > 0 and summary["splits"]["val"] > 0
    shape = EXPECTED_EVENTS_SHAPE[representation]
    assert summary["batches"][0]["events"] == f"float32 {shape}"


def test_real_datamodule_from_config(real_dir: Path) -> None:
    cfg = _compose(
        ["data=real", f"data.root={real_dir}", "data.train_subjects=[3,4]", "data.val_subjects=[1]",
         "data.test_subjects=[2]", "data.batch_size=2", "representation.num_points=32"]
    )  # fmt: skip
    summary = describe_datamodule(instantiate(cfg.data), num_batches=1)
    batch = summary["batches"][0]
    assert batch["events"] == "float32 (2, 32, 5)"
    assert batch["joints_2d"] == "float32 (2, 2, 21, 2)"


def _run_cli(monkeypatch: pytest.MonkeyPatch, cwd: Path, *overrides: str) -> None:
    """``python -m ev2hands.data OVERRIDES`` in this process (its Hydra main reads ``sys.argv``)."""
    from ev2hands.data.__main__ import main

    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", ["ev2hands.data", *overrides])
    main()


def test_cli_serves_batches_and_writes_nothing(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    _run_cli(monkeypatch, tmp_path, "data=synthetic", "representation=lnes", f"data.root={tiny_dataset}",
             "data.batch_size=2", "num_batches=1")  # fmt: skip
    out = capsys.readouterr().out
    assert f"SyntheticEventsDataModule at {tiny_dataset} (representation=lnes)" in out
    assert "float32 (2, 2, 260, 346)" in out and "train" in out and "val" in out
    assert list(tmp_path.iterdir()) == []  # a read-only command: no Hydra output folder or log file


def test_missing_dataset_names_the_generate_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    root = tmp_path / "nothing_here"
    with pytest.raises(SystemExit) as info:
        _run_cli(monkeypatch, tmp_path, f"data.root={root}")
    assert info.value.code != 0
    captured = capsys.readouterr()
    assert f"python -m ev2hands.generate size=quick output_dir={root}" in captured.err + captured.out


@pytest.mark.slow
def test_missing_dataset_from_the_command_line(tmp_path: Path) -> None:
    root = tmp_path / "nothing_here"
    command = [sys.executable, "-m", "ev2hands.data", f"data.root={root}"]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode != 0
    assert f"python -m ev2hands.generate size=quick output_dir={root}" in proc.stderr + proc.stdout
    assert [p.name for p in tmp_path.iterdir()] == []
