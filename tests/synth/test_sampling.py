"""Adaptive temporal sampling: the displacement/brightness bounds hold, fast motion gets more sub-frames."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.render.sampling import adaptive_sample_times


def _rotating_points(speed_px_per_s: float, radius: float = 40.0, count: int = 16):
    """Points on a circle rotating so that their speed is ``speed_px_per_s`` (non-linear motion)."""
    omega = speed_px_per_s / radius
    base = np.linspace(0, 2 * np.pi, count, endpoint=False)

    def track(t_us: np.ndarray) -> np.ndarray:
        ang = base[None, :] + omega * (t_us[:, None] * 1e-6)
        return np.stack([100 + radius * np.cos(ang), 80 + radius * np.sin(ang)], axis=-1)

    return track


def _max_step_px(track, t_us: np.ndarray) -> float:
    pts = track(t_us)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=-1).max())


@pytest.mark.parametrize("speed", [50.0, 800.0, 5000.0])
def test_displacement_bound_holds_on_a_dense_check(speed: float) -> None:
    track = _rotating_points(speed)
    res = adaptive_sample_times(track, 0, 50_000, max_px=0.5, min_step_us=5, max_step_us=5000)
    assert res.t_us[0] == 0 and res.t_us[-1] == 50_000
    assert np.all(np.diff(res.t_us) > 0)
    assert res.num_unresolved == 0
    # re-evaluate independently of the result's own bookkeeping
    assert _max_step_px(track, res.t_us) <= 0.5 + 1e-9
    assert np.all(np.diff(res.t_us) <= 5000)


def test_fast_motion_gets_more_subframes() -> None:
    counts = [
        adaptive_sample_times(_rotating_points(v), 0, 40_000, max_px=0.5).t_us.size
        for v in (100.0, 1000.0, 4000.0)
    ]
    assert counts[0] < counts[1] < counts[2]
    # roughly proportional to speed once the motion dominates the max step
    assert counts[2] > 3 * counts[1] * 0.8


def test_static_scene_uses_max_step() -> None:
    res = adaptive_sample_times(lambda t: np.zeros((t.size, 3, 2)), 0, 20_000, max_step_us=4000)
    assert np.array_equal(res.t_us, np.arange(0, 20_001, 4000))


def test_min_step_limit_reports_unresolved_intervals() -> None:
    track = _rotating_points(2e6)  # 2 px per µs: impossible at min_step 10 µs
    res = adaptive_sample_times(track, 0, 1000, max_px=0.5, min_step_us=10, max_step_us=1000)
    assert np.diff(res.t_us).min() >= 10
    assert res.num_unresolved > 0


def test_brightness_bound() -> None:
    def brightness(t: np.ndarray) -> np.ndarray:
        return np.exp(np.sin(2 * np.pi * 5.0 * t[:, None] * 1e-6))  # log-brightness swings by ±1

    res = adaptive_sample_times(
        lambda t: np.zeros((t.size, 1, 2)), 0, 200_000, brightness=brightness, max_log_brightness_step=0.05
    )
    dlog = np.abs(np.diff(np.log(brightness(res.t_us))[:, 0]))
    assert dlog.max() <= 0.05 + 1e-12
    without = adaptive_sample_times(lambda t: np.zeros((t.size, 1, 2)), 0, 200_000)
    assert res.t_us.size > without.t_us.size


def test_nan_points_are_ignored() -> None:
    def track(t: np.ndarray) -> np.ndarray:
        pts = np.zeros((t.size, 2, 2))
        pts[:, 1] = np.nan
        return pts

    res = adaptive_sample_times(track, 0, 10_000, max_step_us=5000)
    assert res.t_us.tolist() == [0, 5000, 10_000]


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="t_end_us"):
        adaptive_sample_times(lambda t: np.zeros((t.size, 1, 2)), 10, 10)
    with pytest.raises(ValueError, match="min_step_us"):
        adaptive_sample_times(lambda t: np.zeros((t.size, 1, 2)), 0, 10, min_step_us=0)
    with pytest.raises(ValueError, match=r"\(N,P,2\)"):
        adaptive_sample_times(lambda t: np.zeros((t.size, 3)), 0, 10)
