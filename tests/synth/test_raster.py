"""CPU rasterizer against trimesh ray casting, plus clipping, culling, interpolation and labels."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.raster import empty_fragments, face_values, interpolate, merge_meshes, rasterize

SMALL_CAMERA = PinholeCamera.from_vfov(160, 120, 30.0)


def _ray_cast(
    vertices: np.ndarray, faces: np.ndarray, camera: PinholeCamera
) -> tuple[np.ndarray, np.ndarray]:
    """trimesh first hit per pixel centre: face id (H, W) (-1 = miss) and depth z (H, W) (inf = miss)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    rays = camera.pixel_rays().reshape(-1, 3)
    locations, ray_idx, tri_idx = mesh.ray.intersects_location(np.zeros_like(rays), rays, multiple_hits=False)
    face_id = np.full(len(rays), -1, dtype=np.int64)
    depth = np.full(len(rays), np.inf)
    face_id[ray_idx] = tri_idx
    depth[ray_idx] = locations[:, 2]
    return face_id.reshape(camera.height, camera.width), depth.reshape(camera.height, camera.width)


def _sphere() -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.08)
    return mesh.vertices + np.array([0.02, -0.015, 0.45]), mesh.faces


def _box() -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.creation.box(extents=[0.12, 0.08, 0.1])
    rotation = trimesh.transformations.euler_matrix(0.4, 0.7, 0.2)
    mesh.apply_transform(rotation)
    return mesh.vertices + np.array([-0.03, 0.01, 0.5]), mesh.faces


def _two_overlapping() -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.06)
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.3, sections=24)
    cylinder.apply_transform(trimesh.transformations.euler_matrix(0.3, 1.2, 0.0))
    verts, faces, _ = merge_meshes(
        [
            (sphere.vertices + np.array([0.0, 0.0, 0.5]), sphere.faces),
            (cylinder.vertices + np.array([0.02, 0.0, 0.42]), cylinder.faces),
        ]
    )
    return verts, faces


@pytest.mark.parametrize("make_mesh", [_sphere, _box, _two_overlapping], ids=["sphere", "box", "two_meshes"])
def test_visibility_and_depth_match_trimesh(make_mesh) -> None:  # type: ignore[no-untyped-def]
    verts, faces = make_mesh()
    frags = rasterize(verts, faces, SMALL_CAMERA)
    ref_face, ref_depth = _ray_cast(verts, faces, SMALL_CAMERA)
    covered = (ref_face >= 0) | (frags.face_id >= 0)
    assert covered.sum() > 500
    agreement = (ref_face == frags.face_id)[covered].mean()
    assert agreement >= 0.995, agreement
    same = (ref_face == frags.face_id) & (ref_face >= 0)
    np.testing.assert_allclose(frags.depth[same], ref_depth[same], rtol=0, atol=1e-5)
    assert np.isinf(frags.depth[frags.face_id < 0]).all()
    # closed meshes seen from outside show front faces only
    assert frags.front_facing[frags.face_id >= 0].all()


@pytest.mark.slow
def test_full_davis346_sphere_matches_trimesh() -> None:
    verts, faces = _sphere()
    camera = PinholeCamera.davis346()
    frags = rasterize(verts, faces, camera)
    ref_face, _ = _ray_cast(verts, faces, camera)
    covered = (ref_face >= 0) | (frags.face_id >= 0)
    assert (ref_face == frags.face_id)[covered].mean() >= 0.995


def test_near_plane_clipping_keeps_the_visible_part_of_long_triangles() -> None:
    # a floor below the camera that extends behind it: two huge triangles crossing z = 0
    verts = np.array([[-1.0, 0.15, -1.0], [1.0, 0.15, -1.0], [1.0, 0.15, 3.0], [-1.0, 0.15, 3.0]])
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    frags = rasterize(verts, faces, SMALL_CAMERA)
    ref_face, ref_depth = _ray_cast(verts, faces, SMALL_CAMERA)
    covered = (ref_face >= 0) | (frags.face_id >= 0)
    assert covered.sum() > 0.3 * covered.size
    assert (ref_face == frags.face_id)[covered].mean() >= 0.995
    same = (ref_face == frags.face_id) & (ref_face >= 0)
    np.testing.assert_allclose(frags.depth[same], ref_depth[same], rtol=1e-9, atol=1e-5)


