"""Every loss term on a tiny case with a known value, its masks, and its gradient."""

from __future__ import annotations

import math

import pytest
import torch

from ev2hands.hands import PenetrationLoss, load_hand_model
from ev2hands.hands.collisions import fuse_hands
from ev2hands.losses import (
    InterhandJointsLoss,
    InterhandShapeLoss,
    InterhandTranslLoss,
    IntersectionLoss,
    Joints2DLoss,
    JointsLoss,
    ManoOrientLoss,
    ManoParamLoss,
    ManoRegularizer,
    PresenceLoss,
    SegmentationLoss,
    project_points,
)


def make_case(batch_size: int = 2, num_points: int = 6) -> tuple[dict, dict]:
    """Targets and a prediction equal to them (leaf tensors with gradients)."""
    g = torch.Generator().manual_seed(0)
    joints = torch.randn(batch_size, 2, 21, 3, generator=g) * 0.03 + torch.tensor([0.0, 0.0, 0.5])
    K = torch.tensor([[500.0, 0.0, 170.0], [0.0, 500.0, 130.0], [0.0, 0.0, 1.0]]).repeat(batch_size, 1, 1)
    batch = {
        "global_orient": torch.randn(batch_size, 2, 3, generator=g),
        "hand_pose": torch.randn(batch_size, 2, 6, generator=g),
        "betas": torch.randn(batch_size, 2, 10, generator=g),
        "transl": torch.randn(batch_size, 2, 3, generator=g) * 0.1,
        "joints": joints,
        "joints_2d": project_points(joints, K),
        "present": torch.ones(batch_size, 2, dtype=torch.bool),
        "K": K,
        "point_labels": torch.randint(0, 3, (batch_size, num_points), generator=g),
        "has_mano": torch.ones(batch_size, dtype=torch.bool),
        "has_seg": torch.ones(batch_size, dtype=torch.bool),
    }
    outputs = {
        key: batch[key].clone().requires_grad_()
        for key in ("global_orient", "hand_pose", "betas", "transl", "joints")
    }
    outputs["presence_logit"] = torch.zeros(batch_size, 2, requires_grad=True)
    outputs["seg_logits"] = torch.zeros(batch_size, num_points, 4, requires_grad=True)
    return outputs, batch


def shifted(outputs: dict, key: str, delta: torch.Tensor | float, where=(slice(None),)) -> dict:
    """``outputs`` with ``outputs[key][where] += delta`` on a fresh leaf tensor."""
    out = dict(outputs)
    value = outputs[key].detach().clone()
    value[where] += delta
    out[key] = value.requires_grad_()
    return out


def test_joints_absolute_and_relative_known_values() -> None:
    outputs, batch = make_case()
    out = shifted(outputs, "joints", torch.tensor([0.003, 0.004, 0.0]))  # every joint 5 mm off
    assert JointsLoss()(out, batch).item() == pytest.approx(5.0, rel=1e-5)
    assert JointsLoss(relative=True)(out, batch).item() == pytest.approx(0.0, abs=1e-4)
    one = shifted(outputs, "joints", torch.tensor([0.0, 0.003, 0.004]), (slice(None), slice(None), 5))
    assert JointsLoss(relative=True)(one, batch).item() == pytest.approx(5.0 / 20, rel=1e-5)  # joints 1..20
    assert JointsLoss()(one, batch).item() == pytest.approx(5.0 / 21, rel=1e-5)
    assert JointsLoss()(outputs, batch).item() == 0.0


def test_absent_hand_contributes_nothing_and_no_nan() -> None:
    outputs, batch = make_case()
    batch["present"][0, 0] = False
    batch["joints"][0, 0] = float("nan")  # a missing hand's target may hold anything
    out = shifted(outputs, "joints", 1e3, (0, 0))  # ... and so may its prediction
    for term in (JointsLoss(), JointsLoss(relative=True), InterhandJointsLoss()):
        value = term(out, batch)
        assert value.item() == 0.0, term.name
        value.backward()
        assert torch.isfinite(out["joints"].grad).all() and out["joints"].grad.abs().sum() == 0
        out["joints"].grad = None
    # The other hands still count.
    off = shifted(out, "joints", torch.tensor([0.0, 0.0, 0.01]), (1, 1))
    assert JointsLoss()(off, batch).item() == pytest.approx(10.0 / 3, rel=1e-5)  # 1 of 3 present hands


