"""1€ filter, constant-velocity Kalman, rotation smoothing: published behaviour and jitter/lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ev2hands.predict import ConstantVelocityKalman, OneEuroFilter
from ev2hands.predict.filters import PoseSmoother, SmoothingConfig, axis_angle_to_rot6d, rot6d_to_axis_angle


def test_first_sample_passes_through_float_and_array() -> None:
    f = OneEuroFilter()
    assert f(3.25, 0.0) == 3.25 and isinstance(f(3.25, 0.01), float)
    g = OneEuroFilter(min_cutoff=1.0, beta=0.0, d_cutoff=1.0)
    x = np.array([[1.0, -2.0], [5.0, 7.0]])
    out = g(x, 10.0)
    assert np.array_equal(out, x) and out is not x


def test_step_response_with_beta_zero_is_the_first_order_lowpass() -> None:
    """β = 0: a fixed low-pass at min_cutoff, x̂_n = 1 - (1-α)^n with α = 1/(1 + τ/T_e), τ = 1/(2π f_c)."""
    rate, fc = 120.0, 1.0
    f = OneEuroFilter(min_cutoff=fc, beta=0.0)
    f(0.0, 0.0)
    alpha = 1.0 / (1.0 + (1.0 / (2 * math.pi * fc)) / (1.0 / rate))
    out = np.array([f(1.0, (n + 1) / rate) for n in range(240)])
    expected = 1.0 - (1.0 - alpha) ** np.arange(1, 241)
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    # time constant: 63 % of the step after tau = 1/(2π) s ≈ 0.159 s
    assert 0.12 < (np.argmax(out >= 1 - 1 / math.e) + 1) / rate < 0.2


def test_beta_makes_the_step_response_faster() -> None:
    slow, fast = OneEuroFilter(1.0, 0.0), OneEuroFilter(1.0, 1.0)
    for f in (slow, fast):
        f(0.0, 0.0)
    t = np.arange(1, 61) / 120.0
    a = np.array([slow(1.0, s) for s in t])
    b = np.array([fast(1.0, s) for s in t])
    assert np.all(b[1:] > a[1:]) and b[30] > 0.95 > a[30]


def test_noisy_sine_beta_trades_jitter_for_lag() -> None:
    """A noisy sine at 120 Hz (the paper's demo signal): with β = 0 the lag is the low-pass time constant
    τ = 1/(2π·1 Hz) ≈ 0.16 s; raising β cuts the lag while the jitter stays far below the input's."""
    rng = np.random.default_rng(1)
    t = np.arange(1200) / 120.0
    clean = np.sin(2 * np.pi * 0.5 * t)
    noisy = clean + rng.normal(0, 0.1, t.shape)
    lags, jitter = {}, {}
    for beta in (0.0, 0.1, 1.0):
        f = OneEuroFilter(min_cutoff=1.0, beta=beta, d_cutoff=1.0)
        out = np.array([f(x, s) for x, s in zip(noisy, t)])
        err = [np.mean((out[120 + k :] - clean[120 : len(clean) - k]) ** 2) for k in range(40)]
        lags[beta] = int(np.argmin(err)) / 120.0
        jitter[beta] = np.std(np.diff(out)) / np.std(np.diff(noisy))
    assert abs(lags[0.0] - 1 / (2 * np.pi)) < 0.02
    assert lags[1.0] < lags[0.1] < lags[0.0] and lags[1.0] <= 0.03
    assert max(jitter.values()) < 0.3


def test_array_input_is_filtered_element_wise() -> None:
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(50, 3))
    vec = OneEuroFilter(1.0, 0.5, 1.0)
    scalars = [OneEuroFilter(1.0, 0.5, 1.0) for _ in range(3)]
    for i, x in enumerate(xs):
        out = vec(x, i * 0.01)
        np.testing.assert_allclose(out, [scalars[j](float(x[j]), i * 0.01) for j in range(3)], rtol=1e-12)