def test_fully_behind_camera_is_dropped() -> None:
    verts, faces = _sphere()
    frags = rasterize(verts * [1, 1, -1], faces, SMALL_CAMERA)
    assert (frags.face_id == -1).all()


def test_backface_handling_from_inside_a_sphere() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    both = rasterize(mesh.vertices, mesh.faces, SMALL_CAMERA)
    assert (both.face_id >= 0).all()
    assert not both.front_facing.any()  # only the inside (back) of the faces is seen
    culled = rasterize(mesh.vertices, mesh.faces, SMALL_CAMERA, cull_backfaces=True)
    assert (culled.face_id == -1).all()
    # flipping the winding makes the same faces front-facing
    flipped = rasterize(mesh.vertices, mesh.faces[:, ::-1], SMALL_CAMERA, cull_backfaces=True)
    assert (flipped.face_id >= 0).all() and flipped.front_facing.all()


def test_culling_a_closed_mesh_seen_from_outside_changes_nothing() -> None:
    verts, faces = _box()
    both = rasterize(verts, faces, SMALL_CAMERA)
    culled = rasterize(verts, faces, SMALL_CAMERA, cull_backfaces=True)
    np.testing.assert_array_equal(both.face_id, culled.face_id)


def test_perspective_correct_barycentrics_reconstruct_the_surface_point() -> None:
    verts, faces = _box()
    frags = rasterize(verts, faces, SMALL_CAMERA)
    points = interpolate(frags, faces, verts)
    mask = frags.mask
    np.testing.assert_allclose(points[..., 2][mask], frags.depth[mask], atol=1e-12)
    rays = SMALL_CAMERA.pixel_rays()
    np.testing.assert_allclose(points[mask], rays[mask] * frags.depth[mask][:, None], atol=1e-12)
    bary = frags.bary[mask]
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    assert bary.min() > -1e-9
    assert (frags.bary[~mask] == 0).all()
    # a vertex attribute that is an affine function of position interpolates exactly
    colour = verts @ np.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]]) + [0.1, 0.2]
    got = interpolate(frags, faces, colour, fill=-7.0)
    np.testing.assert_allclose(
        got[mask], points[mask] @ np.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]]) + [0.1, 0.2], atol=1e-12
    )
    assert (got[~mask] == -7.0).all()


