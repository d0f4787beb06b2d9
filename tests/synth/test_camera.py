"""PinholeCamera: intrinsics, presets, projection and the pixel-centre convention."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ev2hands.synth.render.camera import PinholeCamera


def test_davis346_preset_matches_ev2hands_camera() -> None:
    cam = PinholeCamera.davis346()
    assert (cam.width, cam.height) == (346, 260)
    assert cam.fx == pytest.approx(130.0 / math.tan(math.radians(15.0)))
    assert cam.fx == pytest.approx(485.17, abs=0.01)
    assert cam.fy == cam.fx
    assert (cam.cx, cam.cy) == (173.0, 130.0)
    assert cam.vfov_deg == pytest.approx(30.0)


def test_davis240_preset() -> None:
    cam = PinholeCamera.davis240()
    assert (cam.width, cam.height, cam.cx, cam.cy) == (240, 180, 120.0, 90.0)
    assert cam.fy == pytest.approx(90.0 / math.tan(math.radians(15.0)))


def test_project_equals_intrinsic_matrix() -> None:
    cam = PinholeCamera(320, 240, 400.0, 410.0, 161.5, 118.25)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.3, -0.3, 0.2], [0.3, 0.3, 2.0], size=(100, 3))
    homog = pts @ cam.K.T
    expected = homog[:, :2] / homog[:, 2:]
    uv, depth = cam.project(pts, return_depth=True)
    np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(depth, pts[:, 2])
    assert cam.K.shape == (3, 3)
    np.testing.assert_array_equal(cam.K[2], [0.0, 0.0, 1.0])


def test_pixel_rays_project_to_pixel_centres() -> None:
    cam = PinholeCamera.from_vfov(40, 30, 45.0)
    rays = cam.pixel_rays()
    uv = cam.project(rays.reshape(-1, 3) * 0.7).reshape(30, 40, 2)
    cols, rows = np.meshgrid(np.arange(40), np.arange(30))
    np.testing.assert_allclose(uv[..., 0], cols + 0.5, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], rows + 0.5, atol=1e-9)
    # the optical axis hits the image centre, which is a pixel corner for an even-sized sensor
    np.testing.assert_allclose(cam.project(np.array([[0.0, 0.0, 1.0]])), [[20.0, 15.0]])


def test_opencv_axes_and_points_behind_camera() -> None:
    cam = PinholeCamera.davis346()
    uv = cam.project(np.array([[0.1, 0.0, 1.0], [0.0, 0.1, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert uv[0, 0] > cam.cx  # x right
    assert uv[1, 1] > cam.cy  # y down
    assert np.isnan(uv[2:]).all()
    assert cam.in_image(uv).tolist() == [True, True, False, False]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": -2},
        {"width": 3.5},
        {"fx": 0.0},
        {"fy": -1.0},
        {"cx": float("nan")},
    ],
)
def test_invalid_intrinsics_raise(kwargs: dict) -> None:
    params = {"width": 10, "height": 10, "fx": 5.0, "fy": 5.0, "cx": 5.0, "cy": 5.0, **kwargs}
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        PinholeCamera(**params)


def test_invalid_inputs_raise() -> None:
    with pytest.raises(ValueError, match="vfov_deg"):
        PinholeCamera.from_vfov(10, 10, 180.0)
    with pytest.raises(ValueError, match="points"):
        PinholeCamera.davis346().project(np.zeros((4, 2)))


def test_camera_is_frozen() -> None:
    cam = PinholeCamera.davis346()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cam.fx = 1.0  # type: ignore[misc]
