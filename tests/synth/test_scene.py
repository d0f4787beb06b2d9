"""Scene: labels come from geometry, forearms, vertex noise, no flicker, shading kernel, backgrounds."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.render.backgrounds import (
    PROCEDURAL_KINDS,
    list_photos,
    load_photo,
    make_background,
    procedural_background,
)
from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.raster import rasterize
from ev2hands.synth.render.scene import Scene, SceneConfig
from ev2hands.synth.render.shading import random_light_rig, shade, shade_fragments, vertex_normals


@pytest.fixture(scope="module")
def models():
    from ev2hands.synth.dataset.pipeline import load_hand_models

    return load_hand_models(6, False)


@pytest.fixture(scope="module")
def motion(models):
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subjects

    subject = make_subjects("train", 1, seed=0)[0]
    return make_action("occlusion", 0.2, subject, seed=1, models=models), subject


def _scene(motion, models, seed=0, camera=None, **cfg):
    mot, subject = motion
    return Scene(
        mot,
        models,
        camera or PinholeCamera.davis346(),
        SceneConfig.from_dict(cfg),
        np.random.default_rng(seed),
        subject.skin_albedo,
    )


def test_label_map_is_the_visible_geometry(motion, models) -> None:
    scene = _scene(motion, models)
    cam = scene.camera
    geo = scene.geometry(np.array([100_000]))
    render = scene.render(geo, 0)
    assert render.rgb.shape == (cam.height, cam.width, 3) and render.rgb.dtype == np.float32
    assert render.label.dtype == np.uint8 and set(np.unique(render.label)) <= {0, 1, 2}
    for side in (0, 1):
        alone = rasterize(geo.hand_vertices[0, side], scene.hand_faces[side], cam)
        visible = alone.mask & np.isclose(render.depth, alone.depth, atol=1e-9)
        assert visible.sum() > 200
        assert np.array_equal(render.label == side + 1, visible)


def test_forearm_cylinder_attached_at_wrist_with_radius(motion, models) -> None:
    scene = _scene(motion, models)
    geo = scene.geometry(np.array([0, 50_000]))
    segs = scene.config.forearm_segments
    for side in (0, 1):
        wrist = geo.joints[:, side, 0]
        start = geo.forearm_vertices[:, side, :segs]
        end = geo.forearm_vertices[:, side, segs : 2 * segs]
        axis = end.mean(1) - start.mean(1)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        np.testing.assert_allclose(start.mean(1), wrist, atol=1e-9)
        radial = start - wrist[:, None]
        radial -= np.einsum("tvc,tc->tv", radial, axis)[..., None] * axis[:, None]
        np.testing.assert_allclose(np.linalg.norm(radial, axis=-1), 0.0275, rtol=1e-9)
        # pointing away from the fingers (wrist → middle MCP reversed, blended with the elbow direction)
        hand_axis = geo.joints[:, side, 9] - wrist
        assert np.all(np.einsum("tc,tc->t", axis, hand_axis) < 0)


def test_vertex_noise_std_and_rigid_with_the_hand(motion, models) -> None:
    noisy = _scene(motion, models, seed=3)
    clean = _scene(motion, models, seed=3, vertex_noise_std_m=0.0)
    t = np.array([0, 120_000])
    diff = noisy.geometry(t).hand_vertices - clean.geometry(t).hand_vertices
    assert abs(diff.std() - 0.003) < 0.0003
    # fixed per sequence: the offset of each vertex has the same length at both times (no per-frame redraw)
    np.testing.assert_allclose(np.linalg.norm(diff[0], axis=-1), np.linalg.norm(diff[1], axis=-1), atol=1e-12)


def test_deterministic_and_no_flicker(motion, models) -> None:
    a = _scene(motion, models, seed=5)
    b = _scene(motion, models, seed=5)
    geo = a.geometry(np.array([40_000]))
    np.testing.assert_array_equal(a.render(geo, 0).rgb, b.render(b.geometry(np.array([40_000])), 0).rgb)
    # lights drift slowly: over 1 ms every light intensity changes by < 0.1 %
    bright = a.lights.brightness(np.array([40_000, 41_000]))
    assert np.all(np.abs(np.diff(np.log(bright), axis=0)) < 1e-3)
    # the static background never changes where nothing is drawn
    r1 = a.render(geo, 0)
    r2 = a.render(a.geometry(np.array([41_000])), 0)
    empty = np.isinf(r1.depth) & np.isinf(r2.depth)
    assert empty.sum() > 1000
    np.testing.assert_array_equal(r1.rgb[empty], r2.rgb[empty])
    c = _scene(motion, models, seed=6)
    assert not np.array_equal(a.background, c.background)


def test_distractors_move_and_are_background(motion, models) -> None:
    scene = _scene(motion, models, seed=0, distractors_max=2, distractor_probability=1.0)
    assert len(scene.distractors) >= 1
    geo = scene.geometry(np.array([0, 150_000]))
    assert np.abs(np.diff(geo.distractor_vertices, axis=0)).max() > 1e-3
    both = np.concatenate([geo.distractor_vertices[0, d] for d in range(geo.distractor_vertices.shape[1])])
    uv = scene.camera.project(both)
    assert scene.camera.in_image(uv).any()
    render = scene.render(geo, 0)
    hits = np.isfinite(render.depth) & (render.depth > 0.9)
    assert hits.sum() > 100 and np.all(render.label[hits] == 0)


def test_absent_hand_not_rendered(models) -> None:
    from ev2hands.synth.motion.motion import MotionSequence

    class OneHand(MotionSequence):
        def _evaluate(self, t):
            n = len(t)
            orient = np.zeros((n, 2, 3))
            transl = np.zeros((n, 2, 3))
            transl[:, 1] = [0.0, 0.0, 0.5]
            present = np.zeros((n, 2), bool)
            present[:, 1] = True
            return orient, np.zeros((n, 2, 6)), np.zeros((n, 2, 10)), transl, present

    mot = OneHand(action="x", subject_id=0, num_pca_comps=6, native_duration_s=0.01)
    scene = Scene(
        mot,
        models,
        PinholeCamera.davis346(),
        SceneConfig(distractors_max=0),
        np.random.default_rng(0),
        np.array([0.5, 0.4, 0.3]),
    )
    render = scene.render(scene.geometry(np.array([0])), 0)
    assert (render.label == 2).sum() > 100 and (render.label == 1).sum() == 0


def test_configurable_camera(motion, models) -> None:
    cam = PinholeCamera.davis240()
    scene = _scene(motion, models, camera=cam)
    render = scene.render(scene.geometry(np.array([0])), 0)
    assert render.rgb.shape == (180, 240, 3) and render.label.shape == (180, 240)


def test_shade_kernel_matches_numpy_reference() -> None:
    rng = np.random.default_rng(0)
    verts = np.array([[-0.1, -0.1, 0.5], [0.1, -0.1, 0.5], [0.0, 0.1, 0.45]])
    faces = np.array([[0, 1, 2]])
    cam = PinholeCamera.davis346()
    frags = rasterize(verts, faces, cam)
    normals = vertex_normals(verts, faces)
    albedo = rng.uniform(0.2, 0.8, size=(3, 3))
    rig = random_light_rig(rng)
    pos, inten = rig.at(0)
    bg = np.zeros((cam.height, cam.width, 3), np.float32)
    rgb, label = shade_fragments(
        frags.face_id,
        frags.bary,
        faces,
        verts,
        normals,
        albedo,
        np.array([2], np.uint8),
        pos,
        inten,
        rig.ambient,
        bg,
        specular=0.1,
    )
    covered = frags.face_id >= 0
    pts = np.einsum("mk,kc->mc", frags.bary[covered], verts)
    nrm = np.einsum("mk,kc->mc", frags.bary[covered], normals)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm[np.einsum("mc,mc->m", nrm, pts) > 0] *= -1
    alb = np.einsum("mk,kc->mc", frags.bary[covered], albedo)
    ref = np.clip(shade(pts, nrm, alb, pos, inten, rig.ambient, specular=0.1), 0, 1)
    np.testing.assert_allclose(rgb[covered], ref, atol=1e-5)
    assert np.all(label[covered] == 2) and np.all(label[~covered] == 0) and np.all(rgb[~covered] == 0)


@pytest.mark.parametrize("kind", PROCEDURAL_KINDS)
def test_procedural_backgrounds(kind: str) -> None:
    img = procedural_background(kind, 60, 80, np.random.default_rng(1))
    assert img.shape == (60, 80, 3) and img.dtype == np.float32
    assert 0.0 <= img.min() and img.max() <= 1.0 and img.std() > 0.005


def test_photo_backgrounds(tmp_path) -> None:
    from PIL import Image

    Image.fromarray(np.full((20, 30, 3), 128, np.uint8)).save(tmp_path / "a.png")
    (tmp_path / "notes.txt").write_text("x")
    assert [p.name for p in list_photos(tmp_path)] == ["a.png"]
    img = load_photo(tmp_path / "a.png", 26, 34)
    assert img.shape == (26, 34, 3)
    np.testing.assert_allclose(img, (128 / 255) ** 2.2, rtol=1e-5)
    bg, desc = make_background(26, 34, np.random.default_rng(0), photo_dir=tmp_path, photo_probability=1.0)
    assert desc == "photo:a.png" and bg.shape == (26, 34, 3)
    with pytest.raises(ValueError, match="no"):
        list_photos(tmp_path / "missing")
    (tmp_path / "bad.jpg").write_bytes(b"not an image")
    with pytest.raises(ValueError, match="could not be read"):
        load_photo(tmp_path / "bad.jpg", 4, 4)


def test_scene_config_rejects_unknown_keys() -> None:
    with pytest.raises(ValueError, match="unknown keys"):
        SceneConfig.from_dict({"forearm_radius": 0.03})
    with pytest.raises(ValueError, match="background_kinds"):
        SceneConfig.from_dict({"background_kinds": ["plaid"]})


def test_small_fast_objects_are_small_fast_background(motion, models) -> None:
    """``small_object_probability=1``: extra hand-sized distractors (spheres ≤ 3.5 cm, rods ≤ 1 cm thick)
    moving at most ``small_object_speed_mps``, labelled background. They are drawn after everything else,
    so the background and the ordinary distractors of a seed are the same with them as without."""
    common = {"distractors_max": 2, "distractor_probability": 1.0}
    base = _scene(motion, models, seed=3, **common)
    more = _scene(motion, models, seed=3, small_object_probability=1.0, **common)
    np.testing.assert_array_equal(base.background, more.background)
    assert len(more.distractors) > len(base.distractors) >= 1
    for a, b in zip(base.distractors, more.distractors):
        np.testing.assert_array_equal(a.radii, b.radii)
        np.testing.assert_array_equal(a.centre, b.centre)
    speeds, kinds, visible = [], set(), 0
    for seed in range(8):
        scene = _scene(motion, models, seed=seed, distractors_max=0, small_object_probability=1.0,
                       small_object_speed_mps=1.2)  # fmt: skip
        assert 1 <= len(scene.distractors) <= 6
        for d in scene.distractors:
            assert sorted(d.radii)[1] <= 0.035  # a sphere's radius or a rod's thickness
            kinds.add("sphere" if np.ptp(d.radii) == 0 else "rod")
            speeds.append(2 * np.pi * d.freq_hz[0] * np.linalg.norm(d.amplitude))
        t = np.linspace(0, 200_000, 41).round().astype(np.int64)
        geo = scene.geometry(t)
        centres = geo.distractor_vertices.mean(axis=2)  # (T, D, 3)
        step = np.linalg.norm(np.diff(centres, axis=0), axis=-1).max() / 5e-3
        assert step <= 1.2 * 1.001
        render = scene.render(geo, 0)
        for d in range(centres.shape[1]):
            alone = rasterize(geo.distractor_vertices[0, d], scene._sphere_faces, scene.camera)
            seen = alone.mask & np.isclose(render.depth, alone.depth, atol=1e-9)
            assert np.all(render.label[seen] == 0)
            visible += int(seen.sum())
    assert kinds == {"sphere", "rod"} and max(speeds) > 0.3 and visible > 100
    with pytest.raises(ValueError, match="small_object_probability"):
        SceneConfig.from_dict({"small_object_probability": 1.5})
