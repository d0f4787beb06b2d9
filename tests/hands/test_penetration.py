"""PenetrationLoss (conic distance field) and collision_percentage."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from ev2hands.hands import PenetrationLoss, collision_percentage, find_collisions
from ev2hands.hands.collisions import fuse_meshes
from ev2hands.hands.penetration import circumcircles, conic_distance_field, min_hand_distance

RADIUS = 0.05


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)


def _two_spheres(sphere: trimesh.Trimesh, offsets: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
    """Batch of fused sphere pairs, the second sphere shifted along x by each offset (metres)."""
    base = torch.as_tensor(sphere.vertices)
    left = base.expand(len(offsets), -1, -1)
    right = torch.stack([base + torch.tensor([dx, 0.0, 0.0], dtype=base.dtype) for dx in offsets])
    return fuse_meshes([left, right], [sphere.faces, sphere.faces])


def test_circumcircle_matches_direct_solution():
    rng = np.random.default_rng(0)
    triangles = torch.as_tensor(rng.normal(size=(50, 3, 3)))
    normals, centres, radii, valid = circumcircles(triangles)
    assert bool(valid.all())
    arrays = (triangles.numpy(), normals.numpy(), centres.numpy(), radii.numpy())
    for tri, normal, centre, radius in zip(*arrays):
        v0, v1, v2 = tri
        plane_normal = np.cross(v1 - v0, v2 - v0)
        system = np.stack([2 * (v1 - v0), 2 * (v2 - v0), plane_normal])
        rhs = np.array([v1 @ v1 - v0 @ v0, v2 @ v2 - v0 @ v0, plane_normal @ v0])
        expected = np.linalg.solve(system, rhs)
        np.testing.assert_allclose(centre, expected, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(tri - expected, axis=1), radius, rtol=1e-9)
        np.testing.assert_allclose(normal, plane_normal / np.linalg.norm(plane_normal), atol=1e-12)
    degenerate = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]])
    assert not bool(circumcircles(degenerate)[3][0])


def test_conic_field_profile():
    sigma = 5e-3
    normal = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    centre = torch.zeros(3, dtype=torch.float64)
    radius = torch.tensor(0.01, dtype=torch.float64)

    def field(points: list[list[float]], **kwargs) -> np.ndarray:
        return conic_distance_field(
            torch.tensor(points, dtype=torch.float64), normal, centre, radius, sigma, **kwargs
        ).numpy()

    def quadratic(h: float) -> float:
        return -(1 - 2 * sigma) / (4 * sigma**2) * h**2 - h / (2 * sigma) + (3 - 2 * sigma) / 4

    on_axis = field([[0, 0, -0.5 * sigma], [0, 0, -2 * sigma], [0, 0, 0.5 * sigma], [0, 0, -2.0]])
    np.testing.assert_allclose(on_axis, [quadratic(-0.5 * sigma), 1 + sigma, 0.0, 0.0], rtol=1e-9)
    # C¹ at h = −σ: value 1 from both sides.
    around = field([[0, 0, -sigma * (1 - 1e-9)], [0, 0, -sigma * (1 + 1e-9)]])
    np.testing.assert_allclose(around, 1.0, rtol=1e-6)
    outside = field([[0, 0, 0.5 * sigma]], penalize_outside=True)
    np.testing.assert_allclose(outside, [quadratic(0.5 * sigma)], rtol=1e-9)
    # Radially: (1 − Φ) with the cone radius growing with depth; zero outside the cone.
    h = -2 * sigma
    cone_radius = 0.01 * (1 - h / sigma) + 1e-6
    radial = field([[0.5 * cone_radius, 0, h], [1.01 * cone_radius, 0, h]])
    np.testing.assert_allclose(radial, [0.5 * (1 + sigma), 0.0], rtol=1e-9)
    np.testing.assert_allclose(field([[0, 0, -0.2]], linear_max=0.1), 0.0)


def test_loss_is_exactly_zero_with_zero_grad_when_disjoint(sphere):
    vertices, faces = _two_spheres(sphere, [0.2, 0.15])
    vertices.requires_grad_(True)
    loss = PenetrationLoss()(vertices, faces)
    assert loss.shape == (2,)
    assert torch.equal(loss, torch.zeros(2, dtype=loss.dtype))
    loss.sum().backward()
    assert torch.equal(vertices.grad, torch.zeros_like(vertices))


def test_each_sample_uses_its_own_vertices(sphere):
    """Catches the official code's bug of evaluating sample 0's triangles for the whole batch."""
    loss_fn = PenetrationLoss()
    vertices, faces = _two_spheres(sphere, [0.2, 0.094, 0.097])
    losses = loss_fn(vertices, faces)
    assert losses[0] == 0.0 and losses[1] > losses[2] > 0.0
    for b in range(3):
        torch.testing.assert_close(losses[b : b + 1], loss_fn(vertices[b : b + 1], faces))
    swapped = loss_fn(vertices.flip(0), faces)
    torch.testing.assert_close(swapped, losses.flip(0))
    # Precomputed pairs give the same result.
    pairs = find_collisions(vertices, faces)
    torch.testing.assert_close(loss_fn(vertices, faces, collision_pairs=pairs), losses)


def test_exponent_and_pair_count(sphere):
    vertices, faces = _two_spheres(sphere, [0.095])
    pairs = find_collisions(vertices, faces)
    assert pairs[0].shape[0] > 0
    paper = PenetrationLoss(exponent=4)(vertices, faces, pairs)
    mesh_isect = PenetrationLoss(exponent=8)(vertices, faces, pairs)
    squared = PenetrationLoss(exponent=2)(vertices, faces, pairs)
    # Per term, (1−Φ)Υ ≤ ~1 here, so higher powers give a smaller sum; Cauchy–Schwarz bounds the 8th power.
    assert 0 < mesh_isect < paper < squared
    num_terms = 2 * 3 * pairs[0].shape[0]
    assert paper <= torch.sqrt(mesh_isect * num_terms) + 1e-12


def test_gradcheck_with_fixed_pairs():
    tet = torch.tensor([[0.0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]], dtype=torch.float64)
    tet_faces = torch.tensor([[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]])
    faces = torch.cat([tet_faces, tet_faces + 4])
    vertices = torch.cat([tet, tet + torch.tensor([0.0021, 0.0023, 0.0019], dtype=torch.float64)])[None]
    pairs = find_collisions(vertices, faces)
    assert pairs[0].shape[0] > 0
    loss_fn = PenetrationLoss(sigma=5e-3)
    assert loss_fn(vertices, faces, pairs) > 0
    vertices.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: loss_fn(v, faces, pairs), (vertices,), eps=1e-8, atol=1e-6)


def test_gradient_step_separates_spheres(sphere):
    base = torch.as_tensor(sphere.vertices)
    shift = torch.tensor([0.094, 0.004, 0.0], dtype=torch.float64, requires_grad=True)
    faces = torch.cat([torch.as_tensor(sphere.faces), torch.as_tensor(sphere.faces) + len(base)])
    loss_fn = PenetrationLoss()

    def evaluate(offset: torch.Tensor) -> tuple[torch.Tensor, int]:
        vertices = torch.cat([base, base + offset])[None]
        return loss_fn(vertices, faces)[0], find_collisions(vertices.detach(), faces)[0].shape[0]

    loss, num_pairs = evaluate(shift)
    loss.backward()
    assert shift.grad[0] < 0  # pushing the right sphere further right reduces the loss
    step = shift.detach() - 3e-3 * shift.grad / shift.grad.norm()
    new_loss, new_pairs = evaluate(step)
    assert num_pairs > 0 and new_pairs < num_pairs
    assert new_loss < loss


def test_penetration_loss_bad_arguments(sphere):
    with pytest.raises(ValueError, match="sigma"):
        PenetrationLoss(sigma=0.0)
    with pytest.raises(ValueError, match="exponent"):
        PenetrationLoss(exponent=3)
    with pytest.raises(ValueError, match="vertices"):
        PenetrationLoss()(torch.zeros(4, 3), torch.zeros(1, 3, dtype=torch.int64))
    vertices, faces = _two_spheres(sphere, [0.095])
    with pytest.raises(ValueError, match="collision_pairs"):
        PenetrationLoss()(vertices, faces, collision_pairs=[])
    with pytest.raises(ValueError, match=r"collision_pairs must be integer \(K,2\) face indices"):
        PenetrationLoss()(vertices, faces, collision_pairs=[torch.tensor([[0, faces.shape[0]]])])
    with pytest.raises(ValueError, match="faces must have shape"):
        PenetrationLoss()(vertices, faces[:, :2])
    with pytest.raises(ValueError, match="faces must be an integer array"):
        PenetrationLoss()(vertices, faces.double())
    with pytest.raises(ValueError, match="vertices must be finite"):
        PenetrationLoss()(torch.full_like(vertices, float("nan")), faces)


def test_collision_percentage_definitions_and_close_frame_rule(sphere):
    base = torch.as_tensor(sphere.vertices)
    offsets = [0.09, 0.095, 0.13, 0.2]  # overlapping, overlapping, 30 mm gap, 100 mm gap
    left = base.expand(len(offsets), -1, -1)
    right = torch.stack([base + torch.tensor([dx, 0.0, 0.0], dtype=base.dtype) for dx in offsets])
    stats = collision_percentage(left, right, sphere.faces, sphere.faces)
    num_faces = 2 * len(sphere.faces)
    fused, faces = fuse_meshes([left, right], [sphere.faces, sphere.faces])
    pairs = find_collisions(fused, faces)
    expected_pairs = np.array([p.shape[0] for p in pairs]) / num_faces * 100
    expected_tris = np.array([len(set(p.flatten().tolist())) for p in pairs]) / num_faces * 100
    np.testing.assert_allclose(stats.pairs_percent, expected_pairs)
    np.testing.assert_allclose(stats.triangles_percent, expected_tris)
    assert stats.pairs_percent[0] > stats.pairs_percent[1] > 0 and stats.pairs_percent[2] == 0
    assert (stats.triangles_percent[:2] <= 2 * stats.pairs_percent[:2]).all()
    brute = [
        np.linalg.norm(left[b].numpy()[:, None] - right[b].numpy()[None], axis=-1).min()
        for b in range(len(offsets))
    ]
    np.testing.assert_allclose(stats.hand_distance_m, brute)
    assert stats.close.tolist() == [True, True, True, False]
    assert stats.mean_pairs_percent == pytest.approx(expected_pairs[:3].mean())
    assert stats.mean_triangles_percent == pytest.approx(expected_tris[:3].mean())
    strict = collision_percentage(left, right, sphere.faces, sphere.faces, max_hand_distance_m=0.02)
    assert strict.close.tolist() == [True, True, False, False]
    assert strict.mean_pairs_percent == pytest.approx(expected_pairs[:2].mean())
    none_close = collision_percentage(left[3:], right[3:], sphere.faces, sphere.faces)
    assert math.isnan(none_close.mean_pairs_percent) and math.isnan(none_close.mean_triangles_percent)
    with pytest.raises(ValueError, match="max_hand_distance_m"):
        collision_percentage(left, right, sphere.faces, sphere.faces, max_hand_distance_m=-1)


def test_min_hand_distance_shape_check():
    with pytest.raises(ValueError, match="left_vertices"):
        min_hand_distance(torch.zeros(2, 5, 3), torch.zeros(3, 5, 3))


@pytest.fixture(scope="module")
def hand_models():
    from ev2hands.hands.layer import load_hand_model

    return {side: load_hand_model(side, num_pca_comps=6, dtype=torch.float64) for side in ("left", "right")}


def _clap(hand_models, height: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Left and right hand palm to palm, the right one `height (B,)` metres above (+y) the left one.

    The left model mirrors the right in x; turned by π about z (about its wrist) it mirrors it in y. The
    right palm faces −y, so the right hand is put over the left wrist. Returns left, right `(B,778,3)` and
    the fused faces.
    """
    batch = height.shape[0]
    zeros = lambda n: torch.zeros(batch, n, dtype=torch.float64)  # noqa: E731
    rest = {
        side: model(
            global_orient=zeros(3)[:1], hand_pose=zeros(6)[:1], betas=zeros(10)[:1], transl=zeros(3)[:1]
        ).joints[0, 0]
        for side, model in hand_models.items()
    }
    wrist_offset = rest["left"] - rest["right"]
    transl = wrist_offset * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64) + zeros(3)
    transl = transl + height[:, None] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    left_orient = torch.tensor([[0.0, 0.0, math.pi]], dtype=torch.float64).expand(batch, -1)
    left = hand_models["left"](
        global_orient=left_orient, hand_pose=zeros(6), betas=zeros(10), transl=zeros(3)
    ).vertices
    right = hand_models["right"](
        global_orient=zeros(3), hand_pose=zeros(6), betas=zeros(10), transl=transl
    ).vertices
    faces = torch.cat([hand_models["left"].faces, hand_models["right"].faces + left.shape[1]])
    return left, right, faces


