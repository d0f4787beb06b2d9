"""``python -m ev2hands.predict``: config composition, camera presets, checkpoints."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from ev2hands.events.readers import write_events
from ev2hands.paths import CONF_DIR
from ev2hands.predict import Tracker, load_predictions

from .conftest import FakeNet, make_stream


def _cfg(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="predict", overrides=overrides)


def test_cli_run_with_a_camera_preset(tmp_path, monkeypatch, capsys) -> None:
    from ev2hands.predict import cli
    from ev2hands.training import checkpoint

    def fake_load(path, map_location="cpu"):
        return checkpoint.LoadedNetwork(FakeNet(), {"name": "ec", "num_points": 256}, None, {}, path)

    monkeypatch.setattr(checkpoint, "load_network", fake_load)
    rec = tmp_path / "davis240.h5"
    write_events(rec, make_stream(duration_us=30_000, rate_per_ms=1500, width=240, height=180))
    out = tmp_path / "out"
    cfg = _cfg(
        [f"input={rec}", f"ckpt_path={tmp_path / 'x.ckpt'}", f"output_dir={out}", "camera=davis240",
         "outputs.table=csv", "outputs.video=null", "progress=false", "smoothing.method=kalman"]
    )  # fmt: skip
    res = cli.run(cfg)
    pred = load_predictions(out / "predictions.npz")
    assert res.num_steps == len(pred["t_us"]) > 20 and (out / "predictions.csv").is_file()
    assert pred["meta"]["recording_camera"]["width"] == 240
    np.testing.assert_allclose(pred["meta"]["recording_camera"]["K"][0][0], 485.1701 * 180 / 260, rtol=1e-4)
    assert pred["meta"]["smoothing"]["method"] == "kalman"
    assert pred["meta"]["tta"] == "none" and json.loads((out / "summary.json").read_text())["tta"] == "none"
    # the preset has no intrinsics: the CLI says, in one line, that they are guessed and how to give them
    guessed = [line for line in capsys.readouterr().out.splitlines() if "GUESSED" in line]
    assert len(guessed) == 1 and "240x180" in guessed[0] and "fx = fy = 335.9 px" in guessed[0]
    assert (
        "+camera.fx=" in guessed[0] and "camera.K=" in guessed[0] and pred["meta"]["intrinsics"] == "guessed"
    )


def test_explicit_intrinsics_from_config(tmp_path, monkeypatch, capsys) -> None:
    from ev2hands.predict import cli
    from ev2hands.training import checkpoint

    def fake_load(path, map_location="cpu"):
        return checkpoint.LoadedNetwork(FakeNet(), {"name": "ec", "num_points": 128}, None, {}, path)

    monkeypatch.setattr(checkpoint, "load_network", fake_load)
    rec = tmp_path / "rec.h5"
    write_events(rec, make_stream(duration_us=8000, rate_per_ms=1500, width=640, height=480))
    cfg = _cfg(
        [f"input={rec}", "ckpt_path=x", f"output_dir={tmp_path / 'o'}", "camera=dvxplorer", "+camera.fx=500",
         "+camera.fy=500", "+camera.cx=320", "+camera.cy=240", "outputs.video=null", "progress=false"]
    )  # fmt: skip
    cli.run(cfg)
    pred = load_predictions(tmp_path / "o" / "predictions.npz")
    assert pred["meta"]["recording_camera"]["K"][0] == [500.0, 0.0, 320.0]
    assert pred["meta"]["intrinsics"] == "config" and "GUESSED" not in capsys.readouterr().out


def test_checkpoint_of_another_representation_is_refused(tmp_path) -> None:
    from ev2hands.model import build_network
    from ev2hands.training.checkpoint import save_network_checkpoint

    config = {"name": "ev2hands", "size": "small", "in_channels": 5}
    ckpt = save_network_checkpoint(
        tmp_path / "ec.ckpt", build_network(config), {"name": "raw"}, net_config=config
    )
    with pytest.raises(ValueError, match="another representation"):
        Tracker.from_checkpoint(ckpt)
    with pytest.raises(FileNotFoundError):
        Tracker.from_checkpoint(tmp_path / "missing.ckpt")
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"bad\.ckpt"):
        Tracker.from_checkpoint(bad)


@pytest.mark.slow
def test_python_m_predict_end_to_end_with_a_real_checkpoint(tmp_path) -> None:
    from ev2hands.model import build_network
    from ev2hands.training.checkpoint import save_network_checkpoint

    config = {"name": "ev2hands", "size": "small"}
    ckpt = save_network_checkpoint(
        tmp_path / "m.ckpt", build_network(config), {"name": "ec", "num_points": 2048}, net_config=config
    )
    rec = tmp_path / "rec.h5"
    write_events(rec, make_stream(duration_us=8000, rate_per_ms=3000))
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.predict", f"input={rec}", f"ckpt_path={ckpt}", f"output_dir={out}",
         "outputs.meshes=ply", "outputs.mesh_every=1", "progress=false"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "predictions:" in proc.stdout and "windows/s" in proc.stdout
    pred = load_predictions(out / "predictions.npz")
    assert len(pred["t_us"]) == 7 and np.isfinite(pred["joints"][pred["valid"]]).all()
    assert (out / "video.gif").is_file()


def test_intrinsics_stored_in_the_file_are_not_called_guessed(tmp_path, monkeypatch, capsys) -> None:
    from ev2hands.predict import cli
    from ev2hands.training import checkpoint

    def fake_load(path, map_location="cpu"):
        return checkpoint.LoadedNetwork(FakeNet(), {"name": "ec", "num_points": 128}, None, {}, path)

    monkeypatch.setattr(checkpoint, "load_network", fake_load)
    s = make_stream(duration_us=8000, rate_per_ms=1500, width=240, height=180)
    K = np.array([[300.0, 0, 118.0], [0, 301.0, 92.0], [0, 0, 1]])
    rec = tmp_path / "rec.npz"
    np.savez(rec, x=s.x, y=s.y, t=s.t, p=s.p, width=240, height=180, K=K)
    cfg = _cfg([f"input={rec}", "ckpt_path=x", f"output_dir={tmp_path / 'o'}", "outputs.video=null",
                "progress=false"])  # fmt: skip
    cli.run(cfg)
    pred = load_predictions(tmp_path / "o" / "predictions.npz")
    assert pred["meta"]["intrinsics"] == "file" and pred["meta"]["recording_camera"]["K"] == K.tolist()
    assert "GUESSED" not in capsys.readouterr().out
