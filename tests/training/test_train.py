"""Training runs end to end: fast_dev_run per variant, run files, resume, init_from, NaN, mismatches."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ev2hands.training.checkpoint import CheckpointError, read_checkpoint
from ev2hands.training.run import train

RUN_FILES = ("metrics.json", "test_predictions.npz", "run_info.json", "pck_curves.png")


@pytest.mark.parametrize(
    "overrides",
    [
        ["representation=ec", "attention=feature_wise"],
        ["representation=ec", "attention=none"],
        ["representation=raw", "attention=feature_wise"],
        ["representation=raw", "attention=none"],
        ["representation=lnes", "attention=none", "seg=none"],
    ],
    ids=["ec-att", "ec-noatt", "raw-att", "raw-noatt", "lnes"],
)
def test_fast_dev_run_each_variant(overrides, compose_train, train_dataset) -> None:
    cfg = compose_train(*overrides, f"data.root={train_dataset}", "trainer.fast_dev_run=true")
    metrics = train(cfg)
    assert np.isfinite(metrics["test/mpjpe_mm"])


def test_fast_dev_run_finetune_real(compose_train, real_root, train_dataset, tmp_path) -> None:
    pretrain = compose_train(f"data.root={train_dataset}", "trainer.max_steps=1", output=tmp_path / "pre")
    train(pretrain)
    ckpt = tmp_path / "pre" / "checkpoints" / "last.ckpt"
    cfg = compose_train("+experiment=finetune_real", f"data.root={real_root}", f"init_from={ckpt}",
                        "trainer.fast_dev_run=true", output=tmp_path / "ft")  # fmt: skip
    metrics = train(cfg)
    assert np.isfinite(metrics["test/r_auc"])
    assert "baseline/r_auc" not in metrics  # real data has no MANO targets for a mean-pose prior


def test_max_steps_2_writes_every_run_file(compose_train, train_dataset, tmp_path) -> None:
    run = tmp_path / "run"
    cfg = compose_train(f"data.root={train_dataset}", "trainer.max_steps=2", "logger=csv", output=run)
    metrics = train(cfg)
    for name in RUN_FILES:
        assert (run / name).is_file() and (run / name).stat().st_size > 0, name
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert (run / "csv" / "metrics.csv").is_file()
    saved = json.loads((run / "metrics.json").read_text())
    for key in (
        "test/r_auc",
        "test/rr_auc",
        "test/r_auc_50",
        "test/mpjpe_mm",
        "test/coll_pct",
        "test/seg_miou",
    ):
        assert key in saved, key
    assert saved["test/r_auc"] == pytest.approx(metrics["test/r_auc"])
    predictions = np.load(run / "test_predictions.npz")
    n = int(saved["test/num_windows"])
    assert predictions["pred_joints"].shape == (n, 2, 21, 3) == predictions["gt_joints"].shape
    assert predictions["present"].shape == (n, 2) and predictions["present"].dtype == bool
    assert predictions["t_end_us"].shape == (n,) and predictions["action"].shape == (n,)
    # anyone can recompute the metrics from the predictions
    from ev2hands.metrics import pck_auc

    recomputed = pck_auc(predictions["pred_joints"], predictions["gt_joints"], "relative",
                         present=predictions["present"])  # fmt: skip
    assert recomputed == pytest.approx(saved["test/r_auc"], abs=1e-9)
    checkpoint = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert checkpoint["hyper_parameters"]["net"]["name"] == "ev2hands"
    assert not any("hand_model" in k or "shapedirs" in k for k in checkpoint["state_dict"])


def _net_state(path: Path) -> dict[str, torch.Tensor]:
    return {k: v for k, v in read_checkpoint(path)["state_dict"].items() if k.startswith("net.")}


def test_resume_gives_the_weights_of_an_uninterrupted_run(compose_train, train_dataset, tmp_path) -> None:
    common = [f"data.root={train_dataset}", "trainer.limit_train_batches=3", "trainer.max_steps=-1",
              "test=false", "trainer.val_check_interval=null", "trainer.check_val_every_n_epoch=1",
              "trainer.limit_val_batches=1", "model.scheduler.name=none",
              "augment=default"]  # the default: raw-event noise and the geometric augmentation  # fmt: skip
    train(compose_train(*common, "trainer.max_epochs=2", output=tmp_path / "full"))
    train(compose_train(*common, "trainer.max_epochs=1", output=tmp_path / "half"))
    half = tmp_path / "half" / "checkpoints" / "last.ckpt"
    train(compose_train(*common, "trainer.max_epochs=2", f"ckpt_path={half}", output=tmp_path / "resumed"))
    for run in ("full", "resumed"):  # last.ckpt is the final state, also when val/r_auc got worse (Lightning
        # >= 2.6 writes save_last's copy only with a new best: conf/callbacks/default.yaml, last_checkpoint)
        assert read_checkpoint(tmp_path / run / "checkpoints" / "last.ckpt")["global_step"] == 6, run
    full = _net_state(tmp_path / "full" / "checkpoints" / "last.ckpt")
    resumed = _net_state(tmp_path / "resumed" / "checkpoints" / "last.ckpt")
    assert full.keys() == resumed.keys()
    for key in full:
        assert torch.allclose(resumed[key], full[key], rtol=0, atol=1e-6), key
    first = _net_state(half)
    assert any(not torch.equal(first[k], full[k]) for k in full if full[k].is_floating_point())


def test_init_from_loads_weights_with_a_fresh_optimizer(compose_train, train_dataset, tmp_path) -> None:
    train(
        compose_train(
            f"data.root={train_dataset}", "trainer.max_steps=3", "test=false", output=tmp_path / "a"
        )
    )
    source = tmp_path / "a" / "checkpoints" / "last.ckpt"
    overrides = [f"data.root={train_dataset}", f"init_from={source}", "trainer.max_steps=1", "test=false",
                 "model.optimizer.lr=0.0", "model.scheduler.name=none"]  # fmt: skip
    cfg = compose_train(*overrides, output=tmp_path / "b")
    train(cfg)
    after = read_checkpoint(tmp_path / "b" / "checkpoints" / "last.ckpt")
    assert after["global_step"] == 1  # counted from 0, not from the source's 3 steps
    adam_state = after["optimizer_states"][0]["state"]
    assert all(int(s["step"]) == 1 for s in adam_state.values())
    before = _net_state(source)
    for key, value in before.items():
        if "running" in key or "num_batches" in key:
            continue  # batch-norm statistics move in train mode even at lr 0
        torch.testing.assert_close(after["state_dict"][key], value, msg=key)


def test_checkpoint_of_another_variant_names_the_keys(compose_train, train_dataset, tmp_path) -> None:
    overrides = [f"data.root={train_dataset}", "representation=raw", "trainer.max_steps=1", "test=false"]
    train(compose_train(*overrides, output=tmp_path / "raw"))
    ckpt = tmp_path / "raw" / "checkpoints" / "last.ckpt"
    cfg = compose_train(
        f"data.root={train_dataset}", "representation=ec", f"init_from={ckpt}", output=tmp_path / "ec"
    )
    with pytest.raises(CheckpointError) as info:
        train(cfg)
    message = str(info.value)
    assert str(ckpt) in message and "in_channels (4 vs 5)" in message and "with another shape" in message


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(
    compose_train, train_dataset, tmp_path, monkeypatch
):
    from ev2hands.training.module import Ev2HandsModule, NonFiniteLossError

    original = Ev2HandsModule._losses

    def poisoned(self, outputs, batch):
        total, terms = original(self, outputs, batch)
        if self.global_step >= 2:
            total = total * float("nan")
        return total, terms

    monkeypatch.setattr(Ev2HandsModule, "_losses", poisoned)
    cfg = compose_train(f"data.root={train_dataset}", "trainer.max_steps=10", output=tmp_path / "nan")
    with pytest.raises(NonFiniteLossError, match="step 2") as info:
        train(cfg)
    last = tmp_path / "nan" / "checkpoints" / "last.ckpt"
    assert str(last) in str(info.value)
    checkpoint = read_checkpoint(last)
    assert checkpoint["global_step"] == 2
    assert all(torch.isfinite(v).all() for v in checkpoint["state_dict"].values() if v.is_floating_point())


def test_missing_dataset_names_the_generate_command(compose_train, tmp_path) -> None:
    from ev2hands.data import DatasetNotFoundError

    cfg = compose_train(f"data.root={tmp_path / 'nowhere'}")
    with pytest.raises(DatasetNotFoundError, match=r"python -m ev2hands\.generate size=quick output_dir="):
        train(cfg)


def test_foreign_checkpoint_is_refused(compose_train, train_dataset, tmp_path) -> None:
    bogus = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1)}, "hyper_parameters": {}}, bogus)
    cfg = compose_train(f"data.root={train_dataset}", f"init_from={bogus}")
    with pytest.raises(CheckpointError, match=r"hyper_parameters\.net"):
        train(cfg)


def test_evaluate_retests_a_checkpoint_into_the_same_files(compose_train, train_dataset, tmp_path) -> None:
    from ev2hands.training.run import evaluate

    train(
        compose_train(
            f"data.root={train_dataset}", "trainer.max_steps=1", "test=false", output=tmp_path / "r"
        )
    )
    ckpt = tmp_path / "r" / "checkpoints" / "last.ckpt"
    out = tmp_path / "eval"
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={ckpt}", f"output_dir={out}",
                        "representation=raw", "trainer.enable_progress_bar=false", config="eval",
                        fast=False)  # fmt: skip
    metrics = evaluate(cfg)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["test/r_auc"] == pytest.approx(metrics["test/r_auc"])
    predictions = np.load(out / "test_predictions.npz")
    assert predictions["pred_joints"].shape[1:] == (2, 21, 3)
    assert "baseline/r_auc" in saved  # synthetic data: the mean-pose baseline is evaluated too
    assert saved["test/tta_mirror"] == 0.0
    # mirror test-time augmentation: the same windows, other predictions, recorded in metrics.json
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={ckpt}", f"output_dir={out}_tta",
                        "representation=raw", "trainer.enable_progress_bar=false", "tta=mirror",
                        config="eval", fast=False)  # fmt: skip
    mirrored = evaluate(cfg)
    assert mirrored["test/tta_mirror"] == 1.0 and mirrored["test/num_windows"] == metrics["test/num_windows"]
    tta_predictions = np.load(f"{out}_tta/test_predictions.npz")
    np.testing.assert_array_equal(tta_predictions["gt_joints"], predictions["gt_joints"])
    assert np.abs(tta_predictions["pred_joints"] - predictions["pred_joints"]).max() > 1e-5


def test_evaluate_uses_the_checkpoints_test_windows_unless_told(
    compose_train, train_dataset, tmp_path
) -> None:
    from ev2hands.training.run import evaluate

    run = tmp_path / "r"
    train(compose_train(f"data.root={train_dataset}", "data.window=count", "data.count=512",
                        "trainer.max_steps=1", "test=false", output=run))  # fmt: skip
    ckpt = run / "checkpoints" / "last.ckpt"
    recorded = torch.load(ckpt, weights_only=True)["hyper_parameters"]["run"]["data_windows"]
    assert recorded["window"] == "count" and recorded["count"] == 512

    def windows(*extra: str) -> float:
        overrides = (f"data.root={train_dataset}", f"ckpt_path={ckpt}", f"output_dir={tmp_path}/e")
        cfg = compose_train(
            *overrides, "trainer.enable_progress_bar=false", *extra, config="eval", fast=False
        )
        return evaluate(cfg)["test/num_windows"]

    from_checkpoint = windows()
    composed = windows("data_windows=config")  # eval's data group: 2 ms time windows
    assert from_checkpoint != composed
    assert windows("data.window=time") == composed  # a command-line key wins over the checkpoint
    assert windows("data.count=1024") != from_checkpoint  # count windows still, but of 1,024 events
    with pytest.raises(ValueError, match="data_windows must be one of"):
        windows("data_windows=both")


@pytest.mark.slow
def test_logger_many_writes_csv_tensorboard_and_offline_wandb(
    compose_train, train_dataset, tmp_path, monkeypatch
):
    monkeypatch.setenv("WANDB_MODE", "offline")
    run = tmp_path / "many"
    train(compose_train(f"data.root={train_dataset}", "logger=many", "trainer.max_steps=2", output=run))
    assert (run / "csv" / "metrics.csv").is_file()
    assert list((run / "tensorboard").glob("events.out.tfevents.*"))
    assert list((run / "wandb").glob("offline-run-*"))


@pytest.mark.slow
def test_multirun_gives_one_run_directory_per_ablation(train_dataset, tmp_path) -> None:
    import subprocess
    import sys

    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "ev2hands", "-m", "+experiment=glob(ablation_*)",
               f"data.root={train_dataset}", f"hydra.sweep.dir={sweep}", "trainer.max_steps=2", "logger=csv",
               "data.batch_size=2", "representation.num_points=128", "prior_samples=8",
               "trainer.enable_progress_bar=false"]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    runs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "metrics.json").is_file())
    names = sorted(p.name.split("_", 1)[1] for p in runs)
    assert names == sorted(["ablation_ec", "ablation_att", "ablation_seg", "ablation_ial", "ablation_raw",
                            "ablation_lnes", "ablation_switches"])  # fmt: skip
    for run in runs:
        for name in RUN_FILES:
            assert (run / name).is_file(), (run, name)
        info = json.loads((run / "run_info.json").read_text())
        assert info["name"] == run.name.split("_", 1)[1]


def test_validation_logs_the_mean_pose_baseline(compose_train, train_dataset, tmp_path) -> None:
    import csv

    run = tmp_path / "run"
    cfg = compose_train(
        f"data.root={train_dataset}", "trainer.max_steps=2", "trainer.val_check_interval=2", "logger=csv",
        "data.max_val_windows=6", "test=false", output=run,
    )  # fmt: skip
    train(cfg)
    rows = [r for r in csv.DictReader((run / "csv" / "metrics.csv").open()) if r.get("val/baseline_r_auc")]
    assert rows, "no validation row with val/baseline_r_auc"
    for key in ("val/baseline_r_auc", "val/baseline_rr_auc"):
        assert 0.0 <= float(rows[-1][key]) <= 1.0
    assert float(rows[-1]["val/baseline_mpjpe_mm"]) > 0.0
    assert rows[-1]["val/r_auc"] and rows[-1]["val/baseline_r_auc"] != rows[-1]["val/r_auc"]


def _dataset_with_hand_model(source: Path, target: Path, **hand_model: object) -> Path:
    import shutil

    shutil.copytree(source, target)
    manifest = json.loads((target / "manifest.json").read_text())
    manifest["hand_model"].update(hand_model)
    (target / "manifest.json").write_text(json.dumps(manifest))
    return target


def test_dataset_of_another_hand_model_is_refused_before_training(compose_train, train_dataset, tmp_path):
    """A dataset generated with ``hand_model.model_path=DIR`` (real MANO) must not train the stand-in net."""
    from ev2hands.training.module import HandModelMismatchError

    mano = _dataset_with_hand_model(train_dataset, tmp_path / "mano_data", name="mano")
    cfg = compose_train(f"data.root={mano}", "trainer.max_steps=1", output=tmp_path / "run")
    with pytest.raises(HandModelMismatchError) as info:
        train(cfg)
    message = str(info.value)
    assert str(mano / "manifest.json") in message and "'hand_model.name'" in message
    assert "'mano'" in message and "'standin-v1'" in message
    assert not (tmp_path / "run" / "checkpoints").exists()  # refused before any step
    cfg = compose_train(f"data.root={train_dataset}", "model.net.num_pca_comps=10", output=tmp_path / "pca")
    with pytest.raises(HandModelMismatchError, match=r"'hand_model.num_pca_comps' is 6.*num_pca_comps=10"):
        train(cfg)


def test_rot6d_and_concat_train_and_rebuild_from_the_checkpoint(compose_train, train_dataset, tmp_path):
    from ev2hands.training.checkpoint import load_network

    run = tmp_path / "run"
    cfg = compose_train(f"data.root={train_dataset}", "rotation=rot6d", "attention=feature_wise_concat",
                        "trainer.max_steps=2", "test=false", output=run)  # fmt: skip
    assert cfg.model.net.rotation == "rot6d" and cfg.model.net.attention == "feature_wise_concat"
    train(cfg)
    loaded = load_network(run / "checkpoints" / "last.ckpt")
    assert loaded.net.rotation == "rot6d" and loaded.net.attention_kind == "feature_wise_concat"
    assert loaded.hparams["run"]["rotation"] == "rot6d"
    points = torch.rand(1, 128, 5) * 2 - 1
    with torch.no_grad():
        out = loaded.net(points)
    assert out["rot6d"].shape == (1, 2, 6) and torch.isfinite(out["joints"]).all()
    state = _net_state(run / "checkpoints" / "last.ckpt")
    torch.testing.assert_close(loaded.net.state_dict()["regressors.0.head.layers.1.linear.weight"],
                               state["net.regressors.0.head.layers.1.linear.weight"])  # fmt: skip
