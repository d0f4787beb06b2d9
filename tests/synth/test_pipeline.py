"""Simulation pipeline: label alignment, both hands per action, determinism, exact GT, bad motion."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ev2hands.synth.dataset.pipeline import build_scene, iter_sequence, load_hand_models, simulate_sequence
from ev2hands.synth.motion.actions import ACTIONS, make_action
from ev2hands.synth.motion.motion import MotionSequence
from ev2hands.synth.motion.subjects import make_subjects
from ev2hands.synth.render.camera import PinholeCamera

CAM = PinholeCamera.davis346()


@pytest.fixture(scope="module")
def models():
    return load_hand_models(6, False)


@pytest.fixture(scope="module")
def subject():
    return make_subjects("train", 1, seed=0)[0]


@pytest.fixture(scope="module")
def wave(models, subject):
    motion = make_action("palm_wave", 0.04, subject, seed=2, models=models)
    result = simulate_sequence(motion, subject, None, CAM, None, 7, models=models)
    return motion, result


def test_events_labelled_left_lie_in_the_left_mask_at_their_time(wave, models, subject) -> None:
    motion, result = wave
    ev = result.events
    assert ev.size > 1000 and np.all(np.diff(ev["t"]) >= 0)
    counts = np.bincount(ev["label"], minlength=3)
    assert counts[1] > 100 and counts[2] > 100
    scene, _ = build_scene(motion, subject, None, CAM, 7, models)
    rng = np.random.default_rng(0)
    hits = {1: [0, 0], 2: [0, 0]}
    for t in rng.choice(np.unique(ev["t"][ev["label"] > 0]), 25, replace=False):
        label_map = scene.render(scene.geometry(np.array([t])), 0).label
        pad = np.pad(label_map, 1)
        # the event pixel or one of its 4-neighbours carries the label at the event's own timestamp
        near = [
            pad[1 + dy : 1 + dy + CAM.height, 1 + dx : 1 + dx + CAM.width]
            for dy, dx in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))
        ]
        sel = ev[ev["t"] == t]
        for side in (1, 2):
            mine = sel[sel["label"] == side]
            inside = np.zeros(mine.size, bool)
            for m in near:
                inside |= m[mine["y"], mine["x"]] == side
            hits[side][0] += int(inside.sum())
            hits[side][1] += mine.size
    for side in (1, 2):
        assert hits[side][1] > 20
        assert hits[side][0] / hits[side][1] >= 0.99, hits


def test_gt_is_the_rendered_pose(wave, models) -> None:
    from ev2hands.synth.motion.motion import hand_meshes

    motion, result = wave
    gt = result.gt
    assert np.array_equal(gt["t_us"], np.arange(0, 40_001, 1000))
    hm = motion.sample(gt["t_us"])
    _, joints = hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl, hm.present)
    np.testing.assert_allclose(gt["joints"], joints, atol=1e-6)
    assert gt["joints"].shape == (41, 2, 21, 3) and gt["hand_pose"].shape == (41, 2, 6)
    assert gt["present"].all()
    np.testing.assert_array_equal(gt["hand_pose"], hm.hand_pose.astype(np.float32))


def test_subframes_respect_the_motion_bound(wave) -> None:
    _, result = wave
    assert result.stats["num_unresolved"] == 0
    assert result.stats["max_disp_px"] <= 0.5 + 1e-9
    assert result.stats["num_subframes"] == result.subframe_t.size  # the first one initialises ESIM
    assert np.all(np.diff(result.subframe_t) > 0)


def test_deterministic_same_seed_byte_identical(wave, models, subject) -> None:
    motion, result = wave
    again = simulate_sequence(motion, subject, None, CAM, None, 7, models=models)
    assert again.events.tobytes() == result.events.tobytes()
    other = simulate_sequence(motion, subject, None, CAM, None, 8, models=models)
    assert other.events.tobytes() != result.events.tobytes()


def test_streams_in_chunks(models, subject) -> None:
    motion = make_action("clap", 0.03, subject, seed=0, models=models)
    chunks = list(
        iter_sequence(
            motion,
            subject,
            {"distractors_max": 0},
            CAM,
            None,
            0,
            models=models,
            sampling_cfg={"chunk_us": 10_000},
        )
    )
    assert len(chunks) == 3
    ts = np.concatenate([c.events["t"] for c in chunks])
    assert np.all(np.diff(ts) >= 0)
    assert np.concatenate([c.gt_t for c in chunks]).tolist() == list(range(0, 30_001, 1000))


@pytest.mark.parametrize("action", ACTIONS)
def test_each_action_produces_events_from_both_hands(action, models, subject) -> None:
    motion = make_action(action, 0.025, subject, seed=3, models=models)
    result = simulate_sequence(motion, subject, {"distractors_max": 0}, CAM, None, 1, models=models)
    counts = np.bincount(result.events["label"], minlength=3)
    assert counts[1] > 50 and counts[2] > 50, (action, counts)


def test_time_scale_passes_through(models, subject) -> None:
    motion = make_action("palm_wave", 0.1, subject, seed=0, models=models)
    result = simulate_sequence(
        motion, subject, {"distractors_max": 0}, CAM, None, 0, models=models, time_scale=0.03
    )
    assert result.gt["t_us"][-1] == 3000
    # 3 ms hold 100 ms of motion: many sub-frames (3 ms of real-time motion would need one or two).
    assert result.stats["num_subframes"] > 5


class _NaNMotion(MotionSequence):
    def _evaluate(self, t):
        n = len(t)
        transl = np.full((n, 2, 3), np.nan)
        return np.zeros((n, 2, 3)), np.zeros((n, 2, 6)), np.zeros((n, 2, 10)), transl, np.ones((n, 2), bool)


def test_nan_motion_is_a_clear_error(models, subject) -> None:
    motion = _NaNMotion(action="broken", subject_id=0, num_pca_comps=6, native_duration_s=0.01)
    with pytest.raises(ValueError, match="non-finite transl"):
        simulate_sequence(motion, subject, None, CAM, None, 0, models=models)


def test_bad_configs(models, subject) -> None:
    motion = make_action("clap", 0.01, subject, seed=0, models=models)
    with pytest.raises(ValueError, match="esim config: unknown keys"):
        simulate_sequence(motion, subject, None, CAM, {"threshold": 0.2}, 0, models=models)
    with pytest.raises(ValueError, match="gt_rate_hz"):
        simulate_sequence(motion, subject, None, CAM, None, 0, models=models, gt_rate_hz=100)


class _NoHands(MotionSequence):
    def _evaluate(self, t):
        n = len(t)
        z = np.zeros((n, 2, 3))
        return z, np.zeros((n, 2, 6)), np.zeros((n, 2, 10)), z, np.zeros((n, 2), bool)


def test_moving_distractors_produce_background_events(models, subject) -> None:
    motion = _NoHands(action="empty", subject_id=0, num_pca_comps=6, native_duration_s=0.05)
    cfg = {"distractors_max": 2, "distractor_probability": 1.0, "light_drift": False}
    result = simulate_sequence(motion, subject, cfg, CAM, None, 4, models=models)
    assert result.events.size > 100 and np.all(result.events["label"] == 0)
    static = simulate_sequence(
        motion, subject, {"distractors_max": 0, "light_drift": False}, CAM, None, 4, models=models
    )
    assert static.events.size == 0  # a static background alone never fires


def test_hand_models_from_config_follows_model_path(tmp_path, monkeypatch) -> None:
    """``hand_model.model_path`` reaches the real-MANO loader (the stand-in written in MANO's layout)."""
    monkeypatch.setenv("EV2HANDS_CACHE_DIR", str(tmp_path / "cache"))
    from ev2hands.hands.standin import write_standin_pickle
    from ev2hands.synth.dataset.pipeline import hand_models_from_config

    for side, name in (("right", "MANO_RIGHT.pkl"), ("left", "MANO_LEFT.pkl")):
        write_standin_pickle(tmp_path / name, side)
    config = {"num_pca_comps": 6, "flat_hand_mean": False, "model_path": str(tmp_path)}
    left, right = hand_models_from_config(config)
    default_left, default_right = hand_models_from_config({**config, "model_path": None})
    assert (left.name, right.name) == ("mano", "mano")
    assert (left.side, right.side) == ("left", "right")
    assert default_right.name != "mano"
    # the file holds the same hand as the embedded default, so both paths pose it identically
    pose = torch.full((1, 6), 0.5)
    assert torch.allclose(right(hand_pose=pose).vertices, default_right(hand_pose=pose).vertices, atol=1e-6)
    assert torch.allclose(left(hand_pose=pose).vertices, default_left(hand_pose=pose).vertices, atol=1e-6)
