"""The shipped pretrained model: weights-only file, model card hash, export, the CLIs' default."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomllib
import torch

import ev2hands
from ev2hands.pretrained import MODEL_CARD, checkpoint_label, pretrained_checkpoint
from ev2hands.pretrained.export import CARD_BEGIN, CARD_END, MAX_BYTES, export_pretrained, file_sha256
from ev2hands.training.checkpoint import CheckpointError, load_network, save_network_checkpoint

REPO = Path(__file__).resolve().parents[1]


def test_shipped_file_is_weights_only_small_and_loads_through_the_checks() -> None:
    path = ev2hands.pretrained_checkpoint()
    assert path == pretrained_checkpoint() and path.is_file()
    assert path.stat().st_size <= MAX_BYTES
    raw = torch.load(path, map_location="cpu", weights_only=True)
    assert "optimizer_states" not in raw and "loops" not in raw and "callbacks" not in raw
    assert all(k.startswith("net.") for k in raw["state_dict"])
    assert any(k.startswith("net.prior_") for k in raw["state_dict"])  # the prior buffers travel with it
    hp = raw["hyper_parameters"]
    assert {"net", "representation", "camera", "presence_threshold"} <= set(hp)
    loaded = load_network(path)  # the untrusted-checkpoint checks (fields, tensors, finiteness)
    assert loaded.representation["name"] == "ec" and loaded.camera["width"] == 346
    with torch.inference_mode():
        out = loaded.net(torch.zeros(1, int(loaded.representation["num_points"]), 5))
    assert out["joints"].shape == (1, 2, 21, 3) and torch.isfinite(out["joints"]).all()


def test_model_card_states_the_shipped_files_hash() -> None:
    path = pretrained_checkpoint()
    card = (path.parent / MODEL_CARD).read_text()
    assert CARD_BEGIN in card and CARD_END in card
    hashes = re.findall(rf"`{path.name}`: [\d,]+ bytes, sha256 `([0-9a-f]{{64}})`", card)
    assert hashes == [file_sha256(path)]
    for needed in (
        "stand-in",
        "Not a MANO model trained on Ev2Hands-S",
        "Data it saw",
        "| R-AUC (0-100 mm) |",
    ):
        assert needed in card, needed


def test_the_wheel_ships_the_model_and_its_card() -> None:
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "pretrained/model.pt" in data["ev2hands"] and "pretrained/MODEL_CARD.md" in data["ev2hands"]


def _small_checkpoint(path: Path) -> Path:
    from ev2hands.model import build_network

    config = {"name": "ev2hands", "size": "small", "in_channels": 5}
    torch.manual_seed(0)
    return save_network_checkpoint(
        path, build_network(config), {"name": "ec", "num_points": 256}, None, config
    )


def test_export_writes_a_loadable_file_and_regenerates_only_the_cards_section(tmp_path) -> None:
    run = tmp_path / "run"
    ckpt = _small_checkpoint(run / "checkpoints" / "best.ckpt")
    (run / "metrics.json").write_text(json.dumps({"test/r_auc": 0.7123, "baseline/r_auc": 0.6012}))
    card = tmp_path / "pkg" / "MODEL_CARD.md"
    card.parent.mkdir()
    card.write_text("# My model\n\nHand-written text.\n")
    out = export_pretrained(ckpt, tmp_path / "pkg" / "model.pt")
    assert out["card"] == card and out["metrics"] == run / "metrics.json"
    assert out["sha256"] == file_sha256(tmp_path / "pkg" / "model.pt")
    net = load_network(out["path"]).net
    ref = load_network(ckpt).net
    for (k, a), (_, b) in zip(net.state_dict().items(), ref.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    text = card.read_text()
    assert text.startswith("# My model\n\nHand-written text.\n") and out["sha256"] in text
    assert "| R-AUC (0-100 mm) | 0.712 | 0.601 |" in text
    (run / "metrics.json").write_text(json.dumps({"test/r_auc": 0.8, "baseline/r_auc": 0.6}))
    export_pretrained(ckpt, tmp_path / "pkg" / "model.pt")
    again = card.read_text()
    assert again.count(CARD_BEGIN) == 1 and "| R-AUC (0-100 mm) | 0.800 | 0.600 |" in again
    assert "0.712" not in again and again.startswith("# My model\n\nHand-written text.\n")


def test_export_refuses_a_checkpoint_with_a_non_finite_tensor(tmp_path) -> None:
    ckpt = _small_checkpoint(tmp_path / "bad.ckpt")
    data = torch.load(ckpt, weights_only=True)
    key = next(iter(data["state_dict"]))
    data["state_dict"][key] = torch.full_like(data["state_dict"][key], float("nan"))
    torch.save(data, ckpt)
    with pytest.raises(CheckpointError, match="non-finite"):
        export_pretrained(ckpt, tmp_path / "out" / "model.pt")
    assert not (tmp_path / "out" / "model.pt").exists()


def test_export_cli(tmp_path) -> None:
    ckpt = _small_checkpoint(tmp_path / "x.ckpt")
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.export_pretrained", str(ckpt), "--output", str(tmp_path / "m.pt")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert file_sha256(tmp_path / "m.pt") in proc.stdout and (tmp_path / "MODEL_CARD.md").is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "ev2hands.export_pretrained", str(tmp_path / "nope.ckpt")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "nope.ckpt does not exist" in bad.stderr


def test_predict_without_ckpt_path_uses_the_shipped_model(tmp_path, capsys) -> None:
    from hydra import compose, initialize_config_dir

    from ev2hands.events.readers import write_events
    from ev2hands.paths import CONF_DIR
    from ev2hands.predict import cli, load_predictions

    from .predict.conftest import make_stream

    rec = tmp_path / "rec.h5"
    write_events(rec, make_stream(duration_us=12_000, rate_per_ms=1500))
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("predict", [f"input={rec}", f"output_dir={tmp_path / 'o'}", "outputs.video=null",
                                  "progress=false", "window.batch_size=8"])  # fmt: skip
    assert cfg.ckpt_path is None
    cli.run(cfg)
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] == f"model: {checkpoint_label(pretrained_checkpoint())}"
    assert "the shipped pretrained model, sha256 " + file_sha256(pretrained_checkpoint())[:12] in printed
    pred = load_predictions(tmp_path / "o" / "predictions.npz")
    assert pred["meta"]["ckpt_path"] == str(pretrained_checkpoint()) and pred["valid"].any()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert "the shipped pretrained model" in summary["model"]


def test_evaluate_without_ckpt_path_resolves_to_the_shipped_model() -> None:
    from hydra import compose, initialize_config_dir

    from ev2hands.evaluate import PRETRAINED_OUTPUT_DIR, resolve_model
    from ev2hands.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("eval", ["data.root=/nowhere"])
        given = compose("eval", ["data.root=/nowhere", "ckpt_path=/some/run.ckpt", "output_dir=/o"])
    assert cfg.ckpt_path is None
    line = resolve_model(cfg)
    assert cfg.ckpt_path == str(pretrained_checkpoint()) and cfg.output_dir == PRETRAINED_OUTPUT_DIR
    assert "the shipped pretrained model" in line
    assert resolve_model(given) == "model: /some/run.ckpt" and given.output_dir == "/o"


@pytest.fixture(scope="module")
def tiny_generated(tmp_path_factory) -> Path:
    """A generated ``size=tiny`` set (seed 0), as ``python -m ev2hands.generate`` writes it."""
    out = tmp_path_factory.mktemp("tiny") / "tiny"
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate", "size=tiny", f"output_dir={out}", "seed=0",
         "progress=false"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def tiny_evaluation(tiny_generated, tmp_path_factory) -> tuple[str, dict]:
    """``python -m ev2hands.evaluate data.root=DIR output_dir=DIR`` (no ckpt_path): stdout, metrics."""
    out = tmp_path_factory.mktemp("eval") / "eval"
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.evaluate", f"data.root={tiny_generated}", f"output_dir={out}",
         "trainer.enable_progress_bar=false"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "test_predictions.npz").is_file()
    return proc.stdout, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
def test_evaluate_without_ckpt_path_tests_the_shipped_model(tiny_evaluation) -> None:
    stdout, metrics = tiny_evaluation
    assert stdout.splitlines()[0] == f"model: {checkpoint_label(pretrained_checkpoint())}"
    assert "the shipped pretrained model" in stdout.splitlines()[0]
    assert metrics["test/num_windows"] > 0 and np.isfinite(metrics["test/r_auc"])
    assert "baseline/r_auc" in metrics and "baseline/rr_auc" in metrics


@pytest.mark.slow
def test_shipped_model_beats_the_mean_pose_on_a_generated_tiny_set(tiny_evaluation) -> None:
    _, metrics = tiny_evaluation
    assert metrics["test/r_auc"] > metrics["baseline/r_auc"]
    assert metrics["test/rr_auc"] > metrics["baseline/rr_auc"]