def test_empty_masks_give_zero_with_gradient() -> None:
    outputs, batch = make_case()
    batch["present"][:] = False
    batch["has_seg"][:] = False
    terms = [
        JointsLoss(),
        JointsLoss(relative=True),
        Joints2DLoss(),
        ManoParamLoss("hand_pose"),
        SegmentationLoss(),
        InterhandShapeLoss(),
        InterhandJointsLoss(),
        InterhandTranslLoss(),
        ManoRegularizer(),
    ]
    out = shifted(outputs, "joints", 0.1)
    for term in terms:
        value = term(out, batch)
        assert value.item() == 0.0 and not math.isnan(value.item()), term.name
        assert value.requires_grad, term.name
        value.backward()


def test_mano_terms_and_has_mano() -> None:
    outputs, batch = make_case()
    out = shifted(outputs, "hand_pose", 1.0)
    out = shifted(out, "transl", torch.tensor([0.01, -0.02, 0.03]))
    assert ManoParamLoss("hand_pose")(out, batch).item() == pytest.approx(1.0)
    assert ManoParamLoss("transl", "l1")(out, batch).item() == pytest.approx(0.02)
    assert ManoParamLoss("betas")(out, batch).item() == 0.0
    # A real sample (has_mano False, zero targets) adds nothing.
    batch["has_mano"][1] = False
    batch["hand_pose"][1] = 0.0
    assert ManoParamLoss("hand_pose")(out, batch).item() == pytest.approx(1.0)
    batch["has_mano"][:] = False
    assert ManoParamLoss("hand_pose")(out, batch).item() == 0.0


