"""Moving and mirroring MANO parameters: the hand layer run on the converted parameters reproduces the
rotated / mirrored hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from ev2hands.hands.layer import load_hand_model
from ev2hands.hands.mirror import (
    MIRROR_X,
    HandParamSpace,
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    mirror_axis_angle,
    mirror_hand_params,
    rotate_hand_params,
)

#: Documented bound (docs/data.md, "Geometric augmentation") on the joint error of the mirrored stand-in
#: parameters: the stand-in's left model is the exact mirror of its right, so only round-off remains.
MIRROR_JOINT_TOL_M = 1e-9


def _models(num_pca_comps: int = 6, use_pca: bool = True, flat_hand_mean: bool = False) -> dict:
    return {
        side: load_hand_model(side, "standin", num_pca_comps=num_pca_comps, use_pca=use_pca,
                              flat_hand_mean=flat_hand_mean, dtype=torch.float64)
        for side in ("left", "right")
    }  # fmt: skip


def _pose(model, go, hp, betas, transl):
    out = model(*(torch.as_tensor(np.atleast_2d(a), dtype=torch.float64) for a in (go, hp, betas, transl)))
    return out.joints.numpy(), out.vertices.numpy()


def _params(rng: np.random.Generator, batch: int, width: int) -> tuple[np.ndarray, ...]:
    go = rng.normal(size=(batch, 3)) * 0.8
    hp = rng.normal(size=(batch, width))
    betas = rng.normal(size=(batch, 10))
    transl = rng.normal(size=(batch, 3)) * 0.1 + [0.0, 0.0, 0.5]
    return go, hp, betas, transl


def test_mirror_axis_angle_is_the_conjugated_rotation_and_an_involution() -> None:
    aa = np.random.default_rng(0).normal(size=(20, 3))
    mirrored = Rotation.from_rotvec(mirror_axis_angle(aa)).as_matrix()
    expected = MIRROR_X @ Rotation.from_rotvec(aa).as_matrix() @ MIRROR_X
    np.testing.assert_allclose(mirrored, expected, atol=1e-12)
    np.testing.assert_array_equal(mirror_axis_angle(mirror_axis_angle(aa)), aa)
    with pytest.raises(ValueError, match="multiple of 3"):
        mirror_axis_angle(np.zeros(4))


@pytest.mark.parametrize(
    ("num_pca_comps", "use_pca", "flat_hand_mean"), [(6, True, False), (45, True, False), (12, True, True),
                                                     (6, False, False)],
)  # fmt: skip
@pytest.mark.parametrize("source_side", ["right", "left"])
def test_hand_layer_on_mirrored_params_gives_the_mirrored_hand(
    num_pca_comps: int, use_pca: bool, flat_hand_mean: bool, source_side: str
) -> None:
    models = _models(num_pca_comps, use_pca, flat_hand_mean)
    target_side = "left" if source_side == "right" else "right"
    source, target = models[source_side], models[target_side]
    go, hp, betas, transl = _params(np.random.default_rng(1), 16, source.pose_dim)
    joints, vertices = _pose(source, go, hp, betas, transl)
    m = mirror_hand_params(go, hp, betas, transl, HandParamSpace.from_model(source),
                           HandParamSpace.from_model(target))  # fmt: skip
    joints_m, vertices_m = _pose(target, m.global_orient, m.hand_pose, m.betas, m.transl)
    assert np.abs(joints_m - joints @ MIRROR_X).max() < MIRROR_JOINT_TOL_M
    assert np.abs(vertices_m - vertices @ MIRROR_X).max() < MIRROR_JOINT_TOL_M
    assert m.pose_residual_rad.shape == (16,) and m.pose_residual_rad.max() < 1e-12
    np.testing.assert_array_equal(m.betas, betas)


def test_mirroring_twice_gives_the_parameters_back() -> None:
    models = _models()
    left, right = (HandParamSpace.from_model(models[s]) for s in ("left", "right"))
    go, hp, betas, transl = _params(np.random.default_rng(2), 8, 6)
    once = mirror_hand_params(go, hp, betas, transl, right, left)
    twice = mirror_hand_params(once.global_orient, once.hand_pose, once.betas, once.transl, left, right)
    for a, b in (
        (twice.global_orient, go),
        (twice.hand_pose, hp),
        (twice.betas, betas),
        (twice.transl, transl),
    ):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_pca_projection_is_least_squares_and_reports_its_residual() -> None:
    """A target basis that is not the mirrored one: the coefficients are the least-squares projection and
    the residual is what the basis cannot express."""
    right = HandParamSpace.from_model(_models()["right"])
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(45, 45)))
    other = HandParamSpace("left", right.root_template * [-1, 1, 1], right.root_shapedirs * [[-1], [1], [1]],
                           q.T.copy(), np.zeros(45), 6)  # fmt: skip
    go, hp, betas, transl = _params(np.random.default_rng(4), 5, 6)
    m = mirror_hand_params(go, hp, betas, transl, right, other)
    wanted = mirror_axis_angle(right.full_pose(hp))
    basis = other.components[:6]
    error = wanted - m.hand_pose @ basis
    np.testing.assert_allclose(error @ basis.T, 0.0, atol=1e-10)  # orthogonal to the basis: least squares
    np.testing.assert_allclose(m.pose_residual_rad, np.linalg.norm(error, axis=-1), rtol=1e-12)
    assert m.pose_residual_rad.min() > 0.1


def test_mirror_needs_the_other_side() -> None:
    right = HandParamSpace.from_model(_models()["right"])
    with pytest.raises(ValueError, match="other side"):
        mirror_hand_params(np.zeros(3), np.zeros(6), np.zeros(10), np.zeros(3), right, right)


@pytest.mark.parametrize("side", ["left", "right"])
def test_hand_layer_on_rotated_params_gives_the_rotated_hand(side: str) -> None:
    model = _models()[side]
    space = HandParamSpace.from_model(model)
    rng = np.random.default_rng(5)
    go, hp, betas, transl = _params(rng, 12, 6)
    joints, vertices = _pose(model, go, hp, betas, transl)
    rotation = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    go_r, transl_r = rotate_hand_params(go, transl, betas, rotation, space)
    joints_r, vertices_r = _pose(model, go_r, hp, betas, transl_r)
    np.testing.assert_allclose(joints_r, joints @ rotation.T, atol=1e-12)
    np.testing.assert_allclose(vertices_r, vertices @ rotation.T, atol=1e-12)
    # The root-joint offset matters: rotating transl alone (ignoring J0) misplaces the hand.
    joints_naive, _ = _pose(model, go_r, hp, betas, transl @ rotation.T)
    assert np.abs(joints_naive - joints @ rotation.T).max() > 1e-3


def test_numpy_rotation_conversions_round_trip_also_near_zero_and_pi() -> None:
    rng = np.random.default_rng(6)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 394), [0.0, 1e-9, np.pi, np.pi - 1e-9, np.pi - 0.05, 3.0]])
    aa = axes * angles[:, None]
    matrices = axis_angle_to_matrix(aa)
    np.testing.assert_allclose(matrices, Rotation.from_rotvec(aa).as_matrix(), atol=1e-12)
    back = matrix_to_axis_angle(matrices)
    np.testing.assert_allclose(axis_angle_to_matrix(back), matrices, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), angles, atol=1e-7)
    assert matrix_to_axis_angle(matrices[:3]).shape == (3, 3)
