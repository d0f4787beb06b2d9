"""Every experiment preset composes, instantiates, and switches what its name says."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate

from ev2hands.paths import CONF_DIR
from ev2hands.training.run import build_module

PRESETS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))

#: (representation, attention, seg weight > 0, ial weight > 0) of each row of Table 3.
TABLE3 = {
    "ablation_lnes": ("lnes", "none", False, False),
    "ablation_raw": ("raw", "none", False, False),
    "ablation_ec": ("ec", "none", False, False),
    "ablation_att": ("ec", "feature_wise", False, False),
    "ablation_seg": ("ec", "feature_wise", True, False),
    "ablation_ial": ("ec", "feature_wise", True, True),
}


def test_presets_are_exactly_the_papers_rows() -> None:
    assert PRESETS == sorted([*TABLE3, "ablation_switches", "finetune_real", "pretrain_cpu", "quickstart"])


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_composes_and_instantiates(preset, compose_train, train_dataset, real_root) -> None:
    root = real_root if preset == "finetune_real" else train_dataset
    cfg = compose_train(f"+experiment={preset}", f"data.root={root}")
    assert cfg.name == preset
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    module = build_module(cfg, camera=None)
    assert module.hparams["net"]["in_channels"] == cfg.representation.channels
    assert module.hparams["run"]["name"] == preset
    if preset in TABLE3:
        representation, attention, seg, ial = TABLE3[preset]
        assert cfg.representation.name == representation
        assert module.hparams["net"]["name"] == ("lnes" if representation == "lnes" else "ev2hands")
        assert cfg.attention.name == attention
        weights = module.hparams["loss"]["weights"]
        assert (weights["seg"] > 0) is seg and (weights["intersection"] > 0) is ial
    if preset == "pretrain_cpu":  # the 4x wide mix, mirror and raw-event noise but no roll, no time limit
        assert cfg.augment.rotate_deg == 0 and cfg.augment.tilt_deg == 0 and cfg.augment.mirror_prob == 0.5
        assert cfg.augment.noise_fraction > 0
        assert cfg.trainer.max_time is None and cfg.trainer.max_steps == 12500
    if preset == "quickstart":  # 2,400 steps within make demo's budget, tested with the mirror TTA
        assert cfg.trainer.max_steps == 2400 and cfg.trainer.max_time == "00:00:14:00"
        assert cfg.tta == "mirror" and cfg.augment.mirror_prob == 0
    else:
        assert cfg.tta == "none"
    if preset in ("pretrain_cpu", "quickstart"):  # no intersection loss, no interhand terms
        weights = module.hparams["loss"]["weights"]
        assert weights["intersection"] == 0 and weights["seg"] > 0
        assert weights["interhand_shape"] == weights["interhand_joints"] == weights["interhand_transl"] == 0
    if preset in ("ablation_switches", "pretrain_cpu", "quickstart"):  # the switches that won (issue 16 §3)
        net = module.net
        assert (net.attention_kind, net.rotation) == ("feature_wise_concat", "rot6d")
        assert net.seg_key_grad is False and net.global_context is True
        assert module.hparams["loss"]["seg_class_weights"] == [1.0, 1.0, 1.0, 1.0]
    elif module.hparams["net"]["name"] == "ev2hands":
        assert module.net.seg_key_grad is True and module.net.global_context is False  # the paper's
    if preset == "finetune_real":
        assert type(datamodule).__name__ == "RealEventsDataModule"
        assert module.hparams["loss"]["mode"] == "real" and module.hparams["loss"]["weights"]["seg"] == 0
        assert set(cfg.data.val_subjects).isdisjoint(cfg.data.test_subjects)


def test_paper_scale_switch(compose_train, train_dataset) -> None:
    cfg = compose_train("scale=paper", "trainer=gpu", f"data.root={train_dataset}", fast=False)
    assert cfg.model.net.size == "paper" and cfg.data.batch_size == 128
    assert cfg.model.optimizer.lr == pytest.approx(5e-5) and cfg.trainer.max_steps == 800_000
    assert cfg.trainer.accelerator == "gpu" and cfg.trainer.precision == "bf16-mixed"
    ddp = compose_train("trainer=ddp", f"data.root={train_dataset}")
    assert ddp.trainer.strategy == "ddp"


def test_unknown_preset_lists_the_presets(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "ev2hands", "+experiment=ablation_nope", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode != 0
    assert "ablation_nope" in result.stderr
    for preset in PRESETS:
        assert preset in result.stderr
    assert "Traceback" not in result.stderr


def test_default_loss_leaves_beta_unbiased_and_paper_literal_keeps_the_papers(compose_train, train_dataset):
    """loss=synthetic (default) is the paper's set with λβ = 0; loss=paper_literal keeps λβ = 25
    (benchmarks/bench_beta_bias.py: β at 0.29× GT with it)."""
    from omegaconf import OmegaConf

    from ev2hands.losses import LossSet

    default = OmegaConf.to_container(compose_train(f"data.root={train_dataset}").loss, resolve=True)
    literal = OmegaConf.to_container(
        compose_train(f"data.root={train_dataset}", "loss=paper_literal").loss, resolve=True
    )
    assert default["reg_shape"] == 0.0 and literal["reg_shape"] == 25.0
    assert {k: v for k, v in default.items() if k != "reg_shape"} == {
        k: v for k, v in literal.items() if k != "reg_shape"
    }
    assert literal["reg_pose"] == 0.025 and literal["weights"]["mano_shape"] == 10.0
    paper = LossSet.synthetic()
    literal.pop("seg_warmup_steps")  # the trainer's (Ev2HandsModule), not a LossSet argument
    assert paper.terms["regularizer"].reg_shape == 25.0 and paper.weights == LossSet(**literal).weights


@pytest.mark.parametrize("group", ["rotation=rot6d", "attention=feature_wise_concat"])
def test_network_switches_reach_the_network(group, compose_train, train_dataset) -> None:
    cfg = compose_train(f"data.root={train_dataset}", group)
    module = build_module(cfg, camera=None)
    key, value = group.split("=")
    assert module.hparams["net"][key] == value and module.hparams["run"][key] == value
    net = module.net
    assert (net.rotation if key == "rotation" else net.attention_kind) == value
    default = build_module(compose_train(f"data.root={train_dataset}"), camera=None)
    assert default.hparams["net"]["rotation"] == "axis_angle"
    assert default.hparams["net"]["attention"] == "feature_wise"


def test_finetune_lr_is_the_papers_at_paper_scale(compose_train, real_root) -> None:
    """finetune=real: 1e-4 at CPU scale (a tenth of its 1e-3 pre-training), the paper's 5e-5 at paper size."""
    cpu = compose_train("+experiment=finetune_real", f"data.root={real_root}")
    paper = compose_train("+experiment=finetune_real", "scale=paper", f"data.root={real_root}", fast=False)
    assert cpu.model.optimizer.lr == pytest.approx(1e-4) and cpu.model.net.size == "small"
    assert paper.model.optimizer.lr == pytest.approx(5e-5) and paper.model.net.size == "paper"
    assert compose_train(f"data.root={real_root}").model.optimizer.lr == pytest.approx(1e-3)


