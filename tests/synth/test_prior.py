"""Continuous pose prior, hand-free sequences and the distinct-pose count."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.dataset.pipeline import load_hand_models
from ev2hands.synth.dataset.poses import greedy_cover_size
from ev2hands.synth.motion.actions import ACTIONS, PCA_LIMIT, _calibration_vertices, make_action
from ev2hands.synth.motion.motion import hand_meshes
from ev2hands.synth.motion.prior import check_prior
from ev2hands.synth.motion.subjects import make_subjects
from ev2hands.synth.motion.variety import VariedMotion, draw_variety

PRIOR = {"speed": [1.0, 2.0]}


@pytest.fixture(scope="module")
def models():  # type: ignore[no-untyped-def]
    return load_hand_models(6, False)


def _rr_joints(models, motion, t_us):  # type: ignore[no-untyped-def]
    hm = motion.sample(t_us)
    joints = hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl)[1]
    return joints - joints[:, :, :1]


def test_prior_spreads_the_poses_of_an_action(models) -> None:  # type: ignore[no-untyped-def]
    subject = make_subjects("train", 1)[0]
    plain, reposed = [], []
    for seed in range(24):
        for prior, out in ((None, plain), (PRIOR, reposed)):
            motion = make_action("palm_wave", 0.02, subject, seed, models=models, prior=prior)
            out.append(_rr_joints(models, motion, np.array([0]))[0, 1])  # right hand at t = 0
    # distinct right-hand poses (20 mm cover) over 24 seeds: the prior gives many more (measured 24 vs 10)
    assert greedy_cover_size(np.stack(reposed), 0.02) >= 2 * greedy_cover_size(np.stack(plain), 0.02)


@pytest.mark.parametrize("name", ACTIONS)
def test_prior_keeps_the_action_guarantees(models, name) -> None:  # type: ignore[no-untyped-def]
    subject = make_subjects("train", 2)[1]
    motion = make_action(name, 0.05, subject, 3, models=models, prior=PRIOR)
    hm = motion.sample(motion.timestamps(1000))
    assert np.abs(hm.hand_pose).max() <= PCA_LIMIT + 1e-9
    again = make_action(name, 0.05, subject, 3, models=models, prior=PRIOR)
    np.testing.assert_array_equal(again.sample(hm.t_us).hand_pose, hm.hand_pose)  # seeded
    vertices = _calibration_vertices(models, motion)
    if name not in ("intersection", "occlusion", "clap"):  # side by side: separated along x
        gap = vertices[:, 0, :, 0].min(axis=-1) - vertices[:, 1, :, 0].max(axis=-1)
        assert gap.min() > 0.004
    uv = vertices @ np.array([[485.17, 0, 173.0], [0, 485.17, 130.0], [0, 0, 1]]).T
    uv = uv[..., :2] / uv[..., 2:]
    assert (uv[..., 0] >= 0).all() and (uv[..., 0] < 346).all() and (uv[..., 1] >= 0).all()


def test_prior_leaves_the_action_draws_alone(models) -> None:  # type: ignore[no-untyped-def]
    subject = make_subjects("train", 1)[0]
    plain = make_action("clap", 0.1, subject, 5, models=models)
    reposed = make_action("clap", 0.1, subject, 5, models=models, prior=PRIOR)
    assert not np.allclose(plain.spec.pca0, reposed.spec.pca0)
    np.testing.assert_array_equal(plain.spec.position0, reposed.spec.position0)  # placement unchanged
    np.testing.assert_array_equal(plain.spec.position.amplitude, reposed.spec.position.amplitude)


def test_prior_config_is_checked() -> None:
    with pytest.raises(ValueError, match="unknown keys"):
        check_prior({"fingers": 1})
    with pytest.raises(ValueError, match="speed"):
        check_prior({"speed": [2.0, 1.0]})
    with pytest.raises(ValueError, match="prior"):
        draw_variety({"prior": {"pca_std": -1.0}}, 0)


def test_new_variety_draws_keep_the_old_ones() -> None:
    cfg = {"single_hand_probability": 1.0, "view_probability": 1.0, "view_tilt_deg": [0.0, 10.0]}
    for seed in range(20):
        u = np.random.default_rng(np.random.SeedSequence(seed)).random(12)
        v = draw_variety(cfg, np.random.SeedSequence(seed))
        assert v["tilt_deg"] == pytest.approx(10.0 * u[3]) and v["absent_hand"] == int(u[1] < 0.5)
        assert not v["hand_free"] and not v["prior"]
    free = [draw_variety({**cfg, "hand_free_probability": 1.0}, s) for s in range(5)]
    assert all(v["hand_free"] and v["absent_hand"] is None for v in free)


def test_hand_free_motion_has_no_hand(models) -> None:  # type: ignore[no-untyped-def]
    motion = make_action("palm_wave", 0.05, None, 0, models=models)
    v = dict(draw_variety({}, 0), hand_free=True)
    hm = VariedMotion(motion, v).sample(motion.timestamps(1000))
    assert not hm.present.any()
    assert np.all(hm.transl == 0) and np.all(hm.hand_pose == 0) and np.all(hm.global_orient == 0)


def test_greedy_cover_counts_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 0.1, size=(5, 21, 3))
    poses = np.concatenate([c + rng.normal(0, 0.0005, size=(30, 21, 3)) for c in centres])
    assert greedy_cover_size(poses, 0.005) == 5
    assert greedy_cover_size(poses, 1.0) == 1
    assert greedy_cover_size(poses, 0.0) == len(poses)
    with pytest.raises(ValueError, match="shape"):
        greedy_cover_size(np.zeros((3, 20, 3)), 0.01)


def test_hand_free_sequences_in_a_generated_set(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import h5py
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import generate_dataset
    from ev2hands.synth.dataset.poses import distinct_pose_count

    overrides = [
        "size=tiny",
        "size.sequences_per_shard=3",
        "size.splits.train.num_sequences=3",
        "size.splits.train.duration_s=0.02",
        "size.splits.val.num_sequences=0",
        "size.splits.test.num_sequences=0",
        "progress=false",
        f"output_dir={tmp_path}",
        "variety.hand_free_probability=1",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("generate", overrides=overrides))
    generate_dataset(cfg)
    with h5py.File(tmp_path / "train-00000.h5") as f:
        present, joints = f["gt/present"][()], f["gt/joints"][()]
        labels = f["events/label"][()]
        offsets = f["sequences/event_offset"][()]
    assert not present.any() and np.all(joints == 0)
    assert set(np.unique(labels).tolist()) <= {0, 3}  # background (distractors) and noise only
    assert (np.diff(offsets) > 0).all()  # every hand-free sequence has events (a forced distractor)
    assert distinct_pose_count(tmp_path, count=None)["total"] == 0


def test_min_events_ends_a_clip_early_with_consistent_gt(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import h5py
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import generate_dataset

    overrides = [
        "size=tiny",
        "size.sequences_per_shard=2",
        "size.splits.train.num_sequences=2",
        "size.splits.train.duration_s=0.06",
        "+size.splits.train.min_events=1500",
        "size.splits.val.num_sequences=0",
        "size.splits.test.num_sequences=0",
        "variety.hand_free_probability=0",
        "variety.slow_probability=0",
        "variety.pause_probability=0",
        "variety.single_hand_probability=0",
        "variety.distance_scale=[0.9,1.0]",
        "progress=false",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("generate", overrides=[*overrides, f"output_dir={tmp_path}/a"]))
    generate_dataset(cfg)
    cfg["output_dir"] = f"{tmp_path}/b"
    generate_dataset(cfg)
    path_a, path_b = tmp_path / "a" / "train-00000.h5", tmp_path / "b" / "train-00000.h5"
    assert path_a.read_bytes() == path_b.read_bytes()  # deterministic, byte for byte
    with h5py.File(path_a) as f:
        duration = f["sequences/duration_us"][()]
        start = f["sequences/t_start_us"][()]
        event_offset, gt_offset = f["sequences/event_offset"][()], f["sequences/gt_offset"][()]
        event_t, gt_t = f["events/t"][()], f["gt/t"][()]
    assert (duration < 60_000).any()  # some clip stopped early
    for s in range(2):
        events = event_t[event_offset[s] : event_offset[s + 1]] - start[s]
        gts = gt_t[gt_offset[s] : gt_offset[s + 1]] - start[s]
        if duration[s] < 60_000:  # stopped once it had enough events (checked every 4 sub-frames)
            assert 1500 <= len(events)
        assert events.max() <= duration[s] and gts.max() <= duration[s] < gts.max() + 1000  # GT to the end
