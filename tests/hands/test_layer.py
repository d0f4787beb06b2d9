"""MANO layer: shapes, defaults, dtypes, gradients, PCA maps, translation/frame maths, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ev2hands.hands import HandOutput, load_hand_model
from ev2hands.hands.rotations import axis_angle_to_matrix, matrix_to_axis_angle


@pytest.fixture(scope="module")
def right64():
    return load_hand_model("right", dtype=torch.float64)


def _params(batch: int, pose_dim: int = 6, seed: int = 0, dtype=torch.float64) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "global_orient": torch.randn(batch, 3, generator=g, dtype=dtype),
        "hand_pose": torch.randn(batch, pose_dim, generator=g, dtype=dtype),
        "betas": torch.randn(batch, 10, generator=g, dtype=dtype),
        "transl": 0.1 * torch.randn(batch, 3, generator=g, dtype=dtype),
    }


def test_output_shapes_faces_and_mapping_access() -> None:
    model = load_hand_model("right")
    out = model(**_params(3, dtype=torch.float32))
    assert isinstance(out, HandOutput)
    assert out.vertices.shape == (3, 778, 3) and out.joints.shape == (3, 21, 3)
    assert out.skeleton_joints.shape == (3, 16, 3) and out.vertices.dtype == torch.float32
    assert out["vertices"] is out.vertices and set(dict(out)) >= {"vertices", "joints", "skeleton_joints"}
    assert model.faces.shape == (1538, 3) and model.faces.dtype == torch.int64
    assert "faces" in dict(model.named_buffers())


def test_joint_semantics(right64) -> None:
    out = right64(**_params(2))
    torch.testing.assert_close(out.joints[:, 0], out.skeleton_joints[:, 0])  # wrist first
    tips = out.vertices[:, right64.tip_vertex_ids]  # thumb, index, middle, ring, pinky
    torch.testing.assert_close(out.joints[:, [4, 8, 12, 16, 20]], tips)
    torch.testing.assert_close(out.joints[:, 1:4], out.skeleton_joints[:, 13:16])  # thumb CMC, MCP, IP
    torch.testing.assert_close(out.joints[:, 5:8], out.skeleton_joints[:, 1:4])  # index
    torch.testing.assert_close(out.joints[:, 17:20], out.skeleton_joints[:, 7:10])  # pinky


def test_defaults_are_zeros_and_batch_comes_from_any_argument(right64) -> None:
    rest = right64()
    assert rest.vertices.shape[0] == 1
    zeros = right64(
        global_orient=torch.zeros(1, 3, dtype=torch.float64),
        hand_pose=torch.zeros(1, 6, dtype=torch.float64),
        betas=torch.zeros(1, 10, dtype=torch.float64),
        transl=torch.zeros(1, 3, dtype=torch.float64),
    )
    torch.testing.assert_close(rest.vertices, zeros.vertices)
    out = right64(betas=torch.zeros(5, 4, dtype=torch.float64))  # fewer betas are zero-padded
    assert out.vertices.shape == (5, 778, 3)
    torch.testing.assert_close(out.vertices[2], rest.vertices[0])


def test_flat_rest_pose_with_flat_mean_is_template() -> None:
    model = load_hand_model("right", flat_hand_mean=True, dtype=torch.float64)
    from ev2hands.hands.standin import standin_params

    np.testing.assert_allclose(model().vertices[0].numpy(), standin_params("right")["v_template"], atol=1e-15)
    mean_model = load_hand_model("right", flat_hand_mean=False, dtype=torch.float64)
    assert (mean_model().vertices - model().vertices).abs().max() > 1e-3  # hands_mean bends the fingers


def test_float32_matches_float64(right64) -> None:
    p64 = _params(4)
    out32 = load_hand_model("right")(**{k: v.float() for k, v in p64.items()})
    out64 = right64(**p64)
    assert (out32.vertices.double() - out64.vertices).abs().max() < 1e-5


def test_translation_added_last_and_rotation_pivots_about_j0(right64) -> None:
    p = _params(3)
    base = right64(global_orient=p["global_orient"], hand_pose=p["hand_pose"], betas=p["betas"])
    moved = right64(**p)
    torch.testing.assert_close(moved.vertices, base.vertices + p["transl"][:, None])
    j0 = right64.shaped_joints(p["betas"])[:, 0]
    torch.testing.assert_close(base.skeleton_joints[:, 0], j0)  # the wrist does not move under rotation


def test_transform_params_moves_hand_rigidly(right64) -> None:
    p = _params(3, seed=1)
    rot = axis_angle_to_matrix(torch.tensor([0.3, -1.2, 2.0], dtype=torch.float64))
    t = torch.tensor([0.1, -0.2, 0.5], dtype=torch.float64)
    go2, tr2 = right64.transform_params(p["global_orient"], p["transl"], p["betas"], rot, t)
    before = right64(**p)
    after = right64(global_orient=go2, hand_pose=p["hand_pose"], betas=p["betas"], transl=tr2)
    torch.testing.assert_close(after.vertices, before.vertices @ rot.T + t, atol=1e-12, rtol=0)


def test_pca_round_trip_and_inverse(right64) -> None:
    coeffs = torch.randn(5, 6, dtype=torch.float64)
    pose45 = right64.pca_to_axis_angle(coeffs)
    torch.testing.assert_close(right64.axis_angle_to_pca(pose45), coeffs)
    model45 = load_hand_model("right", use_pca=False, dtype=torch.float64)
    a = right64(hand_pose=coeffs)
    b = model45(hand_pose=pose45 - model45.hand_mean)  # use_pca=False still adds hands_mean
    torch.testing.assert_close(a.vertices, b.vertices)
    flat = load_hand_model("right", flat_hand_mean=True, dtype=torch.float64)
    torch.testing.assert_close(flat.axis_angle_to_pca(flat.pca_to_axis_angle(coeffs)), coeffs)
    assert (flat.pca_to_axis_angle(coeffs) - pose45).abs().max() > 1e-3


def test_gradients_flow_to_all_parameters(right64) -> None:
    p = {k: v.clone().requires_grad_(True) for k, v in _params(2).items()}
    out = right64(**p)
    (out.vertices.square().sum() + out.joints.sum()).backward()
    for key, value in p.items():
        assert value.grad is not None and value.grad.abs().sum() > 0, key
    small = {k: v[:1, :3].detach().clone().requires_grad_(True) for k, v in p.items() if k != "hand_pose"}

    def fn(go, be, tr):
        return right64(global_orient=go, betas=be, transl=tr).joints[:, :6]

    assert torch.autograd.gradcheck(fn, (small["global_orient"], small["betas"], small["transl"]))
    zero = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    right64(global_orient=zero).vertices.sum().backward()
    assert torch.isfinite(zero.grad).all()  # differentiable at the identity rotation


def test_batched_equals_single(right64) -> None:
    p = _params(4, seed=3)
    batched = right64(**p).vertices
    for i in range(4):
        single = right64(**{k: v[i : i + 1] for k, v in p.items()}).vertices
        torch.testing.assert_close(batched[i : i + 1], single)


def test_rotation_round_trip() -> None:
    aa = torch.randn(200, 3, dtype=torch.float64)
    aa = (
        aa
        / aa.norm(dim=1, keepdim=True)
        * torch.linspace(0, math.pi - 1e-3, 200, dtype=torch.float64)[:, None]
    )
    torch.testing.assert_close(matrix_to_axis_angle(axis_angle_to_matrix(aa)), aa, atol=1e-9, rtol=0)
    rot = axis_angle_to_matrix(aa)
    torch.testing.assert_close(rot @ rot.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(200, 3, 3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(right64) -> None:
    p = _params(3)
    cpu = right64(**p).vertices
    gpu = load_hand_model("right", dtype=torch.float64).cuda()(**{k: v.cuda() for k, v in p.items()}).vertices
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-10, rtol=0)


# ---- bad input -------------------------------------------------------------------------------------------


def test_unknown_side_rejected() -> None:
    with pytest.raises(ValueError, match="side"):
        load_hand_model("up")


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("name", ["global_orient", "hand_pose", "betas", "transl"])
def test_non_finite_parameters_rejected(right64, name: str, bad: float) -> None:
    p = _params(2)
    p[name][1, 0] = bad
    with pytest.raises(ValueError, match=f"{name} contains NaN or Inf"):
        right64(**p)


@pytest.mark.parametrize(
    ("name", "shape", "expected"),
    [
        ("global_orient", (2, 4), r"global_orient must have shape \(B, 3\)"),
        ("hand_pose", (2, 45), r"hand_pose must have shape \(B, 6\)"),
        ("betas", (2, 11), r"betas must have shape"),
        ("transl", (3,), r"transl must have shape \(B, 3\)"),
    ],
)
def test_wrong_shapes_rejected(right64, name: str, shape: tuple[int, ...], expected: str) -> None:
    p = _params(2)
    p[name] = torch.zeros(shape, dtype=torch.float64)
    with pytest.raises(ValueError, match=expected):
        right64(**p)


def test_wrong_dtype_and_batch_mismatch_rejected(right64) -> None:
    with pytest.raises(ValueError, match="global_orient must be a floating-point tensor"):
        right64(global_orient=torch.zeros(1, 3, dtype=torch.int64))
    with pytest.raises(ValueError, match="batch size"):
        right64(
            global_orient=torch.zeros(2, 3, dtype=torch.float64),
            transl=torch.zeros(3, 3, dtype=torch.float64),
        )
    with pytest.raises(ValueError, match="dtype"):
        load_hand_model("right", dtype=torch.float16)
    with pytest.raises(ValueError, match="num_pca_comps"):
        load_hand_model("right", num_pca_comps=46)


def test_axis_angle_to_pca_rejects_wrong_width(right64) -> None:
    with pytest.raises(ValueError, match=r"pose45 must have shape \(B, 45\)"):
        right64.axis_angle_to_pca(torch.zeros(2, 44, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"num_comps must be an int in 1\.\.45"):
        right64.axis_angle_to_pca(torch.zeros(2, 45, dtype=torch.float64), num_comps=46)
    with pytest.raises(ValueError, match=r"coeffs must be a tensor of shape \(B, k\)"):
        right64.pca_to_axis_angle(torch.zeros(2, 46, dtype=torch.float64))


def test_empty_batch() -> None:
    model = load_hand_model("right")
    out = model(global_orient=torch.zeros(0, 3), hand_pose=torch.zeros(0, 6))
    assert out.vertices.shape == (0, 778, 3) and out.joints.shape == (0, 21, 3)