def test_seg_warmup_ramps_every_term_but_seg(compose_train, train_dataset) -> None:
    from ev2hands.training.module import seg_warmup_total

    weighted = {"seg": torch.tensor(2.0), "joints": torch.tensor(10.0), "presence": torch.tensor(1.0)}
    assert seg_warmup_total(weighted, 0, 100).item() == pytest.approx(2.0)  # segmentation only
    assert seg_warmup_total(weighted, 25, 100).item() == pytest.approx(2.0 + 0.25 * 11.0)
    assert seg_warmup_total(weighted, 100, 100).item() == pytest.approx(13.0)
    assert seg_warmup_total(weighted, 3, 0).item() == pytest.approx(13.0)  # off
    no_seg = {k: v for k, v in weighted.items() if k != "seg"}
    assert seg_warmup_total(no_seg, 0, 100).item() == pytest.approx(11.0)  # nothing to warm up: no ramp
    cfg = compose_train(f"data.root={train_dataset}", "loss.seg_warmup_steps=40")
    module = build_module(cfg, camera=None)
    assert module.seg_warmup_steps == 40 and module.hparams["loss"]["seg_warmup_steps"] == 40
    assert build_module(compose_train(f"data.root={train_dataset}"), camera=None).seg_warmup_steps == 0


def test_seg_warmup_applies_in_training_mode_only(compose_train, train_dataset, monkeypatch) -> None:
    from ev2hands.losses.lossset import LossOutput

    cfg = compose_train(f"data.root={train_dataset}", "loss.seg_warmup_steps=10")
    module = build_module(cfg, camera=None)
    weighted = {"seg": torch.tensor(2.0), "joints": torch.tensor(10.0)}
    fixed = LossOutput(total=torch.tensor(12.0), terms=dict(weighted), weighted=weighted)
    monkeypatch.setattr(module.loss_set, "forward", lambda outputs, batch: fixed)
    module.train()
    assert module._losses({}, {})[0].item() == pytest.approx(2.0)  # step 0: segmentation only
    module.eval()
    assert module._losses({}, {})[0].item() == pytest.approx(12.0)  # validation: never ramped
