"""InterHand2.6M MANO loader: camera transform, 5 fps → N fps interpolation, sequence splits, bad json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from ev2hands.synth.motion.interhand import (
    CAPTURE_FPS,
    interhand_sequences,
    load_interhand_cameras,
    load_interhand_mano,
)
from ev2hands.synth.motion.motion import hand_meshes

FIXTURES = Path(__file__).resolve().parent / "fixtures"
MANO_JSON = FIXTURES / "InterHand2.6M_test_MANO_NeuralAnnot.json"
CAMERA_JSON = FIXTURES / "InterHand2.6M_test_camera.json"
DATA_JSON = FIXTURES / "InterHand2.6M_test_data.json"


@pytest.fixture(scope="module")
def models45():
    from ev2hands.hands.layer import load_hand_model

    return tuple(load_hand_model(side, num_pca_comps=45, flat_hand_mean=False) for side in ("left", "right"))


@pytest.fixture(scope="module")
def raw():
    return json.loads(MANO_JSON.read_text())["0"], json.loads(CAMERA_JSON.read_text())["0"]


@pytest.fixture(scope="module")
def sequences(models45):
    return interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "400002", models=models45, num_pca_comps=45)


def _world_meshes(models, hand: dict, side: int) -> np.ndarray:
    """Vertices of one annotated hand in world coordinates, straight from the json values."""
    model = models[side]
    pose = np.asarray(hand["pose"])
    mean = model.pca_to_axis_angle(torch.zeros(1, 45, dtype=torch.float64)).double().numpy()[0]
    coeffs = model.axis_angle_to_pca(torch.as_tensor(pose[None, 3:] + mean)).double().numpy()
    params = [np.zeros((1, 2, w)) for w in (3, 45, 10, 3)]
    for arr, value in zip(params, (pose[:3], coeffs[0], hand["shape"], hand["trans"])):
        arr[0, side] = value
    vertices, _ = hand_meshes(models, *params)
    return vertices[0, side]


def test_splits_at_gaps_and_sequence_names(models45):
    by_gap = interhand_sequences(MANO_JSON, CAMERA_JSON, "0", "400002", models=models45, num_pca_comps=45)
    assert [s.frame_idx[[0, -1]].tolist() for s in by_gap] == [[0, 120], [600, 660]]
    by_name = interhand_sequences(
        MANO_JSON, CAMERA_JSON, "0", "400002", models=models45, num_pca_comps=45, data_json=DATA_JSON
    )
    assert [s.seq_name for s in by_name] == ["0000_neutral_relaxed", "0001_good_luck", "0002_fist"]
    assert [s.frame_idx[[0, -1]].tolist() for s in by_name] == [[0, 60], [66, 120], [600, 660]]
    # Real time from the 30 fps frame index: 120 frames = 4 s; each sequence restarts at t = 0.
    assert by_gap[0].duration_us == 4_000_000 and by_gap[1].duration_us == 2_000_000


def test_round_trip_camera_frame_at_keyframes(sequences, raw, models45):
    """Loader params at the original frames reproduce R·(V_world − campos) exactly."""
    frames, camera = raw
    R = np.asarray(camera["camrot"]["400002"])
    campos = np.asarray(camera["campos"]["400002"]) / 1000.0
    for seq in sequences:
        motion = seq.sample(seq.keyframe_times_us)
        vertices, _ = motion.to_meshes(models45)
        for k, frame in enumerate(seq.frame_idx):
            for side, name in enumerate(("left", "right")):
                hand = frames[str(frame)][name]
                assert motion.present[k, side] == (hand is not None)
                if hand is None:
                    continue
                expected = (_world_meshes(models45, hand, side) - campos) @ R.T
                np.testing.assert_allclose(vertices[k, side], expected, atol=2e-5)
                np.testing.assert_allclose(motion.betas[k, side], hand["shape"], atol=1e-9)


def test_interpolated_values_lie_on_slerp_and_spline(sequences, raw, models45):
    seq = sequences[1]  # frames 600..660, both hands present 600..648
    frames, camera = raw
    R = np.asarray(camera["camrot"]["400002"])
    keys = [f for f in seq.frame_idx if frames[str(f)]["left"] is not None]
    key_t = (np.asarray(keys) - keys[0]) / CAPTURE_FPS
    t_us = np.round(np.linspace(0.0, key_t[-1], 37) * 1e6).astype(np.int64)
    motion = seq.sample(t_us)
    assert motion.present[:, 0].all()
    model = models45[0]
    mean = model.pca_to_axis_angle(torch.zeros(1, 45, dtype=torch.float64)).double().numpy()[0]
    poses = np.stack([frames[str(f)]["left"]["pose"] for f in keys])
    root_cam = Rotation.from_matrix(R @ Rotation.from_rotvec(poses[:, :3]).as_matrix())
    expected_root = Slerp(key_t, root_cam)(t_us / 1e6)
    np.testing.assert_allclose(
        (Rotation.from_rotvec(motion.global_orient[:, 0]) * expected_root.inv()).magnitude(), 0.0, atol=1e-6
    )
    fingers = (
        model.pca_to_axis_angle(torch.as_tensor(motion.hand_pose[:, 0])).double().numpy().reshape(-1, 15, 3)
    )
    for joint in (0, 7, 14):
        key_rot = Rotation.from_rotvec(
            poses[:, 3 + 3 * joint : 6 + 3 * joint] + mean[3 * joint : 3 * joint + 3]
        )
        expected = Slerp(key_t, key_rot)(t_us / 1e6)
        err = (Rotation.from_rotvec(fingers[:, joint]) * expected.inv()).magnitude()
        assert err.max() < 1e-6, joint
    shapes = np.stack([frames[str(f)]["left"]["shape"] for f in keys])
    np.testing.assert_allclose(motion.betas[:, 0], CubicSpline(key_t, shapes)(t_us / 1e6), atol=1e-9)
    # Translation: cubic in time, so the third difference is smooth between knots (not piecewise linear).
    mid = seq.sample(np.array([100_000], dtype=np.int64)).transl[0, 0]
    ends = seq.sample(np.array([0, 200_000], dtype=np.int64)).transl[:, 0]
    assert np.abs(mid - ends.mean(axis=0)).max() > 1e-6


def test_left_right_stay_in_sync_and_gaps_are_not_invented(sequences, raw):
    """Left is missing at frames 24, 30: absent in (18, 36)/30 s, right unaffected; no time stretching."""
    seq = sequences[0]
    frames, _ = raw
    t_us = seq.timestamps(30.0)  # 5 fps → 30 fps
    assert len(t_us) == 121
    motion = seq.sample(t_us)
    frame_of_t = np.round(t_us * CAPTURE_FPS / 1e6).astype(int)
    assert motion.present[:, 1].all()
    gap = (frame_of_t > 18) & (frame_of_t < 36)
    assert not motion.present[gap, 0].any() and motion.present[~gap, 0].all()
    assert (motion.global_orient[gap, 0] == 0).all()
    # At frame 36 (after the gap), the left hand is exactly its own annotation, not a shifted one.
    k36 = int(np.flatnonzero(frame_of_t == 36)[0])
    k42 = int(np.flatnonzero(frame_of_t == 42)[0])
    np.testing.assert_allclose(motion.betas[k36, 0], frames["36"]["left"]["shape"], atol=1e-9)
    np.testing.assert_allclose(motion.betas[k42, 1], frames["42"]["right"]["shape"], atol=1e-9)


def test_optional_gap_limit_allows_bridging(models45):
    seqs = interhand_sequences(
        MANO_JSON, CAMERA_JSON, 0, "400002", models=models45, num_pca_comps=45, max_hand_gap_frames=18
    )
    motion = seqs[0].sample(np.array([900_000], dtype=np.int64))  # frame 27, inside the left-hand gap
    assert motion.present[0, 0]


def test_no_interpolation_across_sequence_boundaries(sequences):
    """Frames 120 and 600 are in different sequences: the first ends at 4 s; nothing lies in between."""
    first, second = sequences
    assert first.frame_idx[-1] == 120 and second.frame_idx[0] == 600
    with pytest.raises(ValueError, match="must lie in"):
        first.sample(np.array([first.duration_us + 1]))
    start = second.sample(np.array([0], dtype=np.int64))
    end = first.sample(np.array([first.duration_us], dtype=np.int64))
    assert np.abs(start.transl - end.transl).max() > 1e-3  # distinct states, not blended


def test_time_scale_official_and_pca_truncation(models45):
    from ev2hands.hands.layer import load_hand_model

    models6 = tuple(load_hand_model(side, num_pca_comps=6) for side in ("left", "right"))
    real = interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "400002", models=models6)[1]
    fast = interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "400002", models=models6, time_scale=0.03)[1]
    assert fast.duration_us == 60_000  # 60 frames stamped 1 ms apart, as in the official pipeline
    np.testing.assert_allclose(fast.sample(np.array([6_000])).transl, real.sample(np.array([200_000])).transl)
    full = interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "400002", models=models45, num_pca_comps=45)[1]
    np.testing.assert_allclose(
        real.sample(np.array([0])).hand_pose, full.sample(np.array([0])).hand_pose[..., :6], atol=1e-9
    )


def _write(tmp_path: Path, content: object, name: str = "InterHand2.6M_test_MANO_NeuralAnnot.json") -> Path:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def _one_frame(**right: object) -> dict:
    hand = {"pose": [0.0] * 48, "shape": [0.0] * 10, "trans": [0.0] * 3}
    hand.update(right)
    return {"7": {"12": {"right": hand, "left": None}}}


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "not valid JSON"),
        ([1, 2], "expected an object"),
        (
            {"7": {"12": {"right": {"pose": [0.0] * 48, "shape": [0.0] * 10}}}},
            r"capture 7, frame 12, right: missing field 'trans'",
        ),
        (_one_frame(pose=[0.0] * 47), r"capture 7, frame 12, right, field 'pose': expected 48 numbers"),
        (_one_frame(shape=[0.0] * 9 + [float("nan")]), r"frame 12, right, field 'shape': contains NaN"),
        (_one_frame(trans="abc"), r"field 'trans': expected 3 numbers"),
        ({"7": {"12": {"hand": 1}}}, r"capture 7, frame 12: expected an object with 'right'"),
        ({"7": {"x": {"right": None}}}, "frame keys must be integers"),
    ],
)
def test_bad_mano_json(tmp_path, content, message):
    path = _write(tmp_path, content)
    with pytest.raises(ValueError, match=message) as info:
        load_interhand_mano(path)
    assert str(path) in str(info.value)


def test_missing_files_and_bad_camera(tmp_path, models45):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_interhand_mano(tmp_path / "absent.json")
    camera = json.loads(CAMERA_JSON.read_text())
    del camera["0"]["focal"]
    with pytest.raises(ValueError, match=r"capture 0: missing field 'focal'"):
        load_interhand_cameras(_write(tmp_path, camera, "camera.json"))
    camera = json.loads(CAMERA_JSON.read_text())
    camera["0"]["camrot"]["400002"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    with pytest.raises(ValueError, match=r"camera 400002, field 'camrot': not a rotation"):
        load_interhand_cameras(_write(tmp_path, camera, "camera.json"))
    with pytest.raises(ValueError, match="camera 999"):
        interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "999", models=models45, num_pca_comps=45)
    with pytest.raises(ValueError, match=r"capture\(s\) \['5'\] not found"):
        load_interhand_mano(MANO_JSON, captures=[5])


def test_isolated_keyframe_is_not_a_one_sample_flash(tmp_path, models45):
    """A hand annotated at a single frame between gaps has no interval to be present in."""
    mano = json.loads(MANO_JSON.read_text())
    for frame in ("18", "42"):  # with 24, 30 already missing, the left hand at 36 is isolated
        mano["0"][frame]["left"] = None
    path = _write(tmp_path, mano)
    seq = interhand_sequences(path, CAMERA_JSON, 0, "400002", models=models45, num_pca_comps=45)[0]
    t_us = seq.timestamps(CAPTURE_FPS)
    motion = seq.sample(t_us)
    frame_of_t = np.round(t_us * CAPTURE_FPS / 1e6).astype(int)
    assert not motion.present[(frame_of_t > 12) & (frame_of_t < 48), 0].any()
    assert motion.present[frame_of_t <= 12, 0].all() and motion.present[:, 1].all()


def test_camera_transform_is_the_hand_layer_one(models45):
    """``world_to_camera_mano`` delegates to ``HandModel.transform_params`` (one implementation)."""
    from ev2hands.synth.motion.interhand import world_to_camera_mano

    rng = np.random.default_rng(3)
    root, transl, betas = (
        rng.normal(0, 0.8, (4, 2, 3)),
        rng.normal(0, 0.3, (4, 2, 3)),
        rng.normal(0, 1, (4, 2, 10)),
    )
    R = Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix()
    t = np.array([0.1, -0.2, 0.7])
    got_root, got_transl = world_to_camera_mano(models45, root, transl, betas, R, t)
    for side, model in enumerate(models45):
        go, tr = model.transform_params(
            torch.as_tensor(root[:, side]),
            torch.as_tensor(transl[:, side]),
            torch.as_tensor(betas[:, side]),
            torch.as_tensor(R),
            torch.as_tensor(t),
        )
        np.testing.assert_allclose(got_root[:, side], go.double().numpy(), atol=1e-6)
        np.testing.assert_allclose(got_transl[:, side], tr.double().numpy(), atol=1e-6)
        # and the posed hand is the old one moved rigidly
        zeros = torch.zeros(4, 45)
        before = (
            model(
                torch.as_tensor(root[:, side]),
                zeros,
                torch.as_tensor(betas[:, side]),
                torch.as_tensor(transl[:, side]),
            )
            .vertices.double()
            .numpy()
        )
        after = model(go, zeros, torch.as_tensor(betas[:, side]), tr).vertices.double().numpy()
        np.testing.assert_allclose(after, before @ R.T + t, atol=2e-5)


def test_flat_hand_mean_models_are_refused():
    from ev2hands.hands.layer import load_hand_model

    flat = tuple(load_hand_model(side, num_pca_comps=6, flat_hand_mean=True) for side in ("left", "right"))
    with pytest.raises(ValueError, match="flat_hand_mean=False"):
        interhand_sequences(MANO_JSON, CAMERA_JSON, 0, "400002", models=flat)
