"""The DVS sensor model around ESIM: each parameter on its own, with the figure it must produce."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.sensor.esim import EventSimulator, simulate_events


def _static(h: int, w: int, frames: int, step_us: int, level: float = -1.0) -> tuple[np.ndarray, np.ndarray]:
    return np.full((frames, h, w), level), np.arange(frames, dtype=np.int64) * step_us


def _per_pixel_min_interval(ev: np.ndarray, width: int) -> int:
    pix = ev["y"].astype(np.int64) * width + ev["x"]
    order = np.argsort(pix, kind="stable")
    same = pix[order][1:] == pix[order][:-1]
    return int(np.diff(ev["t"][order])[same].min())


def test_leak_rate_on_a_static_scene_within_a_few_percent() -> None:
    video, t = _static(100, 100, 201, 5000)  # 1 s
    ev = simulate_events(video, t, leak_hz=0.5, seed=3)
    assert np.all(ev["p"] == 1)
    assert len(ev) == pytest.approx(0.5 * 100 * 100 * 1.0, rel=0.04)  # 5000 ± 71 (1σ = 1.4 %)


def test_shot_noise_rate_and_polarity_balance() -> None:
    video, t = _static(100, 100, 201, 5000)
    ev = simulate_events(video, t, shot_noise_hz=2.0, seed=4)
    assert len(ev) == pytest.approx(2.0 * 1e4, rel=0.03)
    assert (ev["p"] > 0).mean() == pytest.approx(0.5, abs=0.015)


def test_hot_pixel_count_and_rates_as_configured() -> None:
    h, w = 60, 80
    sim = EventSimulator(h, w, hot_pixel_fraction=0.005, hot_pixel_rate_hz=50.0, seed=7)
    assert sim.hot_pixels.size == round(0.005 * h * w) == 24
    assert len(np.unique(sim.hot_pixels)) == 24
    assert np.all((sim.hot_rates >= 50.0 / 3) & (sim.hot_rates <= 150.0))
    assert np.median(sim.hot_rates) == pytest.approx(50.0, rel=0.5)
    video, t = _static(h, w, 401, 5000)  # 2 s
    sim.reset(video[0], 0)
    ev = sim.step_many(video[1:], t[1:])
    pix = ev["y"].astype(np.int64) * w + ev["x"]
    assert set(np.unique(pix)) <= set(sim.hot_pixels.tolist())  # nothing but hot pixels fires
    counts = np.bincount(pix, minlength=h * w)[sim.hot_pixels]
    assert counts.sum() == pytest.approx(sim.hot_rates.sum() * 2.0, rel=0.05)
    # each pixel's rate: Poisson, 3σ band
    expected = sim.hot_rates * 2.0
    assert np.all(np.abs(counts - expected) < 4 * np.sqrt(expected) + 2)


def test_refractory_applies_to_noise_too() -> None:
    """No two events of one pixel closer than the refractory period, signal and noise together."""
    h, w, refr = 20, 30, 1000
    t = np.arange(0, 200_001, 500, dtype=np.int64)
    x = np.arange(w)[None, None, :]
    video = (
        np.sin(2 * np.pi * (t[:, None, None] * 1e-6 * 40 + x / 10.0)) * 1.5 * np.ones((1, h, 1))
    )  # moving grating
    noise = {"shot_noise_hz": 300.0, "hot_pixel_fraction": 0.02, "hot_pixel_rate_hz": 2000.0, "seed": 1}
    loose = simulate_events(video, t, refractory_us=refr, threshold_pos=0.2, threshold_neg=0.2, **noise)
    assert _per_pixel_min_interval(loose, w) < refr  # noise bypasses the plain ESIM refractory filter
    tight = simulate_events(
        video, t, refractory_us=refr, threshold_pos=0.2, threshold_neg=0.2, refractory_noise=True, **noise
    )
    assert _per_pixel_min_interval(tight, w) >= refr
    assert 0.3 * len(loose) < len(tight) < len(loose)


def test_threshold_mismatch_sets_per_pixel_event_counts() -> None:
    h, w, c, sigma = 40, 50, 0.2, 0.03
    t = np.arange(0, 101, dtype=np.int64) * 1000
    video = np.linspace(0.0, 4.0, len(t))[:, None, None] * np.ones((1, h, w))  # +4 log units everywhere
    sim = EventSimulator(h, w, threshold_pos=c, threshold_neg=c, threshold_sigma=sigma, seed=2)
    assert sim.c_pos.std() == pytest.approx(sigma, rel=0.1)
    assert sim.c_pos.mean() == pytest.approx(c, abs=0.003)
    sim.reset(video[0], 0)
    ev = sim.step_many(video[1:], t[1:])
    counts = np.bincount(ev["y"].astype(np.int64) * w + ev["x"], minlength=h * w)
    np.testing.assert_array_equal(counts, np.floor(4.0 / sim.c_pos + 1e-9).astype(int))


def test_asymmetric_thresholds_on_an_up_down_ramp() -> None:
    t = np.arange(0, 201, dtype=np.int64) * 100
    ramp = np.concatenate([np.linspace(0, 3.0, 101), np.linspace(3.0, -0.1, 101)[1:]])
    video = ramp[:, None, None] * np.ones((1, 4, 5))
    ev = simulate_events(video, t, threshold_pos=0.3, threshold_neg=0.5)
    per_pixel_on = (ev["p"] > 0).sum() / 20
    per_pixel_off = (ev["p"] < 0).sum() / 20
    assert per_pixel_on == 10  # 3.0 / 0.3
    assert per_pixel_off == 6  # from the last ON level 3.0 down to -0.1 in steps of 0.5


def test_flicker_resolved_between_sparse_frames() -> None:
    """100 Hz flicker of depth 0.5 on a static scene sampled every 5 ms (half a period).

    The simulator subdivides the pairs, so every period gives the full log swing log(1.5/0.5) = 1.10,
    i.e. about 2 · 1.1 / 0.2 = 11 events per pixel.
    """
    h, w = 10, 10
    video, t = _static(h, w, 101, 5000)  # 0.5 s, 50 periods
    ev = simulate_events(
        video, t, threshold_pos=0.2, threshold_neg=0.2, flicker_hz=100.0, flicker_depth=0.5, flicker_phase=0.3
    )
    per_pixel_per_period = len(ev) / (h * w) / 50
    assert 9.0 <= per_pixel_per_period <= 12.0
    phase = 2 * np.pi * 100.0 * ev["t"] * 1e-6 + 0.3
    on = ev["p"] > 0
    assert np.mean(np.cos(phase[on]) > 0) > 0.95  # ON events on the rising half (d/dφ sin = cos > 0)
    assert np.hypot(np.cos(phase[on]).mean(), np.sin(phase[on]).mean()) > 0.6  # ON events phase-lock
    plain = simulate_events(video, t, threshold_pos=0.2, threshold_neg=0.2)
    assert len(plain) == 0


@pytest.mark.parametrize("intensity", [0.4, 0.01])
def test_intensity_dependent_bandwidth_delays_dim_pixels(intensity: float) -> None:
    """A step I → 2I through the low-pass: event k at t_k = −τ ln(1 − kC/Δ), τ = 1/(2π f_c clip(2I))."""
    fc, c, min_frac, eps = 1000.0, 0.1, 0.005, 1e-4
    t = np.arange(0, 600, dtype=np.int64) * 50  # 30 ms at 50 µs
    level = np.where(t > 0, np.log(2 * intensity + eps), np.log(intensity + eps))
    video = level[:, None, None] * np.ones((1, 1, 1))
    ev = simulate_events(
        video, t, threshold_pos=c, threshold_neg=c, cutoff_hz=fc, cutoff_min_fraction=min_frac
    )
    delta = np.log(2 * intensity + eps) - np.log(intensity + eps)
    tau_us = 1e6 / (2 * np.pi * fc * max(2 * intensity, min_frac))
    k = np.arange(1, int(delta / c) + 1)
    expected = -tau_us * np.log(1 - k * c / delta)
    assert len(ev) == len(k)
    np.testing.assert_allclose(ev["t"], expected, atol=60 + 0.03 * expected.max())
    assert np.all(ev["p"] == 1)


def test_bandwidth_off_is_the_plain_esim() -> None:
    rng = np.random.default_rng(0)
    video = np.cumsum(rng.normal(0, 0.1, (30, 8, 9)), axis=0)
    t = np.arange(30, dtype=np.int64) * 300
    np.testing.assert_array_equal(simulate_events(video, t), simulate_events(video, t, cutoff_hz=0.0))


def test_noise_label_and_signal_labels() -> None:
    h, w = 20, 20
    t = np.arange(0, 41, dtype=np.int64) * 1000
    video = np.linspace(0, 2.0, len(t))[:, None, None] * np.ones((1, h, w))
    labels = np.zeros((len(t), h, w), np.uint8)
    labels[:, :, 10:] = 2
    ev = simulate_events(video, t, labels=labels, shot_noise_hz=500.0, noise_label=3, seed=1)
    sig = simulate_events(video, t, labels=labels)
    assert np.count_nonzero(ev["label"] == 3) == len(ev) - len(sig) > 0
    np.testing.assert_array_equal(np.unique(sig["label"][sig["x"] >= 10]), [2])


def test_incremental_equals_batch_with_the_full_model() -> None:
    rng = np.random.default_rng(1)
    video = np.cumsum(rng.normal(0, 0.08, (40, 12, 14)), axis=0)
    t = np.cumsum(rng.integers(200, 3000, 40)).astype(np.int64)
    params = {
        "threshold_sigma": 0.03,
        "refractory_us": 400,
        "shot_noise_hz": 30.0,
        "leak_hz": 2.0,
        "cutoff_hz": 300.0,
        "flicker_hz": 100.0,
        "flicker_depth": 0.2,
        "hot_pixel_fraction": 0.02,
        "hot_pixel_rate_hz": 100.0,
        "refractory_noise": True,
        "seed": 5,
    }
    batch = simulate_events(video, t, **params)
    sim = EventSimulator(12, 14, **params)
    sim.reset(video[0], int(t[0]))
    parts = [sim.step_many(video[a:b], t[a:b]) for a, b in ((1, 7), (7, 8), (8, 40))]
    np.testing.assert_array_equal(np.concatenate(parts), batch)
    np.testing.assert_array_equal(simulate_events(video, t, **params), batch)  # deterministic


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"leak_hz": float("nan")}, "leak_hz"),
        ({"shot_noise_hz": -1.0}, "shot_noise_hz"),
        ({"threshold_pos": 0.0}, "threshold_pos"),
        ({"threshold_neg": -0.2}, "threshold_neg"),
        ({"refractory_us": 200_000}, "refractory_us"),
        ({"cutoff_hz": float("nan")}, "cutoff_hz"),
        ({"cutoff_min_fraction": 0.0}, "cutoff_min_fraction"),
        ({"flicker_depth": 1.0}, "flicker_depth"),
        ({"hot_pixel_fraction": 1.5}, "hot_pixel_fraction"),
        ({"hot_pixel_rate_hz": -3.0}, "hot_pixel_rate_hz"),
        ({"noise_label": 300}, "noise_label"),
    ],
)
def test_bad_parameters_name_the_parameter(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EventSimulator(4, 4, **kwargs)