def test_segmentation_cross_entropy_weights_and_ignored_labels() -> None:
    outputs, batch = make_case(batch_size=1, num_points=4)
    batch["point_labels"] = torch.tensor([[0, 1, 3, -100]])
    logits = torch.tensor([[[2.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [9.0, -9.0, 0.0, 5.0], [0.0] * 4]])
    outputs["seg_logits"] = logits.clone().requires_grad_()
    ce = -torch.log_softmax(logits[0], dim=-1)
    weights = (1.0, 30.0, 30.0, 10.0)
    expected = (weights[0] * ce[0, 0] + weights[1] * ce[1, 1]) / (weights[0] + weights[1])
    loss = SegmentationLoss(weights)
    value = loss(outputs, batch)
    assert value.item() == pytest.approx(expected.item(), rel=1e-6)
    value.backward()
    assert outputs["seg_logits"].grad[0, 2:].abs().sum() == 0  # "no class" and unknown points: no gradient
    # Supervising label 3 as well (the official choice) changes the value.
    assert SegmentationLoss(weights, ignore_labels=())(outputs, batch).item() != pytest.approx(
        expected.item()
    )
    batch["has_seg"][:] = False
    assert loss(outputs, batch).item() == 0.0


def test_interhand_terms_known_values_and_both_hands_rule() -> None:
    outputs, batch = make_case()
    out = dict(outputs)
    betas = torch.zeros(2, 2, 10)
    betas[:, 0] = 1.0
    out["betas"] = betas.requires_grad_()
    assert InterhandShapeLoss()(out, batch).item() == pytest.approx(1.0)
    out = shifted(out, "joints", torch.tensor([0.01, 0.0, 0.0]), (slice(None), 0))  # left hand 10 mm off
    assert InterhandJointsLoss()(out, batch).item() == pytest.approx(1e-4, rel=1e-4)  # m²
    out = shifted(out, "transl", torch.tensor([0.0, 0.02, 0.0]), (slice(None), 1))
    assert InterhandTranslLoss()(out, batch).item() == pytest.approx(4e-4, rel=1e-4)
    batch["present"][:, 1] = False  # one hand only: no inter-hand term
    for term in (InterhandShapeLoss(), InterhandJointsLoss(), InterhandTranslLoss()):
        assert term(out, batch).item() == 0.0
    batch["present"][:, 1] = True
    batch["has_mano"][:] = False  # no MANO targets: no translation target either
    assert InterhandTranslLoss()(out, batch).item() == 0.0
    assert InterhandJointsLoss()(out, batch).item() > 0


def test_regularizer_and_presence_known_values() -> None:
    outputs, batch = make_case()
    out = dict(outputs)
    out["hand_pose"] = torch.full((2, 2, 6), 2.0, requires_grad=True)
    out["betas"] = torch.ones(2, 2, 10, requires_grad=True)
    assert ManoRegularizer()(out, batch).item() == pytest.approx(0.025 * 4 + 25 * 1)
    assert ManoRegularizer(reg_pose=1.0, reg_shape=0.0)(out, batch).item() == pytest.approx(4.0)
    batch["present"][:, 0] = False
    out["betas"] = torch.tensor([[[5.0] * 10, [1.0] * 10]] * 2, requires_grad=True)  # absent left: ignored
    assert ManoRegularizer()(out, batch).item() == pytest.approx(0.025 * 4 + 25 * 1)
    assert PresenceLoss()(outputs, make_case()[1]).item() == pytest.approx(math.log(2))
    confident = dict(outputs, presence_logit=torch.tensor([[-20.0, 20.0], [-20.0, 20.0]]))
    assert PresenceLoss()(confident, batch).item() == pytest.approx(
        0.0, abs=1e-6
    )  # left absent, right present


def test_joints_2d_uses_each_samples_own_intrinsics() -> None:
    outputs, batch = make_case()
    batch["K"] = batch["K"].clone()
    batch["K"][1, 0, 0] = batch["K"][1, 1, 1] = 1000.0  # sample 1 from another camera
    batch["joints_2d"] = project_points(batch["joints"], batch["K"])
    assert Joints2DLoss()(outputs, batch).item() == pytest.approx(0.0, abs=1e-3)
    # Projecting everything with sample 0's camera (the official bug) would not match sample 1.
    wrong = dict(batch, K=batch["K"][:1].repeat(2, 1, 1))
    assert Joints2DLoss()(outputs, wrong).item() > 10.0
    # Known value: 1 cm sideways at depth z is f · 0.01 / z pixels.
    out = shifted(outputs, "joints", torch.tensor([0.01, 0.0, 0.0]))
    expected = (500 * 0.01 / batch["joints"][0, ..., 2]).mean() + (
        1000 * 0.01 / batch["joints"][1, ..., 2]
    ).mean()
    assert Joints2DLoss()(out, batch).item() == pytest.approx(expected.item() / 2, rel=1e-4)


def test_projection_behind_the_camera_stays_finite() -> None:
    outputs, batch = make_case()
    out = shifted(outputs, "joints", torch.tensor([0.0, 0.0, -1.0]))  # z < 0
    value = Joints2DLoss()(out, batch)
    value.backward()
    assert torch.isfinite(value) and torch.isfinite(out["joints"].grad).all()


@pytest.fixture(scope="module")
def hand_meshes() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Vertices (2,2,778,3): sample 0 far apart, sample 1 interpenetrating; left and right faces."""
    left, right = load_hand_model("left"), load_hand_model("right")
    lv, rv = left().vertices[0], right().vertices[0]
    far = torch.stack([lv + torch.tensor([1.0, 0.0, 0.0]), rv])
    overlapping = torch.stack([lv + torch.tensor([0.15, 0.0, 0.0]), rv])
    return torch.stack([far, overlapping]), left.faces, right.faces


def test_intersection_uses_each_samples_own_vertices(hand_meshes) -> None:
    vertices, lf, rf = hand_meshes
    batch = {"present": torch.ones(2, 2, dtype=torch.bool)}
    term = IntersectionLoss(sigma=5e-3, exponent=4, faces=(lf, rf))
    fused, faces = fuse_hands(vertices[1:, 0], vertices[1:, 1], lf, rf)
    alone = PenetrationLoss(sigma=5e-3, exponent=4)(fused, faces)[0]
    assert alone > 0
    verts = vertices.clone().requires_grad_()
    value = term({"vertices": verts}, batch)
    # Sample 0 (far apart) adds 0, sample 1 its own penetration: mean over the 2 samples. The official code
    # indexed every sample with sample 0's vertices and would give 0 here.
    assert value.item() == pytest.approx(alone.item() / 2, rel=1e-5)
    value.backward()
    assert verts.grad[0].abs().sum() == 0 and verts.grad[1].abs().sum() > 0
    swapped = term({"vertices": vertices.flip(0)}, batch)
    assert swapped.item() == pytest.approx(value.item(), rel=1e-6)
    # Only samples with both hands count.
    batch["present"][1, 0] = False
    assert term({"vertices": vertices}, batch).item() == 0.0
    batch["present"][:] = False
    empty = term({"vertices": verts}, batch)
    assert empty.item() == 0.0 and empty.requires_grad


def test_intersection_default_faces_and_nan_vertices(hand_meshes) -> None:
    vertices, lf, rf = hand_meshes
    batch = {"present": torch.ones(2, 2, dtype=torch.bool)}
    assert IntersectionLoss()({"vertices": vertices}, batch).item() == pytest.approx(
        IntersectionLoss(faces=(lf, rf))({"vertices": vertices}, batch).item()
    )
    bad = vertices.clone()
    bad[1, 0, 0, 0] = float("nan")
    assert math.isnan(IntersectionLoss(faces=(lf, rf))({"vertices": bad}, batch).item())


def test_bad_input_names_the_key() -> None:
    outputs, batch = make_case()
    del batch["joints"]
    with pytest.raises(ValueError, match="'joints'"):
        JointsLoss()(outputs, batch)
    outputs, batch = make_case()
    outputs["hand_pose"] = outputs["hand_pose"][..., :3]
    with pytest.raises(ValueError, match="hand_pose"):
        ManoParamLoss("hand_pose")(outputs, batch)
    with pytest.raises(ValueError, match="K"):
        Joints2DLoss()(outputs, dict(batch, K=torch.eye(3)))


def test_orient_loss_is_chordal_on_rot6d_outputs_and_the_papers_l2_otherwise() -> None:
    from ev2hands.hands.rotations import axis_angle_to_matrix
    from ev2hands.model import matrix_to_rot6d

    outputs, batch = make_case()
    term = ManoOrientLoss()
    axis = torch.tensor([0.0, 0.6, 0.8])
    delta = 0.05
    # axis-angle networks: the mean square of the axis-angle difference (paper)
    moved = shifted(outputs, "global_orient", delta * axis)
    assert term(moved, batch).item() == pytest.approx(delta**2 / 3, rel=1e-5)

    def rot6d_outputs(matrix: torch.Tensor) -> dict:
        return {**outputs, "rot6d": matrix_to_rot6d(matrix).requires_grad_()}

    gt = axis_angle_to_matrix(batch["global_orient"])
    assert term(rot6d_outputs(gt), batch).item() == pytest.approx(0.0, abs=1e-10)
    # a rotation error of delta rad about any axis: (4 - 4 cos δ) / 6 ≈ δ² / 3, as the axis-angle term
    err = axis_angle_to_matrix(delta * axis).expand_as(gt)
    value = term(rot6d_outputs(err @ gt), batch)
    assert value.item() == pytest.approx((4 - 4 * math.cos(delta)) / 6, rel=1e-4)
    # the same rotation written with another axis-angle (|θ| − 2π) gives 0: no wrap; the l2 would not
    angle = batch["global_orient"].norm(dim=-1, keepdim=True)
    wrapped = dict(batch, global_orient=batch["global_orient"] * (1 - 2 * math.pi / angle))
    assert term(rot6d_outputs(gt), wrapped).item() == pytest.approx(0.0, abs=1e-8)
    assert term(outputs, wrapped).item() > 1.0
    # masks and gradient as the other MANO terms
    rot = rot6d_outputs(err @ gt)
    absent = dict(batch, present=torch.tensor([[True, False], [False, False]]))
    only = term(rot, absent)
    assert only.item() == pytest.approx((4 - 4 * math.cos(delta)) / 6, rel=1e-4)
    only.backward()
    grad = rot["rot6d"].grad
    assert grad[0, 0].abs().sum() > 0 and grad[0, 1].abs().sum() == 0 and grad[1].abs().sum() == 0
    assert term(rot6d_outputs(err @ gt), dict(batch, has_mano=torch.zeros(2, dtype=torch.bool))).item() == 0
