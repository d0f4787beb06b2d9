"""Triangle–triangle collision detection: known answers, touching semantics, fcl agreement, batching."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from ev2hands.hands import find_collisions
from ev2hands.hands.collisions import (
    find_collisions_bruteforce,
    fuse_hands,
    fuse_meshes,
    triangles_intersect,
)

TET_VERTICES = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
# Outward-oriented faces: base z=0, side x=0, side y=0, slanted x+y+z=1.
TET_FACES = np.array([[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]])


def _shift(vertices: np.ndarray, *offset: float) -> np.ndarray:
    return np.asarray(vertices) + np.asarray(offset)


def _pairs(vertices_list: list[np.ndarray], faces_list: list[np.ndarray], **kwargs) -> set[tuple[int, int]]:
    vertices, faces = fuse_meshes(
        [torch.as_tensor(v)[None] for v in vertices_list], [torch.as_tensor(f) for f in faces_list]
    )
    result = find_collisions(vertices, faces, **kwargs)[0]
    reference = find_collisions_bruteforce(vertices, faces, **kwargs)[0]
    assert torch.equal(result, reference)
    assert torch.equal(find_collisions(vertices, faces, broad_phase="sweep", **kwargs)[0], reference)
    return {(int(i), int(j)) for i, j in result}


def _fcl_pairs(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh) -> set[tuple[int, int]]:
    """Contact face pairs between two meshes from python-fcl (the engine behind trimesh.collision)."""
    objects = [
        fcl.CollisionObject(trimesh.collision.mesh_to_BVH(m), fcl.Transform()) for m in (mesh_a, mesh_b)
    ]
    request = fcl.CollisionRequest(num_max_contacts=1_000_000, enable_contact=True)
    result = fcl.CollisionResult()
    fcl.collide(objects[0], objects[1], request, result)
    return {(c.b1, c.b2) for c in result.contacts}


def _inter_pairs(pairs: torch.Tensor, num_faces_a: int) -> set[tuple[int, int]]:
    return {(int(i), int(j) - num_faces_a) for i, j in pairs if i < num_faces_a <= j}


def test_disjoint_tetrahedra_have_no_collisions():
    assert _pairs([TET_VERTICES, _shift(TET_VERTICES, 1.5, 0, 0)], [TET_FACES, TET_FACES]) == set()
    # Overlapping bounding boxes but separated by the slanted plane.
    assert _pairs([TET_VERTICES, TET_VERTICES * 0.4 + 0.45], [TET_FACES, TET_FACES]) == set()


def test_spike_through_tetrahedron_known_faces():
    spike_low = np.array([[0.2, 0.2, -0.5], [0.25, 0.2, -0.5], [0.2, 0.25, 0.3]])
    spike_high = np.array([[0.2, 0.2, -0.5], [0.25, 0.2, -0.5], [0.2, 0.25, 0.9]])
    spike_face = np.array([[0, 1, 2]])
    # Face 4 is the spike; it pierces the base (face 0) only, or the base and the slanted face (3).
    assert _pairs([TET_VERTICES, spike_low], [TET_FACES, spike_face]) == {(0, 4)}
    assert _pairs([TET_VERTICES, spike_high], [TET_FACES, spike_face]) == {(0, 4), (3, 4)}


def test_interpenetrating_tetrahedra_known_faces():
    # B: apex up, base triangle at z = -0.5 below A. Faces 4, 5, 6 are B's sides, 7 its base.
    base = np.array([[0.1, 0.1, -0.5], [0.4, 0.1, -0.5], [0.1, 0.4, -0.5]])
    faces_b = np.array([[0, 1, 3], [1, 2, 3], [2, 0, 3], [0, 2, 1]])
    sides = {4, 5, 6}
    # Apex at z = 0.1 inside A: each side crosses A's base (face 0) and nothing else; B's base is below A.
    shallow = np.concatenate([base, [[0.2, 0.2, 0.1]]])
    assert _pairs([TET_VERTICES, shallow], [TET_FACES, faces_b]) == {(0, s) for s in sides}
    # Apex at (0.4, 0.4, 0.5): x + y + z = 1.3, so every side also crosses the slanted face (3).
    deep = np.concatenate([base, [[0.4, 0.4, 0.5]]])
    assert _pairs([TET_VERTICES, deep], [TET_FACES, faces_b]) == {(f, s) for f in (0, 3) for s in sides}
    # Apex exactly on A's base: touching only.
    on_face = np.concatenate([base, [[0.2, 0.2, 0.0]]])
    assert _pairs([TET_VERTICES, on_face], [TET_FACES, faces_b]) == set()
    assert _pairs([TET_VERTICES, on_face], [TET_FACES, faces_b], touching_counts_as_collision=True) == {
        (0, s) for s in sides
    }


def test_touching_tetrahedra_semantics():
    mirrored = TET_VERTICES * [1, 1, -1]
    mirrored_faces = TET_FACES[:, ::-1].copy()
    # Different meshes sharing the base triangle position: every face pair shares a vertex position.
    assert _pairs([TET_VERTICES, mirrored], [TET_FACES, mirrored_faces]) == set()
    touching = _pairs(
        [TET_VERTICES, mirrored], [TET_FACES, mirrored_faces], touching_counts_as_collision=True
    )
    assert touching == {(i, j) for i in range(4) for j in range(4, 8)}


def test_shared_vertex_exclusion_is_by_index():
    # One mesh, two triangles sharing an edge: by index (excluded) or by position only (touching).
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, 1], [0, 0, 0], [1, 0, 0]])
    by_index = np.array([[0, 1, 2], [0, 1, 3]])
    by_position = np.array([[0, 1, 2], [4, 5, 3]])
    for touching in (False, True):
        assert _pairs([vertices], [by_index], touching_counts_as_collision=touching) == set()
    assert _pairs([vertices], [by_position]) == set()
    assert _pairs([vertices], [by_position], touching_counts_as_collision=True) == {(0, 1)}


def test_box_known_answers():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    faces = np.asarray(box.faces)
    assert _pairs([box.vertices, _shift(box.vertices, 2.0, 0, 0)], [faces, faces]) == set()
    # Face to face contact at x = 0.5: touching only.
    touching_offset = _shift(box.vertices, 1.0, 0.0, 0.0)
    assert _pairs([box.vertices, touching_offset], [faces, faces]) == set()
    touching = _pairs([box.vertices, touching_offset], [faces, faces], touching_counts_as_collision=True)
    plus_x = set(np.flatnonzero(box.face_normals[:, 0] > 0.5).tolist())
    minus_x = {int(f) + 12 for f in np.flatnonzero(box.face_normals[:, 0] < -0.5)}
    assert {(a, b) for a in plus_x for b in minus_x} <= touching
    on_plane_a = {f for f in range(12) if np.isclose(box.vertices[faces[f], 0], 0.5).any()}
    on_plane_b = {f + 12 for f in range(12) if np.isclose(touching_offset[faces[f], 0], 0.5).any()}
    assert all(a in on_plane_a and b in on_plane_b for a, b in touching)

    # Interpenetrating boxes offset by (0.9, 0.3, 0.2): the +x/+y/+z sides of A cross the −x/−y/−z sides
    # of B, except the parallel pairs.
    pairs = _pairs([box.vertices, _shift(box.vertices, 0.9, 0.3, 0.2)], [faces, faces])
    sides = np.rint(box.face_normals).astype(int)
    side_pairs = {(tuple(sides[i]), tuple(sides[j - 12])) for i, j in pairs}
    axes = np.eye(3, dtype=int)
    expected = {(tuple(axes[a]), tuple(-axes[b])) for a in range(3) for b in range(3) if a != b}
    assert all(i < 12 <= j for i, j in pairs)
    assert side_pairs == expected


def test_triangles_intersect_cases():
    base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    crossing = np.array([[0.2, 0.2, -1], [0.3, 0.2, 1], [0.2, 0.3, 1]])
    assert triangles_intersect(base, crossing)
    assert not triangles_intersect(base, _shift(crossing, 2, 0, 0))
    coplanar_overlap = _shift(base * 0.5, 0.1, 0.1, 0)
    assert not triangles_intersect(base, coplanar_overlap)
    assert triangles_intersect(base, coplanar_overlap, touching_counts_as_collision=True)
    coplanar_apart = _shift(base, 0.6, 0.6, 0)  # beyond the hypotenuse x + y = 1
    assert not triangles_intersect(base, coplanar_apart, touching_counts_as_collision=True)
    vertex_on_face = np.array([[0.25, 0.25, 0.0], [0.3, 0.25, 1], [0.25, 0.3, 1]])
    assert not triangles_intersect(base, vertex_on_face)
    assert triangles_intersect(base, vertex_on_face, touching_counts_as_collision=True)
    # Parallel planes, no contact; and an edge-through-edge crossing that the 9 edge axes must not miss.
    assert not triangles_intersect(base, _shift(base, 0, 0, 1e-3), touching_counts_as_collision=True)
    slab = np.array([[0.5, -1, 0.5], [0.5, 2, 0.5], [0.5, 0.5, -1]])
    assert triangles_intersect(base, slab)
    with pytest.raises(ValueError, match="triangles"):
        triangles_intersect(base[:2], base)


def test_mesh_against_translated_copy():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    num_faces = len(sphere.faces)
    vertices = torch.as_tensor(sphere.vertices)
    near = vertices + torch.tensor([0.06, 0.01, 0.0])
    far = vertices + torch.tensor([0.2, 0.0, 0.0])
    fused_near, faces = fuse_meshes([vertices[None], near[None]], [sphere.faces, sphere.faces])
    fused_far, _ = fuse_meshes([vertices[None], far[None]], [sphere.faces, sphere.faces])
    pairs_near = find_collisions(fused_near, faces)[0]
    assert pairs_near.shape[0] > 50
    assert bool(((pairs_near[:, 0] < num_faces) & (pairs_near[:, 1] >= num_faces)).all())
    assert find_collisions(fused_far, faces)[0].shape == (0, 2)
    assert find_collisions(vertices[None], sphere.faces)[0].shape == (0, 2)


def test_self_intersection_found_within_one_mesh():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    vertices = np.array(sphere.vertices)
    top = int(np.argmax(vertices[:, 2]))
    vertices[top] = [0.05, 0.03, -1.6]  # pushed through the bottom
    pairs = find_collisions(torch.as_tensor(vertices)[None], sphere.faces)[0]
    assert pairs.shape[0] > 0
    top_faces = set(np.flatnonzero((sphere.faces == top).any(1)).tolist())
    assert all(int(i) in top_faces or int(j) in top_faces for i, j in pairs)
    assert torch.equal(pairs, find_collisions_bruteforce(torch.as_tensor(vertices)[None], sphere.faces)[0])


def _random_rigid(rng: np.random.Generator, spread: float) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    transform[:3, 3] = rng.normal(size=3) * spread
    return transform


def test_agrees_with_fcl_on_random_rigid_placements():
    rng = np.random.default_rng(7)
    mesh_a = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    mesh_b = trimesh.creation.capsule(height=0.08, radius=0.02, count=[24, 24])
    num_faces_a = len(mesh_a.faces)
    total = 0
    for _ in range(6):
        placed_a = mesh_a.copy().apply_transform(_random_rigid(rng, 0.01))
        placed_b = mesh_b.copy().apply_transform(_random_rigid(rng, 0.02))
        vertices, faces = fuse_meshes(
            [torch.as_tensor(placed_a.vertices)[None], torch.as_tensor(placed_b.vertices)[None]],
            [placed_a.faces, placed_b.faces],
        )
        ours = _inter_pairs(find_collisions(vertices, faces)[0], num_faces_a)
        assert ours == _fcl_pairs(placed_a, placed_b)
        total += len(ours)
    assert total > 100


def test_batched_samples_are_independent_and_match_bruteforce():
    rng = np.random.default_rng(3)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    base = torch.as_tensor(sphere.vertices)
    samples = []
    for _ in range(4):
        transform = _random_rigid(rng, 0.03)
        moved = base @ torch.as_tensor(transform[:3, :3]).T + torch.as_tensor(transform[:3, 3])
        samples.append(torch.cat([base, moved]))
    vertices = torch.stack(samples)
    faces = torch.cat([torch.as_tensor(sphere.faces), torch.as_tensor(sphere.faces) + len(base)])
    for touching in (False, True):
        batched = find_collisions(vertices, faces, touching_counts_as_collision=touching, num_threads=2)
        reference = find_collisions_bruteforce(vertices, faces, touching_counts_as_collision=touching)
        assert len(batched) == 4
        for b in range(4):
            alone = find_collisions(vertices[b : b + 1], faces, touching_counts_as_collision=touching)[0]
            assert torch.equal(batched[b], alone)
            assert torch.equal(batched[b], reference[b])
            swept = find_collisions(
                vertices[b : b + 1], faces, touching_counts_as_collision=touching, broad_phase="sweep"
            )[0]
            assert torch.equal(swept, reference[b])
            assert batched[b].dtype == torch.int64
            assert bool((batched[b][:, 0] < batched[b][:, 1]).all())
    assert len({tuple(p.flatten().tolist()) for p in batched}) > 1


def test_numpy_float32_input_and_fuse_hands_offsets():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    left = np.asarray(sphere.vertices, dtype=np.float32)[None]
    right = left + np.array([0.06, 0.0, 0.0], dtype=np.float32)
    vertices, faces = fuse_hands(left, right, sphere.faces, sphere.faces)
    assert vertices.shape == (1, 2 * len(sphere.vertices), 3)
    assert int(faces[len(sphere.faces) :].min()) == len(sphere.vertices)
    pairs = find_collisions(vertices.numpy(), faces.numpy())
    assert isinstance(pairs[0], torch.Tensor) and pairs[0].device.type == "cpu"
    assert pairs[0].shape[0] > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_inputs_return_cuda_tensors():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    vertices = torch.as_tensor(sphere.vertices)
    fused, faces = fuse_meshes([vertices[None], (vertices + 0.06)[None]], [sphere.faces, sphere.faces])
    on_gpu = find_collisions(fused.cuda(), faces.cuda())[0]
    assert on_gpu.device.type == "cuda"
    assert torch.equal(on_gpu.cpu(), find_collisions(fused, faces)[0])
    assert torch.equal(find_collisions_bruteforce(fused.cuda(), faces.cuda())[0].cpu(), on_gpu.cpu())


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((5, 3)), np.zeros((1, 3), dtype=np.int64), "vertices must have shape"),
        (np.zeros((1, 5, 2)), np.zeros((1, 3), dtype=np.int64), "vertices must have shape"),
        (np.zeros((1, 5, 3), dtype=np.int64), np.zeros((1, 3), dtype=np.int64), "floating point"),
        (np.zeros((1, 5, 3)), np.zeros((1, 4), dtype=np.int64), "faces must have shape"),
        (np.zeros((1, 5, 3)), np.zeros((1, 3)), "integer"),
        (np.zeros((1, 5, 3)), np.array([[0, 1, 5]]), r"\[0, 5\)"),
        (np.full((1, 5, 3), np.nan), np.array([[0, 1, 2]]), "finite"),
        ([[0.0, 0.0, 0.0]], np.array([[0, 1, 2]]), "torch.Tensor or numpy"),
    ],
)
def test_bad_input_raises(vertices, faces, message):
    with pytest.raises(ValueError, match=message):
        find_collisions(vertices, faces)
    with pytest.raises(ValueError, match=message):
        find_collisions_bruteforce(vertices, faces)


def test_unknown_broad_phase_raises():
    with pytest.raises(ValueError, match="broad_phase"):
        find_collisions(np.zeros((1, 3, 3)), np.array([[0, 1, 2]]), broad_phase="octree")


@pytest.fixture(scope="module")
def hand_meshes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Stand-in hands at a mildly curled pose: side -> (vertices (778,3) metres, faces (1538,3))."""
    from ev2hands.hands.layer import load_hand_model

    meshes = {}
    for side in ("left", "right"):
        model = load_hand_model(side, num_pca_comps=6)
        output = model(
            global_orient=torch.zeros(1, 3),
            hand_pose=torch.full((1, 6), 0.3),
            betas=torch.zeros(1, 10),
            transl=torch.zeros(1, 3),
        )
        meshes[side] = (output.vertices[0].detach().double().numpy(), np.asarray(model.faces))
    return meshes


