"""The study's configuration (docs/results_cpu.md): scale=cpu_study holds for every Table 3 preset."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parents[2] / "conf"
PRESETS = sorted(p.stem for p in (CONF / "experiment").glob("ablation_*.yaml"))


@pytest.fixture(scope="module")
def composed():
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        overrides = ["scale=cpu_study", "seed=2"]
        yield {
            p: compose("train", overrides=[f"+experiment={p}", *overrides], return_hydra_config=True)
            for p in PRESETS
        }


def test_every_table3_preset_gets_the_study_schedule(composed) -> None:
    assert PRESETS == [f"ablation_{k}" for k in ("att", "ec", "ial", "lnes", "raw", "seg", "switches")]
    for preset, cfg in composed.items():
        assert cfg.name == preset and cfg.seed == 2
        assert cfg.data.root.endswith("/data/synthetic/demo"), preset
        augment = cfg.augment
        geometric = (augment.rotate_deg, augment.tilt_deg, augment.mirror_prob, augment.noise_fraction)
        assert geometric == (0, 0, 0, 0), preset
        assert (cfg.data.window, cfg.data.count, cfg.data.count_stride) == ("count", 2048, 512), preset
        assert (cfg.data.batch_size, cfg.data.max_val_windows) == (16, 400), preset
        assert cfg.representation.num_points == 1024, preset
        assert (cfg.trainer.max_steps, cfg.trainer.val_check_interval) == (1000, 250), preset
        assert cfg.trainer.max_time == "00:00:16:00", preset
        w = cfg.loss.weights
        assert (w.joints, w.joints_rel, w.mano_orient, w.mano_pose, w.mano_shape, w.mano_transl) == (
            0.03, 0.5, 0.0, 0.0, 0.0, 0.0
        ), preset  # fmt: skip
    # the switches stay the presets': L_seg and IAL weights follow seg / ial, not the scale
    assert composed["ablation_ec"].loss.weights.seg == 0.0
    assert composed["ablation_seg"].loss.weights.seg == 1.0
    assert composed["ablation_seg"].loss.weights.intersection == 0.0
    assert composed["ablation_ial"].loss.weights.intersection == 100.0
    assert composed["ablation_lnes"].representation.name == "lnes"
    switches = composed["ablation_switches"]  # the full model plus the switches beyond the paper that won
    assert (switches.attention.name, switches.rotation.name) == ("feature_wise_concat", "rot6d")
    assert switches.model.net.seg_key_grad is False and switches.model.net.global_context is True
    assert list(switches.loss.seg_class_weights) == [1.0, 1.0, 1.0, 1.0]
    assert (switches.loss.weights.seg, switches.loss.weights.intersection) == (1.0, 100.0)


def test_sweep_subdirs_are_distinct_per_job(composed) -> None:
    """Hydra numbers every job of a sweep; the subdir starts with that number, so seeds never share one."""
    subdir = OmegaConf.to_container(composed["ablation_ec"].hydra.sweep, resolve=False)["subdir"]
    assert subdir.startswith("${hydra.job.num}_"), subdir