def test_merge_meshes_object_ids_give_a_label_map() -> None:
    near = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    far = trimesh.creation.box(extents=[0.3, 0.3, 0.05])
    verts, faces, object_id = merge_meshes(
        [
            (far.vertices + np.array([0, 0, 0.8]), far.faces),
            (near.vertices + np.array([0, 0, 0.4]), near.faces),
        ]
    )
    assert faces.max() == len(verts) - 1 and object_id.tolist() == [0] * 12 + [1] * 12
    frags = rasterize(verts, faces, SMALL_CAMERA)
    labels = face_values(frags, (object_id + 1).astype(np.uint8))
    assert labels.dtype == np.uint8
    centre = labels[SMALL_CAMERA.height // 2, SMALL_CAMERA.width // 2]
    assert centre == 2  # the near box occludes the far one
    assert set(np.unique(labels).tolist()) == {0, 1, 2}
    # near box pixels: depth of the near face (z = 0.4 - 0.025)
    np.testing.assert_allclose(frags.depth[labels == 2], 0.375, atol=1e-12)
    np.testing.assert_allclose(frags.depth[labels == 1], 0.775, atol=1e-12)


def test_invalid_inputs_raise() -> None:
    verts, faces = _sphere()
    with pytest.raises(ValueError, match="vertices_cam"):
        rasterize(verts[:, :2], faces, SMALL_CAMERA)
    with pytest.raises(ValueError, match="faces"):
        rasterize(verts, faces + len(verts), SMALL_CAMERA)
    with pytest.raises(ValueError, match="faces"):
        rasterize(verts, faces.astype(float), SMALL_CAMERA)
    with pytest.raises(ValueError, match="NaN"):
        rasterize(np.full_like(verts, np.nan), faces, SMALL_CAMERA)
    with pytest.raises(ValueError, match="near"):
        rasterize(verts, faces, SMALL_CAMERA, near=0.0)
    with pytest.raises(ValueError, match="camera"):
        rasterize(verts, faces, "davis346")  # type: ignore[arg-type]
    frags = rasterize(verts, faces, SMALL_CAMERA)
    with pytest.raises(ValueError, match="vertex_attributes"):
        interpolate(frags, faces, np.zeros((3, 2)))


def _brute_force_face_id(verts: np.ndarray, faces: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Z-buffer by evaluating every triangle's edge functions at every pixel centre (numpy, no clipping)."""
    cols, rows = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    inv_depth = np.zeros((camera.height, camera.width))
    face_id = np.full((camera.height, camera.width), -1, dtype=np.int32)
    w = 1.0 / verts[:, 2]
    u = camera.fx * verts[:, 0] * w + camera.cx
    v = camera.fy * verts[:, 1] * w + camera.cy
    for f, (i0, i1, i2) in enumerate(faces):
        (u0, u1, u2), (v0, v1, v2), (w0, w1, w2) = u[[i0, i1, i2]], v[[i0, i1, i2]], w[[i0, i1, i2]]
        area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
        if area == 0.0:
            continue
        inv_area = 1.0 / area
        l0 = (v1 - v2) * inv_area * cols + ((u2 - u1) * inv_area * rows + (u1 * v2 - u2 * v1) * inv_area)
        l1 = (v2 - v0) * inv_area * cols + ((u0 - u2) * inv_area * rows + (u2 * v0 - u0 * v2) * inv_area)
        l2 = (v0 - v1) * inv_area * cols + ((u1 - u0) * inv_area * rows + (u0 * v1 - u1 * v0) * inv_area)
        inv_z = l0 * w0 + l1 * w1 + l2 * w2
        win = (l0 >= 0) & (l1 >= 0) & (l2 >= 0) & (inv_z > inv_depth)
        inv_depth[win] = inv_z[win]
        face_id[win] = f
    return face_id


def test_span_scan_loses_no_pixel_of_thin_long_and_flat_triangles() -> None:
    # slivers, long diagonals, nearly horizontal/vertical edges and big triangles, all in front of the camera
    rng = np.random.default_rng(3)
    camera = PinholeCamera.from_vfov(90, 70, 40.0)
    tris = []
    for _ in range(150):
        kind = rng.integers(0, 3)
        centre = rng.uniform([-0.2, -0.15, 0.4], [0.2, 0.15, 0.8])
        if kind == 0:  # long thin sliver in a random direction
            direction = rng.normal(size=3) * [1, 1, 0.1]
            tri = centre + np.array([-direction, direction, direction + rng.normal(0, 0.002, 3)]) * 0.1
        elif kind == 1:  # one nearly horizontal edge
            tri = centre + np.array([[-0.1, 0.0, 0.0], [0.1, 1e-9, 0.0], rng.normal(0, 0.05, 3)])
        else:
            tri = centre + rng.normal(0, 0.05, (3, 3))
        tris.append(tri)
    verts = np.concatenate(tris)
    faces = np.arange(len(verts)).reshape(-1, 3)
    frags = rasterize(verts, faces, camera)
    expected = _brute_force_face_id(verts, faces, camera)
    assert (expected >= 0).mean() > 0.3
    np.testing.assert_array_equal(frags.face_id, expected)


def test_reused_output_buffers_equal_fresh_results() -> None:
    verts, faces = _two_overlapping()
    buffer = empty_fragments(SMALL_CAMERA)
    for shift, cull in ((0.0, False), (0.03, True), (5.0, False), (-0.02, False)):  # 5 m: nothing visible
        moved = verts + np.array([shift, 0.0, 0.0])
        fresh = rasterize(moved, faces, SMALL_CAMERA, cull_backfaces=cull)
        reused = rasterize(moved, faces, SMALL_CAMERA, cull_backfaces=cull, out=buffer)
        assert reused is buffer
        for name in ("depth", "face_id", "bary", "front_facing"):
            assert getattr(reused, name).tobytes() == getattr(fresh, name).tobytes(), name
    with pytest.raises(ValueError, match=r"out\.depth"):
        rasterize(verts, faces, SMALL_CAMERA, out=empty_fragments(PinholeCamera.from_vfov(80, 60, 30.0)))