def test_hand_against_translated_copy(hand_meshes):
    vertices, faces = hand_meshes["right"]
    num_faces = len(faces)
    fused_faces = np.concatenate([faces, faces + len(vertices)])
    near = np.stack([np.concatenate([vertices, _shift(vertices, 0.004, 0.006, 0.002)])])
    far = np.stack([np.concatenate([vertices, _shift(vertices, 0.0, 0.3, 0.0)])])
    pairs_near = find_collisions(near, fused_faces)[0]
    inter = (pairs_near[:, 0] < num_faces) & (pairs_near[:, 1] >= num_faces)
    assert int(inter.sum()) > 100
    alone = find_collisions(vertices[None], faces)[0]
    pairs_far = find_collisions(far, fused_faces)[0]
    # Far apart: only each copy's own self-intersections (the same pairs twice).
    expected_far = torch.cat([alone, alone + num_faces])
    assert torch.equal(pairs_far, expected_far)
    assert torch.equal(pairs_near, find_collisions_bruteforce(near, fused_faces)[0])


def test_two_hands_agree_with_fcl_on_random_rigid_placements(hand_meshes):
    rng = np.random.default_rng(11)
    left_vertices, left_faces = hand_meshes["left"]
    right_vertices, right_faces = hand_meshes["right"]
    total = 0
    for _ in range(5):
        placed = []
        for vertices, faces, spread in (
            (left_vertices, left_faces, 0.0),
            (right_vertices, right_faces, 0.02),
        ):
            centred = trimesh.Trimesh(vertices - vertices.mean(0), faces, process=False)
            placed.append(centred.apply_transform(_random_rigid(rng, spread)))
        fused, fused_faces = fuse_hands(
            placed[0].vertices[None], placed[1].vertices[None], placed[0].faces, placed[1].faces
        )
        ours = _inter_pairs(find_collisions(fused, fused_faces)[0], len(left_faces))
        assert ours == _fcl_pairs(placed[0], placed[1])
        total += len(ours)
    assert total > 50