def test_both_hands_have_outward_normals(hand_models):
    from ev2hands.hands.standin import closed_faces

    for side, model in hand_models.items():
        zeros = lambda n: torch.zeros(1, n, dtype=torch.float64)  # noqa: E731
        output = model(global_orient=zeros(3), hand_pose=zeros(6), betas=zeros(10), transl=zeros(3))
        vertices = output.vertices
        mesh = trimesh.Trimesh(vertices[0].detach().numpy(), closed_faces(side), process=False)
        assert mesh.is_watertight and mesh.volume > 0, side


def _contact_height(hand_models) -> float:
    """Height of the right hand over the left at which the clapping hands first touch (bisection, metres)."""
    apart, touching = 0.2, 0.0
    for _ in range(30):
        mid = 0.5 * (apart + touching)
        left, right, faces = _clap(hand_models, torch.tensor([mid], dtype=torch.float64))
        if find_collisions(torch.cat([left, right], 1), faces)[0].shape[0] > 0:
            touching = mid
        else:
            apart = mid
    assert 0.0 < apart < 0.2
    return apart


def test_gradient_step_separates_two_hands(hand_models):
    height = torch.tensor([_contact_height(hand_models) - 0.006], dtype=torch.float64, requires_grad=True)
    loss_fn = PenetrationLoss()
    left, right, faces = _clap(hand_models, height)
    vertices = torch.cat([left, right], 1)
    num_pairs = find_collisions(vertices, faces)[0].shape[0]
    loss = loss_fn(vertices, faces)
    assert num_pairs > 20 and loss.item() > 0
    loss.sum().backward()
    assert height.grad[0] < 0  # descent lifts the right hand off the left one
    step = height.detach() - 4e-3 * torch.sign(height.grad)
    left, right, faces = _clap(hand_models, step)
    stepped = torch.cat([left, right], 1)
    assert find_collisions(stepped, faces)[0].shape[0] < num_pairs
    assert loss_fn(stepped, faces).item() < loss.item()


