"""Procedural actions, MotionSequence sampling, subjects and splits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ev2hands.synth.motion.actions import ACTIONS, DAVIS346_K, DAVIS346_SIZE, PCA_LIMIT, make_action
from ev2hands.synth.motion.motion import continuous_rotvec, matrix_to_rotvec, rotvec_to_matrix, unwrap_rotvec
from ev2hands.synth.motion.subjects import SPLITS, make_subject, make_subjects, split_of_subject

DURATION_S = 2.0


@pytest.fixture(scope="module")
def models():
    from ev2hands.hands.layer import load_hand_model

    return tuple(load_hand_model(side, num_pca_comps=6, flat_hand_mean=False) for side in ("left", "right"))


@pytest.fixture(scope="module")
def subject():
    return make_subjects("train", 3, seed=0)[2]


@pytest.fixture(scope="module")
def sequences(models, subject):
    return {name: make_action(name, DURATION_S, subject, seed=3, models=models) for name in ACTIONS}


@pytest.fixture(scope="module")
def dense(models, sequences):
    """Per action: HandMotion at 1 kHz, and vertices/joints at 200 Hz."""
    out = {}
    for name, seq in sequences.items():
        motion = seq.sample(seq.timestamps(1000.0))
        coarse = seq.sample(seq.timestamps(200.0))
        vertices, joints = coarse.to_meshes(models)
        out[name] = (motion, coarse, vertices, joints)
    return out


def _palm_normal(joints: np.ndarray) -> np.ndarray:
    """Palm normal from posed OpenPose joints (T,2,21,3) with the chirality rule of actions.hand_geometry."""
    f = joints[:, :, 9] - joints[:, :, 0]
    thumb = joints[:, :, 5] - joints[:, :, 17]
    n_left = np.cross(f[:, 0], thumb[:, 0])
    n_right = np.cross(thumb[:, 1], f[:, 1])
    n = np.stack([n_left, n_right], axis=1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def test_actions_tuple_and_unknown_name(models):
    assert len(ACTIONS) == 8 and len(set(ACTIONS)) == 8
    with pytest.raises(ValueError, match="valid actions: palm_wave, dorsal_wave"):
        make_action("jazz_hands", 1.0, models=models)


@pytest.mark.parametrize("duration", [-1.0, 0.0, float("nan"), "long"])
def test_bad_duration(models, duration):
    with pytest.raises(ValueError, match="duration_s"):
        make_action("clap", duration, models=models)


def test_bad_parameters(models):
    with pytest.raises(ValueError, match="unknown parameter"):
        make_action("clap", 1.0, models=models, wobble=3)
    with pytest.raises(ValueError, match="'frequency' must be finite"):
        make_action("palm_wave", 1.0, models=models, frequency=float("nan"))
    with pytest.raises(ValueError, match="amplitude"):
        make_action("articulation", 1.0, models=models, amplitude=5.0)


def test_sample_shapes_and_metadata(sequences, subject):
    seq = sequences["palm_wave"]
    assert seq.duration_us == 2_000_000 and seq.action == "palm_wave" and seq.subject_id == subject.id
    motion = seq.sample(np.array([0, 500_000, 2_000_000], dtype=np.int64))
    assert motion.global_orient.shape == (3, 2, 3)
    assert motion.hand_pose.shape == (3, 2, seq.num_pca_comps) == (3, 2, 6)
    assert motion.betas.shape == (3, 2, 10) and motion.transl.shape == (3, 2, 3)
    assert motion.present.dtype == bool and motion.present.all()
    # Both hands share the subject's shape.
    np.testing.assert_allclose(motion.betas[:, 0], motion.betas[:, 1])
    np.testing.assert_allclose(motion.betas[0, 0], subject.betas)


def test_sample_rejects_bad_times(sequences):
    seq = sequences["clap"]
    with pytest.raises(ValueError, match="must lie in"):
        seq.sample(np.array([-1]))
    with pytest.raises(ValueError, match="must lie in"):
        seq.sample(np.array([seq.duration_us + 1]))
    with pytest.raises(ValueError, match="integer microseconds"):
        seq.sample(np.array([0.5]))


@pytest.mark.parametrize("name", ACTIONS)
def test_smooth_c1(dense, name):
    """1 kHz samples: second differences stay tiny (bounded acceleration ⇒ no jumps, C1 velocity)."""
    motion, _, _, _ = dense[name]
    dt = 1e-3
    for field, max_accel in (("global_orient", 400.0), ("transl", 20.0), ("hand_pose", 400.0)):
        values = getattr(motion, field)
        second = np.abs(np.diff(values, n=2, axis=0)) / dt**2
        assert second.max() < max_accel, (name, field, second.max())
        first = np.abs(np.diff(values, axis=0)).max()
        assert first < 0.05, (name, field, first)  # no pose jump between consecutive 1 ms samples


@pytest.mark.parametrize("name", ACTIONS)
def test_joints_move_continuously(dense, name):
    _, _, _, joints = dense[name]
    step = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max()
    assert step < 0.02  # < 2 cm per 5 ms (< 4 m/s)
    assert step > 1e-5  # it does move


@pytest.mark.parametrize("name", ACTIONS)
def test_pca_bounded(dense, name):
    motion, _, _, _ = dense[name]
    assert np.abs(motion.hand_pose).max() <= PCA_LIMIT + 1e-9


@pytest.mark.parametrize("name", ACTIONS)
def test_hands_in_view(dense, name):
    _, _, vertices, _ = dense[name]
    assert vertices[..., 2].min() > 0.2
    uv = vertices @ DAVIS346_K.T
    uv = uv[..., :2] / uv[..., 2:]
    width, height = DAVIS346_SIZE
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
    assert inside.mean() > 0.995, inside.mean()
    assert inside.mean(axis=-1).min() > 0.9  # every hand, every frame, mostly visible


@pytest.mark.parametrize("name", [a for a in ACTIONS if a != "intersection"])
def test_no_interpenetration(dense, sequences, name):
    _, _, vertices, _ = dense[name]
    axis = np.array([0.0, 0.0, 1.0]) if name == "occlusion" else np.array([1.0, 0.0, 0.0])
    along = vertices @ axis
    gap_ab = along[:, 1].min(axis=-1) - along[:, 0].max(axis=-1)
    gap_ba = along[:, 0].min(axis=-1) - along[:, 1].max(axis=-1)
    # A separating plane exists at every sampled time.
    assert np.maximum(gap_ab, gap_ba).min() > 0.001, name
    tree = cKDTree(vertices[0, 0])
    for t in range(0, len(vertices), 10):
        tree = cKDTree(vertices[t, 0])
        assert tree.query(vertices[t, 1])[0].min() > 0.001


def test_intersection_penetrates(dense):
    _, _, vertices, _ = dense["intersection"]
    along = vertices[..., 0]
    overlap = np.minimum(along[:, 0].max(axis=-1), along[:, 1].max(axis=-1)) - np.maximum(
        along[:, 0].min(axis=-1), along[:, 1].min(axis=-1)
    )
    assert overlap.max() > 0.015  # the hands overlap by > 1.5 cm along x
    distances = [cKDTree(vertices[t, 0]).query(vertices[t, 1])[0].min() for t in range(0, len(vertices), 5)]
    assert min(distances) < 0.004


def test_palm_and_dorsal_face_camera(dense):
    _, _, _, joints = dense["palm_wave"]
    assert (_palm_normal(joints)[..., 2] < -0.5).all()  # palm normal points toward the camera (−z)
    _, _, _, joints = dense["dorsal_wave"]
    assert (_palm_normal(joints)[..., 2] > 0.5).all()


def test_waves_wave(dense):
    for name in ("palm_wave", "dorsal_wave"):
        _, _, _, joints = dense[name]
        finger = joints[:, :, 9] - joints[:, :, 0]
        angle = np.arctan2(finger[..., 0], -finger[..., 1])
        assert np.ptp(angle, axis=0).min() > np.deg2rad(20), name


def test_wrist_rotation_is_pronation(dense):
    _, _, _, joints = dense["wrist_rotation"]
    normal = _palm_normal(joints)
    swing = np.arccos(np.clip(np.sum(normal * normal[:1], axis=-1), -1, 1)).max(axis=0)
    assert swing.min() > np.deg2rad(90)
    finger = joints[:, :, 9] - joints[:, :, 0]
    finger /= np.linalg.norm(finger, axis=-1, keepdims=True)
    assert (finger[..., 1] < -0.8).all()  # fingers stay up: the rotation is about the forearm axis


def test_articulation_moves_fingers(dense):
    motion, _, _, _ = dense["articulation"]
    assert np.ptp(motion.hand_pose[:, :, 0], axis=0).min() > 1.0
    assert np.ptp(dense["palm_wave"][0].hand_pose, axis=0).max() < 0.5


def test_clap_brings_palms_together(dense):
    _, _, vertices, joints = dense["clap"]
    gap = vertices[:, 0, :, 0].min(axis=-1) - vertices[:, 1, :, 0].max(axis=-1)
    assert 0.001 < gap.min() < 0.01  # close contact, no penetration
    assert gap.max() > 0.04  # and apart again
    normal = _palm_normal(joints)
    assert (normal[:, 1, 0] > 0.7).all() and (normal[:, 0, 0] < -0.7).all()  # palms face each other


def test_occlusion_depth_order_and_overlap(dense, sequences):
    _, _, vertices, joints = dense["occlusion"]
    z = vertices[..., 2]
    front = int(np.argmin(z.mean(axis=(0, 2))))
    assert (z[:, front].max(axis=-1) < z[:, 1 - front].min(axis=-1)).all()
    uv = joints @ DAVIS346_K.T
    uv = uv[..., :2] / uv[..., 2:]
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    overlap_x = np.minimum(hi[:, 0, 0], hi[:, 1, 0]) - np.maximum(lo[:, 0, 0], lo[:, 1, 0])
    width_x = hi[:, 1 - front, 0] - lo[:, 1 - front, 0]
    assert (overlap_x / width_x).max() > 0.8  # the front hand covers the back hand at some time


def test_deterministic_and_seeded(models, subject):
    a = make_action("free_style", 1.0, subject, seed=5, models=models)
    b = make_action("free_style", 1.0, subject, seed=5, models=models)
    c = make_action("free_style", 1.0, subject, seed=6, models=models)
    t = a.timestamps(100.0)
    np.testing.assert_array_equal(a.sample(t).transl, b.sample(t).transl)
    assert np.abs(a.sample(t).global_orient - c.sample(t).global_orient).max() > 0.05


def test_explicit_parameters_used(models):
    slow = make_action("palm_wave", 2.0, seed=1, models=models, frequency=0.5, distance=0.7)
    fast = make_action("palm_wave", 2.0, seed=1, models=models, frequency=2.0, distance=0.7)
    t = slow.timestamps(500.0)
    wrist_z = slow.sample(t).transl[:, :, 2] + slow.geometry.j0[None, :, 2]
    assert abs(wrist_z.mean() - 0.7) < 0.02
    speed_slow = np.abs(np.diff(slow.sample(t).global_orient, axis=0)).mean()
    speed_fast = np.abs(np.diff(fast.sample(t).global_orient, axis=0)).mean()
    assert 3.0 < speed_fast / speed_slow < 5.0


def test_time_scale_reproduces_official_compression(sequences):
    seq = sequences["wrist_rotation"]
    official = seq.with_time_scale(1.0 / 33.3)
    assert official.duration_us == round(2_000_000 / 33.3)
    t_real = np.array([0, 333_000, 999_000], dtype=np.int64)
    a = seq.sample(t_real)
    b = official.sample(np.round(t_real / 33.3).astype(np.int64))
    np.testing.assert_allclose(a.global_orient, b.global_orient, atol=2e-3)
    with pytest.raises(ValueError, match="time_scale"):
        seq.with_time_scale(0.0)


def test_sampling_is_vectorised_and_consistent(sequences):
    seq = sequences["free_style"]
    t = seq.timestamps(1000.0)
    full = seq.sample(t)
    one = seq.sample(t[123:124])
    np.testing.assert_allclose(full.global_orient[123], one.global_orient[0], atol=1e-12)


def test_to_meshes_marks_absent_hands(models, sequences):
    motion = sequences["clap"].sample(np.array([0, 1000]))
    present = motion.present.copy()
    present[1, 0] = False
    hm = type(motion)(
        motion.t_us, motion.global_orient, motion.hand_pose, motion.betas, motion.transl, present
    )
    vertices, joints = hm.to_meshes(models)
    assert vertices.shape[:2] == (2, 2) and joints.shape == (2, 2, 21, 3)
    assert np.isnan(vertices[1, 0]).all() and np.isfinite(vertices[0]).all()


def test_rotvec_continuity_through_pi():
    angles = np.linspace(2.5, 3.8, 200)  # crosses π
    axis = np.array([0.0, 0.6, 0.8])
    principal = matrix_to_rotvec(rotvec_to_matrix(angles[:, None] * axis))
    assert np.abs(np.diff(principal, axis=0)).max() > 1.0  # the principal branch jumps
    smooth = unwrap_rotvec(principal)
    assert np.abs(np.diff(smooth, axis=0)).max() < 0.02
    np.testing.assert_allclose(rotvec_to_matrix(smooth), rotvec_to_matrix(angles[:, None] * axis), atol=1e-9)
    np.testing.assert_allclose(continuous_rotvec(principal[-1], smooth[-2]), smooth[-1], atol=1e-9)


def test_subjects_disjoint_splits():
    subjects = {split: make_subjects(split, 20, seed=0) for split in SPLITS}
    ids = {split: {s.id for s in subs} for split, subs in subjects.items()}
    assert (
        not (ids["train"] & ids["val"])
        and not (ids["train"] & ids["test"])
        and not (ids["val"] & ids["test"])
    )
    for split, subs in subjects.items():
        assert all(split_of_subject(s.id) == split == s.split for s in subs)
    betas = {split: np.stack([s.betas for s in subs]) for split, subs in subjects.items()}
    # The k-th subject of each split is not the same person (different random streams).
    assert np.abs(betas["train"] - betas["val"]).min(axis=1).max() > 0
    assert not np.isclose(betas["train"][:, None], betas["test"][None]).all(axis=-1).any()
    # Deterministic and reproducible by id.
    again = make_subjects("val", 20, seed=0)
    np.testing.assert_array_equal(betas["val"], np.stack([s.betas for s in again]))
    np.testing.assert_array_equal(make_subject(subjects["test"][4].id).betas, subjects["test"][4].betas)
    for subs in subjects.values():
        for s in subs:
            assert s.betas.shape == (10,) and np.abs(s.betas).max() <= 2.0
            assert s.skin_albedo.shape == (3,) and (0 <= s.skin_albedo).all() and (s.skin_albedo <= 1).all()


def test_subject_bad_input():
    with pytest.raises(ValueError, match="split"):
        make_subjects("dev", 3)
    with pytest.raises(ValueError, match="outside every split"):
        split_of_subject(-5)
    with pytest.raises(ValueError, match="count"):
        make_subjects("train", -1)