def test_grid_handles_mixed_triangle_sizes_far_from_origin():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    big = np.array([[-1.0, -1.0, 0.01], [1.0, -1.0, 0.0], [0.0, 1.5, -0.01]])  # cuts the sphere
    far = np.array([1000.0, -500.0, 250.0])
    vertices = [np.asarray(sphere.vertices) + far, big + far]
    fused, faces = fuse_meshes(
        [torch.as_tensor(v)[None] for v in vertices], [sphere.faces, np.array([[0, 1, 2]])]
    )
    pairs = find_collisions(fused, faces)[0]
    assert pairs.shape[0] > 20 and bool((pairs[:, 1] == len(sphere.faces)).all())
    assert torch.equal(pairs, find_collisions_bruteforce(fused, faces)[0])
    assert torch.equal(pairs, find_collisions(fused, faces, broad_phase="sweep")[0])


def test_grid_copes_with_meshes_far_apart_on_every_axis():
    """Three spheres, one 10^5 m away on x, y and z: the grid's cell count must not overflow int64."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    base = np.asarray(sphere.vertices)
    parts = [base, _shift(base, 0.06, 0.0, 0.0), base + 1e5]
    fused, faces = fuse_meshes([torch.as_tensor(v)[None] for v in parts], [sphere.faces] * 3)
    pairs = find_collisions(fused, faces)[0]
    num_faces = len(sphere.faces)
    assert pairs.shape[0] > 20 and bool((pairs < 2 * num_faces).all())
    assert torch.equal(pairs, find_collisions(fused, faces, broad_phase="sweep")[0])
    near, _ = fuse_meshes([torch.as_tensor(v)[None] for v in parts[:2]], [sphere.faces] * 2)
    assert torch.equal(pairs, find_collisions(near, faces[: 2 * num_faces])[0])