def test_bad_timestamps_and_parameters_raise() -> None:
    f = OneEuroFilter()
    f(1.0, 1.0)
    with pytest.raises(ValueError, match="increase strictly"):
        f(1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        f(np.zeros(3), 2.0)
    with pytest.raises(ValueError, match="min_cutoff"):
        OneEuroFilter(min_cutoff=0.0)
    with pytest.raises(ValueError, match="beta"):
        OneEuroFilter(beta=-1.0)


def test_reset_mask_restarts_only_those_elements() -> None:
    f = OneEuroFilter(1.0, 0.0)
    f(np.zeros(2), 0.0)
    f.reset(np.array([True, False]))
    out = f(np.ones(2), 0.01)
    assert out[0] == 1.0 and 0.0 < out[1] < 0.1


def test_kalman_tracks_a_ramp_without_lag_and_removes_noise() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(2000) / 1000.0
    clean = 0.5 * t  # 0.5 m/s
    noisy = clean + rng.normal(0, 0.003, t.shape)
    k = ConstantVelocityKalman()
    out = np.array([k(x, s) for x, s in zip(noisy, t)])
    err = out[500:] - clean[500:]
    assert abs(err.mean()) < 5e-4  # no steady-state lag on constant velocity
    assert err.std() < 0.5 * 0.003
    assert k(1.0, 5.0) != 1.0 and ConstantVelocityKalman()(2.0, 0.0) == 2.0


def test_rot6d_round_trip_near_pi() -> None:
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(100, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.concatenate([rng.uniform(0, np.pi, 50), np.pi - rng.uniform(0, 1e-4, 50)])
    aa = axis * angle[:, None]
    back = rot6d_to_axis_angle(axis_angle_to_rot6d(aa))
    from scipy.spatial.transform import Rotation

    diff = (Rotation.from_rotvec(aa).inv() * Rotation.from_rotvec(back)).magnitude()
    assert diff.max() < 1e-6


def test_smoothing_a_rotation_through_pi_stays_on_the_true_rotation() -> None:
    """Axis-angle jumps from +π to −π; filtering it raw would pass through identity; 6D does not."""
    from scipy.spatial.transform import Rotation

    t = np.arange(200) / 1000.0
    angles = np.pi - 0.2 + 0.4 * t / t[-1]  # through π about z
    rv = Rotation.from_euler("z", angles[:, None]).as_rotvec()  # flips sign at π
    assert np.abs(np.diff(rv[:, 2])).max() > 6
    sm = PoseSmoother(SmoothingConfig(min_cutoff_hz=5.0, beta_unit=0.5))
    out = np.array(
        [
            sm({"global_orient": np.stack([r, r])}, s, np.ones(2, bool))["global_orient"][1]
            for r, s in zip(rv, t)
        ]
    )
    err = (Rotation.from_rotvec(out).inv() * Rotation.from_euler("z", angles[:, None])).magnitude()
    assert err.max() < 0.1  # rad: lag only, never a detour through identity


def _hand_sequence(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(3000) / 1000.0  # 1 kHz
    base = rng.uniform(-0.05, 0.05, size=(2, 21, 3))
    clean = base[None] + 0.1 * np.sin(2 * np.pi * 1.0 * t)[:, None, None, None] * np.array([1.0, 0.5, 0.2])
    noisy = clean + rng.normal(0, 0.005, clean.shape)  # 5 mm jitter
    return t, clean, noisy


@pytest.mark.parametrize("method", ["one_euro", "kalman"])
def test_pose_smoother_reduces_jitter_with_bounded_lag(method: str) -> None:
    """Joints moving at up to 0.63 m/s with 5 mm noise at 1 kHz: the defaults cut the error at least in
    half and the jitter (step-to-step motion) by 5x, with at most 10 ms lag (stated in docs/tracking.md)."""
    t, clean, noisy = _hand_sequence()
    sm = PoseSmoother(SmoothingConfig(method=method))
    out = np.stack([sm({"joints": noisy[i]}, t[i], np.ones(2, bool))["joints"] for i in range(len(t))])
    rms = lambda a: float(np.sqrt(np.mean(a[500:] ** 2)))  # noqa: E731
    assert rms(out - clean) < 0.5 * rms(noisy - clean)
    assert np.std(np.diff(out, axis=0)) < 0.2 * np.std(np.diff(noisy, axis=0))
    lags = [np.mean((out[500 + k :] - clean[500 : len(t) - k]) ** 2) for k in range(40)]
    assert int(np.argmin(lags)) <= 10


def test_pose_smoother_restarts_an_absent_hand() -> None:
    sm = PoseSmoother()
    a = {"joints": np.zeros((2, 21, 3)), "transl": np.zeros((2, 3))}
    sm(a, 0.0, np.ones(2, bool))
    b = {"joints": np.ones((2, 21, 3)), "transl": np.ones((2, 3))}
    out = sm(b, 0.001, np.array([True, False]))
    assert np.all(out["joints"][1] == 1.0)  # inactive: passed through
    assert np.all(out["joints"][0] < 0.5)  # active: smoothed
    out = sm(b, 0.002, np.array([True, True]))
    assert np.all(out["joints"][1] == 1.0)  # restarted: its first sample passes through
    with pytest.raises(ValueError, match=r"smoothing\.method"):
        SmoothingConfig(method="median")


@pytest.mark.parametrize("method", ["one_euro", "kalman"])
def test_smooth_batch_equals_step_by_step(method: str) -> None:
    rng = np.random.default_rng(7)
    B = 40
    values = {
        "joints": rng.normal(size=(B, 2, 21, 3)),
        "global_orient": rng.normal(size=(B, 2, 3)),
        "hand_pose": rng.normal(size=(B, 2, 6)),
        "transl": rng.normal(size=(B, 2, 3)),
    }
    active = rng.random((B, 2)) < 0.8
    values["joints"][~active] = np.nan
    t = np.arange(B) * 1e-3
    a, b = PoseSmoother(SmoothingConfig(method=method)), PoseSmoother(SmoothingConfig(method=method))
    steps = [a({k: v[i] for k, v in values.items()}, t[i], active[i]) for i in range(B)]
    first = b.smooth_batch({k: v[:25] for k, v in values.items()}, t[:25], active[:25])
    second = b.smooth_batch({k: v[25:] for k, v in values.items()}, t[25:], active[25:])
    for key in values:
        got = np.concatenate([first[key], second[key]])
        np.testing.assert_allclose(got, np.stack([s[key] for s in steps]), rtol=1e-9, atol=1e-12, err_msg=key)
