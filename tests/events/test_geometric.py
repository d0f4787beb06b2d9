"""Camera rotation / mirror of raw events: exact against 3D projection, inverse, mirror twice, labels."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events.augment import EventAugmentation
from ev2hands.events.geometric import GeometricAugmentation, GeometricTransform, camera_rotation, warp_events
from ev2hands.events.stream import EventStream

WIDTH, HEIGHT = 346, 260
FOCAL = 130.0 / np.tan(np.deg2rad(15.0))
K = np.array([[FOCAL, 0.0, 173.0], [0.0, FOCAL, 130.0], [0.0, 0.0, 1.0]])


def _stream(n: int = 5000, seed: int = 0) -> EventStream:
    rng = np.random.default_rng(seed)
    return EventStream(
        x=rng.integers(0, WIDTH, n).astype(np.uint16),
        y=rng.integers(0, HEIGHT, n).astype(np.uint16),
        t=np.sort(rng.integers(0, 10_000, n)).astype(np.int64),
        p=rng.choice(np.array([-1, 1], np.int8), n),
        width=WIDTH,
        height=HEIGHT,
        label=rng.integers(0, 4, n).astype(np.uint8),
    )


def _rotation_angle_deg(matrix: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(matrix) - 1) / 2, -1, 1))))


def test_camera_rotation_axes() -> None:
    for angles in [(30, 0, 0), (0, 12, 0), (0, 0, -7), (170, 9, -4)]:
        rot = camera_rotation(*angles)
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(camera_rotation(30)[:, 2], [0, 0, 1], atol=1e-12)  # roll keeps the axis
    np.testing.assert_allclose(camera_rotation(0, 12)[0], [1, 0, 0], atol=1e-12)  # pitch about x
    np.testing.assert_allclose(camera_rotation(0, 0, 7)[1], [0, 1, 0], atol=1e-12)  # yaw about y


@pytest.mark.parametrize("mirror", [False, True])
def test_warp_equals_the_projection_of_the_rotated_rays(mirror: bool) -> None:
    """Each event is the ray through its pixel centre; the warped event is the pixel containing the
    projection of that ray's point after ``A``, computed here in 3D."""
    events = _stream()
    transform = GeometricTransform(camera_rotation(37.0, 6.0, -8.0), mirror)
    centres = np.stack([events.x + 0.5, events.y + 0.5, np.ones(len(events))], axis=1)
    rng = np.random.default_rng(1)
    points = (centres @ np.linalg.inv(K).T) * rng.uniform(0.2, 2.0, (len(events), 1))  # any depth
    image = (points @ transform.matrix.T) @ K.T
    u, v = image[:, 0] / image[:, 2], image[:, 1] / image[:, 2]
    inside = (u >= 0) & (u < WIDTH) & (v >= 0) & (v < HEIGHT)
    # Events within 1e-6 px of a pixel border could round either way; there are none in practice.
    clear = np.minimum(np.abs(u - np.round(u)), np.abs(v - np.round(v))) > 1e-6
    warped = warp_events(events, K, transform)
    assert len(warped) == int(inside.sum()) and 0 < len(warped) < len(events)
    keep = inside & clear
    kept_positions = np.cumsum(inside)[keep] - 1
    np.testing.assert_array_equal(warped.x[kept_positions], np.floor(u[keep]).astype(np.uint16))
    np.testing.assert_array_equal(warped.y[kept_positions], np.floor(v[keep]).astype(np.uint16))
    np.testing.assert_array_equal(warped.t, events.t[inside])
    np.testing.assert_array_equal(warped.p, events.p[inside])
    labels = events.label[inside]
    expected = np.where(labels == 1, 2, np.where(labels == 2, 1, labels)) if mirror else labels
    np.testing.assert_array_equal(warped.label, expected)
    assert warped.x.dtype == np.uint16 and np.all(np.diff(warped.t) >= 0)


def test_mirror_is_the_pixel_reflection_about_the_principal_point_and_twice_the_identity() -> None:
    events = _stream()
    mirror = GeometricTransform(np.eye(3), True)
    once = warp_events(events, K, mirror)
    assert len(once) == len(events)  # c_x = W / 2: the reflection maps the sensor onto itself
    np.testing.assert_array_equal(once.x, WIDTH - 1 - events.x.astype(np.int64))
    np.testing.assert_array_equal(once.y, events.y)
    np.testing.assert_array_equal(np.sort(np.unique(events.label[events.label > 0]))[:2], [1, 2])
    np.testing.assert_array_equal(once.label[events.label == 1], 2)
    np.testing.assert_array_equal(once.label[events.label == 2], 1)
    twice = warp_events(once, K, mirror)
    for name in ("x", "y", "t", "p", "label"):
        np.testing.assert_array_equal(getattr(twice, name), getattr(events, name))


