"""Scene variety (single hand, viewpoint, distance, slow motion, pauses): the GT follows the transform."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.dataset.pipeline import load_hand_models
from ev2hands.synth.motion.actions import DAVIS346_K, DAVIS346_SIZE, make_action
from ev2hands.synth.motion.motion import hand_meshes
from ev2hands.synth.motion.subjects import make_subjects
from ev2hands.synth.motion.variety import VariedMotion, apply_variety, draw_variety, rotation_xyz

NEUTRAL = {
    "absent_hand": None,
    "tilt_deg": 0.0,
    "yaw_deg": 0.0,
    "roll_deg": 0.0,
    "distance_scale": 1.0,
    "speed": 1.0,
    "pause_s": 0.0,
    "pause_at": 0.5,
}


@pytest.fixture(scope="module")
def setup():  # type: ignore[no-untyped-def]
    models = load_hand_models(6, False)
    subject = make_subjects("train", 1)[0]
    motion = make_action("palm_wave", 0.4, subject, seed=1, models=models)
    return models, motion


def _joints(models, motion, t_us):  # type: ignore[no-untyped-def]
    hm = motion.sample(t_us)
    return hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl)[1], hm


def test_viewpoint_and_distance_move_the_hands_rigidly(setup) -> None:  # type: ignore[no-untyped-def]
    models, motion = setup
    v = dict(NEUTRAL, tilt_deg=40.0, yaw_deg=-20.0, roll_deg=10.0, distance_scale=1.4)
    varied = VariedMotion(motion, v)
    t = motion.timestamps(1000)[::37]
    j_in, _ = _joints(models, motion, t)
    j_out, _ = _joints(models, varied, t)
    r = rotation_xyz(40.0, -20.0, 10.0)
    expected = (j_in - varied.pivot) @ r.T + 1.4 * varied.pivot
    np.testing.assert_allclose(j_out, expected, atol=2e-5)  # metres: MANO parameters transformed exactly
    go = varied.sample(t).global_orient
    assert np.all(np.linalg.norm(np.diff(go, axis=0), axis=-1) < 0.5)  # continuous axis-angle


def test_single_hand_sequence(setup) -> None:  # type: ignore[no-untyped-def]
    models, motion = setup
    varied = VariedMotion(motion, dict(NEUTRAL, absent_hand=0))
    t = motion.timestamps(1000)[::50]
    hm = varied.sample(t)
    assert not hm.present[:, 0].any() and hm.present[:, 1].all()
    assert np.all(hm.transl[:, 0] == 0) and np.all(hm.global_orient[:, 0] == 0)
    j_in, _ = _joints(models, motion, t)
    j_out, _ = _joints(models, varied, t)
    np.testing.assert_allclose(j_out[:, 1], j_in[:, 1], atol=1e-6)


def test_slow_motion_and_pause(setup) -> None:  # type: ignore[no-untyped-def]
    models, motion = setup
    slow = VariedMotion(motion, dict(NEUTRAL, speed=0.5))
    t = motion.timestamps(1000)[: motion.duration_us // 2000 : 20]
    j_slow, _ = _joints(models, slow, 2 * t)
    j_in, _ = _joints(models, motion, t)
    np.testing.assert_allclose(j_slow, j_in, atol=1e-4)  # the same motion at half speed
    paused = VariedMotion(motion, dict(NEUTRAL, pause_s=0.1, pause_at=0.5))
    tt = motion.timestamps(1000)
    j, _ = _joints(models, paused, tt)
    speed = np.linalg.norm(np.diff(j, axis=0), axis=-1).max(axis=(1, 2)) * 1000  # m/s, fastest joint
    still = speed < 0.02
    assert still.sum() >= 40  # ≥ 40 ms nearly still around the pause
    assert np.flatnonzero(still).min() > 100 and np.flatnonzero(still).max() < 300
    assert speed[:50].max() > 0.1  # moving before it


def test_apply_variety_keeps_hands_in_view_and_is_deterministic(setup) -> None:  # type: ignore[no-untyped-def]
    models, motion = setup
    cfg = {
        "view_probability": 1.0,
        "view_tilt_deg": [45.0, 60.0],
        "distance_scale": [0.7, 0.75],
        "single_hand_probability": 0.0,
    }
    varied = apply_variety(motion, cfg, np.random.SeedSequence(4), models)
    assert draw_variety(cfg, np.random.SeedSequence(4)) == draw_variety(cfg, np.random.SeedSequence(4))
    hm = varied.sample(motion.timestamps(100))
    verts = hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl)[0]
    uv = verts @ DAVIS346_K.T
    uv = uv[..., :2] / uv[..., 2:]
    assert np.all((uv[..., 0] >= 0) & (uv[..., 0] < DAVIS346_SIZE[0]))
    assert np.all((uv[..., 1] >= 0) & (uv[..., 1] < DAVIS346_SIZE[1]))
    assert apply_variety(motion, {}, np.random.SeedSequence(4), models) is motion  # neutral: unchanged


def test_draw_frequencies_and_bad_config() -> None:
    cfg = {
        "single_hand_probability": 0.3,
        "view_probability": 0.5,
        "slow_probability": 0.2,
        "speed": [0.3, 0.5],
    }
    draws = [draw_variety(cfg, np.random.SeedSequence(s)) for s in range(600)]
    assert np.mean([d["absent_hand"] is not None for d in draws]) == pytest.approx(0.3, abs=0.06)
    assert np.mean([d["speed"] < 1 for d in draws]) == pytest.approx(0.2, abs=0.05)
    assert {d["absent_hand"] for d in draws} == {None, 0, 1}
    with pytest.raises(ValueError, match="unknown keys"):
        draw_variety({"fog": 1}, 0)
    with pytest.raises(ValueError, match="single_hand_probability"):
        draw_variety({"single_hand_probability": 1.5}, 0)
    with pytest.raises(ValueError, match="view_tilt_deg"):
        draw_variety({"view_tilt_deg": [10.0, -10.0]}, 0)


def test_generator_applies_variety_per_sequence_and_ideal_turns_it_off(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import h5py
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import generate_dataset, variety_enabled

    micro = [
        "size=tiny",
        "size.sequences_per_shard=2",
        "size.splits.train.num_sequences=2",
        "size.splits.train.duration_s=0.02",
        "size.splits.val.num_sequences=0",
        "size.splits.test.num_sequences=0",
        "scene.distractors_max=0",
        "progress=false",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(
            compose(
                "generate", overrides=[*micro, f"output_dir={tmp_path}", "variety.single_hand_probability=1"]
            )
        )
        ideal = OmegaConf.to_container(
            compose("generate", overrides=[*micro, "output_dir=/x", "sensor=ideal"])
        )
    assert variety_enabled(cfg) and not variety_enabled(ideal)
    generate_dataset(cfg)
    with h5py.File(tmp_path / "train-00000.h5") as f:
        present, seq = f["gt/present"][()], f["gt/sequence"][()]
        labels = f["events/label"][()]
    for s in (0, 1):
        p = present[seq == s]
        assert p.any(axis=0).sum() == 1  # exactly one hand in each sequence
    assert len(set(np.unique(labels)) & {1, 2}) >= 1


def test_quick_size_has_the_variety_with_its_own_overrides() -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import plan_dataset, variety_config, variety_enabled

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        quick = OmegaConf.to_container(compose("generate", overrides=["size=quick"]))
        off = OmegaConf.to_container(compose("generate", overrides=["size=quick", "variety.enabled=false"]))
        paper = OmegaConf.to_container(compose("generate", overrides=["size=paper"]))
    assert variety_enabled(quick) and variety_enabled(paper) and not variety_enabled(off)
    v = variety_config(quick)
    assert v["slow_probability"] == 0 and v["pause_probability"] == 0 and v["prior_probability"] == 1
    assert v["prior"]["speed"] == [1.0, 2.0] and v["prior"]["pca_std"] == quick["variety"]["prior"]["pca_std"]
    assert v["hand_free_probability"] > 0 and v["single_hand_probability"] > 0  # presence sees "no hand"
    paper_variety = variety_config(paper)
    assert paper_variety["hand_free_probability"] > 0 and paper_variety["prior_probability"] > 0
    train = [q for s in plan_dataset(quick) if s.split == "train" for q in s.sequences]
    assert train and all(q.min_events == 2048 for q in train)


def test_pretrain_size_is_quick_with_four_times_the_training_clips() -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import plan_dataset, variety_config

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        quick = OmegaConf.to_container(compose("generate", overrides=["size=quick"]))
        pretrain = OmegaConf.to_container(compose("generate", overrides=["size=pretrain"]))
    assert pretrain["size"]["name"] == "pretrain"
    assert variety_config(pretrain) == variety_config(quick)  # the same mix
    for split in ("val", "test"):
        assert pretrain["size"]["splits"][split] == quick["size"]["splits"][split]
    shards = {name: plan_dataset(cfg) for name, cfg in (("quick", quick), ("pretrain", pretrain))}
    clips = {name: sum(len(s.sequences) for s in plan if s.split == "train") for name, plan in shards.items()}
    assert clips["pretrain"] == 4 * clips["quick"] == 4608
    subjects = {q.subject_id for s in shards["pretrain"] if s.split == "train" for q in s.sequences}
    assert len(subjects) == 768