def test_hands_batch_uses_own_vertices_and_coll_percent(hand_models):
    contact = _contact_height(hand_models)
    depths = [0.008, -0.1, 0.004, -0.03]  # metres past first contact (negative: gap)
    left, right, faces = _clap(hand_models, torch.tensor([contact - d for d in depths], dtype=torch.float64))
    vertices = torch.cat([left, right], 1)
    losses = PenetrationLoss()(vertices, faces)
    assert losses[1] == 0 and losses[3] == 0 and losses[0] > losses[2] > 0
    torch.testing.assert_close(losses[2:3], PenetrationLoss()(vertices[2:3], faces))
    stats = collision_percentage(left, right, hand_models["left"].faces, hand_models["right"].faces)
    assert stats.close.tolist() == [True, False, True, True]
    assert stats.pairs_percent[0] > stats.pairs_percent[2] > 0 and stats.pairs_percent[3] == 0
    assert stats.mean_pairs_percent == pytest.approx(stats.pairs_percent[[0, 2, 3]].mean())


def test_float32_and_numpy_inputs(sphere):
    vertices, faces = _two_spheres(sphere, [0.094, 0.2])
    loss64 = PenetrationLoss()(vertices, faces)
    loss32 = PenetrationLoss()(vertices.float(), faces)
    assert loss32.dtype == torch.float32
    torch.testing.assert_close(loss32.double(), loss64, rtol=1e-3, atol=1e-9)
    half = len(sphere.vertices)
    from_numpy = collision_percentage(
        vertices[:, :half].numpy(), vertices[:, half:].numpy(), sphere.faces, sphere.faces
    )
    from_torch = collision_percentage(vertices[:, :half], vertices[:, half:], sphere.faces, sphere.faces)
    np.testing.assert_array_equal(from_numpy.num_pairs, from_torch.num_pairs)
    assert from_numpy.num_pairs[0] > 0 and from_numpy.num_pairs[1] == 0