@pytest.mark.parametrize("seed", range(6))
def test_warp_then_inverse_gives_the_events_back_within_the_rounding(seed: int) -> None:
    aug = GeometricAugmentation(rotate_deg=180.0, tilt_deg=10.0, mirror_prob=0.5)
    transform = aug.sample(np.random.default_rng(seed))
    events = _stream(seed=seed)
    forward = warp_events(events, K, transform)
    back = warp_events(forward, K, transform.inverse())
    # Compare the events that stayed on the sensor both ways (times are unique enough with the labels).
    idx = _match(events, forward, K, transform)
    back_idx = _match(forward, back, K, transform.inverse())
    original = idx[back_idx]
    dx = back.x.astype(np.int64) - events.x[original].astype(np.int64)
    dy = back.y.astype(np.int64) - events.y[original].astype(np.int64)
    assert np.abs(dx).max() <= 1 and np.abs(dy).max() <= 1  # two roundings of at most half a pixel each
    assert np.mean((dx == 0) & (dy == 0)) > 0.5
    np.testing.assert_array_equal(back.t, events.t[original])
    np.testing.assert_array_equal(back.label, events.label[original])  # a mirror's label swap undone
    assert len(back) > 0.5 * len(events)
    np.testing.assert_allclose(transform.inverse().matrix @ transform.matrix, np.eye(3), atol=1e-12)


def _match(
    before: EventStream, after: EventStream, K: np.ndarray, transform: GeometricTransform
) -> np.ndarray:
    """Index into ``before`` of each event of ``after = warp_events(before, ...)`` (the kept ones)."""
    H = transform.homography(K)
    uvw = np.stack([before.x + 0.5, before.y + 0.5, np.ones(len(before))], axis=1) @ H.T
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    kept = np.flatnonzero((uvw[:, 2] > 0) & (u >= 0) & (u < WIDTH) & (v >= 0) & (v < HEIGHT))
    assert len(kept) == len(after)
    return kept


def test_rotation_drops_the_events_leaving_the_sensor() -> None:
    events = _stream(20_000)
    quarter = warp_events(events, K, GeometricTransform(camera_rotation(90.0)))
    # A 346 x 260 sensor turned by 90° about its centre keeps the central 260 x 260 square's worth of rays
    # that land inside: about 260 * 260 / (346 * 260) of the uniform events.
    assert len(quarter) / len(events) == pytest.approx(260 / 346, abs=0.02)
    half = warp_events(events, K, GeometricTransform(camera_rotation(180.0)))
    assert len(half) == len(events)  # the point reflection about the centre maps the sensor onto itself
    np.testing.assert_array_equal(half.x, WIDTH - 1 - events.x.astype(np.int64))
    np.testing.assert_array_equal(half.y, HEIGHT - 1 - events.y.astype(np.int64))


def test_sampling_ranges_seeds_and_off_switch() -> None:
    aug = GeometricAugmentation(rotate_deg=30.0, tilt_deg=0.0, mirror_prob=0.25)
    draws = [aug.sample(np.random.default_rng(s)) for s in range(400)]
    angles = np.array([_rotation_angle_deg(d.rotation) for d in draws])
    assert angles.max() <= 30.0 + 1e-9 and angles.max() > 25.0
    assert all(np.allclose(d.rotation[:, 2], [0, 0, 1]) for d in draws)  # tilt 0: roll only
    assert 0.18 < np.mean([d.mirror for d in draws]) < 0.32
    tilt = GeometricAugmentation(tilt_deg=10.0)
    tilts = [tilt.sample(np.random.default_rng(s)) for s in range(200)]
    assert max(_rotation_angle_deg(d.rotation) for d in tilts) <= np.sqrt(2) * 10.0 + 1e-9
    assert not any(d.mirror for d in tilts)
    first, again = aug.sample(np.random.default_rng(7)), aug.sample(np.random.default_rng(7))
    np.testing.assert_array_equal(first.rotation, again.rotation)
    off = GeometricAugmentation()
    assert not off.enabled and off.sample(np.random.default_rng(0)).is_identity
    with pytest.raises(ValueError, match="mirror_prob"):
        GeometricAugmentation(mirror_prob=1.5)
    with pytest.raises(ValueError, match="rotate_deg"):
        GeometricAugmentation(rotate_deg=-1)
    with pytest.raises(ValueError, match="proper rotation"):
        GeometricTransform(np.diag([-1.0, 1.0, 1.0]))


def test_event_augmentation_carries_the_geometric_options_without_applying_them() -> None:
    aug = EventAugmentation(rotate_deg=180, tilt_deg=10, mirror_prob=0.5)
    assert aug.geometric == GeometricAugmentation(180.0, 10.0, 0.5)
    assert EventAugmentation(noise_fraction=0.1).geometric is None
    events = _stream(100)
    out = aug.apply(events, np.random.default_rng(0))  # the dataset warps (it moves the GT too)
    np.testing.assert_array_equal(out.x, events.x)
    with pytest.raises(ValueError, match="tilt_deg"):
        EventAugmentation(tilt_deg=90)
