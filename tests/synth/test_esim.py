"""ESIM event simulator: analytic cases, numba kernel == numpy reference, noise, labels, incremental use."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.sensor.esim import (
    EVENT_DTYPE,
    LABELED_EVENT_DTYPE,
    MIN_THRESHOLD,
    EventSimulator,
    draw_thresholds,
    simulate_events,
    simulate_events_reference,
)


def _pixel_video(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(-1, 1, 1)


def _random_video(seed: int, frames: int = 25, height: int = 13, width: int = 19, dtype=np.float32):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    video = np.cumsum(rng.normal(0.0, 0.35, (frames, height, width)), axis=0).astype(dtype)
    video[:, :3] = video[:1, :3]  # some static pixels
    t_us = np.cumsum(rng.integers(1, 3000, frames)).astype(np.int64) + 100
    labels = rng.integers(0, 3, (frames, height, width)).astype(np.uint8)
    return video, t_us, labels


@pytest.mark.parametrize("k", [1, 2, 3, 5, 8])
@pytest.mark.parametrize("sign", [1, -1])
def test_ramp_by_k_thresholds_gives_k_linearly_spaced_events(k: int, sign: int) -> None:
    threshold = 0.25  # exactly representable: the k-th level equals the end value exactly
    events = simulate_events(
        _pixel_video([0.0, sign * k * threshold]),
        np.array([1000, 1000 + 800 * k]),
        threshold_pos=threshold,
        threshold_neg=threshold,
    )
    assert events.dtype == EVENT_DTYPE
    assert len(events) == k
    assert (events["p"] == sign).all()
    expected = 1000 + np.floor(800 * k * np.arange(1, k + 1) / k + 0.5).astype(np.int64)
    np.testing.assert_array_equal(events["t"], expected)
    assert (np.diff(events["t"]) == 800).all()


def test_ramp_over_many_frames_with_default_threshold() -> None:
    # L rises linearly by 3.5 C over 7 frames 1 ms apart: crossings at C, 2C, 3C -> t = 2000/7 ms multiples
    k_total, frames = 3.5, 8
    values = np.linspace(0.0, k_total * 0.4, frames)
    t_us = np.arange(frames, dtype=np.int64) * 1000
    events = simulate_events(_pixel_video(values.tolist()), t_us)
    assert len(events) == 3 and (events["p"] == 1).all()
    exact = np.arange(1, 4) * 0.4 / (k_total * 0.4) * (frames - 1) * 1000
    np.testing.assert_allclose(events["t"], exact, atol=1.0)
    assert (events["t"] > t_us[0]).all()  # the first frame only initialises


def test_multiple_crossings_per_pair_and_reversal() -> None:
    events = simulate_events(_pixel_video([0.0, 1.0, 0.0]), np.array([0, 1000, 2000]))
    # up: levels 0.4, 0.8 in (0, 1]; down from r = 0.8: levels 0.4, 0.0 in [0, 1)
    assert events["p"].tolist() == [1, 1, -1, -1]
    assert events["t"].tolist() == [400, 800, 1600, 2000]


def test_no_event_without_a_full_threshold_change_and_small_wiggles_accumulate() -> None:
    assert len(simulate_events(_pixel_video([0.0, 0.39, 0.0, 0.39]), np.arange(4) * 100)) == 0
    events = simulate_events(_pixel_video([0.0, 0.3, 0.2, 0.45]), np.arange(4) * 100)
    assert len(events) == 1 and events["p"][0] == 1 and events["t"][0] == 200 + round(100 * 0.2 / 0.25)


def test_asymmetric_thresholds() -> None:
    events = simulate_events(
        _pixel_video([0.0, 1.0, 0.0]), np.array([0, 1000, 2000]), threshold_pos=0.5, threshold_neg=0.3
    )
    assert events["p"].tolist() == [1, 1, -1, -1, -1]


def test_refractory_drops_events_but_moves_the_reference() -> None:
    # 5 crossings 200 µs apart; refractory 300 µs keeps 200, 600, 1000
    sim = EventSimulator(1, 1, threshold_pos=0.25, threshold_neg=0.25, refractory_us=300)
    sim.reset(np.zeros((1, 1)), 0)
    events = sim.step(np.full((1, 1), 1.25), 1000)
    assert events["t"].tolist() == [200, 600, 1000]
    assert sim.reference[0, 0] == 1.25
    # the next frame continues from the moved reference: one more level, no repeats of the dropped ones
    more = sim.step(np.full((1, 1), 1.5), 2000)
    assert more["t"].tolist() == [2000] and more["p"].tolist() == [1]
    without = simulate_events(_pixel_video([0.0, 1.25]), np.array([0, 1000]), threshold_pos=0.25)
    assert len(without) == 5


def test_polarity_convention_is_esim_sign_of_frame_difference() -> None:
    # The reference lags the previous frame by more than C (possible with an explicit reference, leak or
    # changed thresholds). esim_torch uses sign(L1 - r) and floor(|L1 - r| / C) and would emit one ON event
    # stamped outside the interval; ESIM (ours) looks for levels between L0 and L1 only and emits nothing.
    l0, l1, r, c = 1.0, 0.5, 0.0, 0.4
    esim_torch_count = int(np.floor(abs(l1 - r) / c))
    esim_torch_time = 0 + 1000 * (r + c - l0) / (l1 - l0)
    assert esim_torch_count == 1 and esim_torch_time > 1000
    sim = EventSimulator(1, 1)
    sim.reset(np.full((1, 1), l0), 0, reference=np.full((1, 1), r))
    assert len(sim.step(np.full((1, 1), l1), 1000)) == 0
    assert sim.reference[0, 0] == r
    # once the signal goes below r - C, OFF events come as usual
    events = sim.step(np.full((1, 1), -0.5), 2000)
    assert events["p"].tolist() == [-1]
    assert events["t"].tolist() == [1000 + round(1000 * (-0.4 - 0.5) / (-1.0))]


def test_conventions_agree_in_normal_operation() -> None:
    # from a proper reset both rules coincide; check against an independent esim_torch-style loop
    video, t_us, _ = _random_video(3, frames=30, height=4, width=5, dtype=np.float64)
    ours = simulate_events(video, t_us)
    reference = video[0].copy()
    counts = np.zeros(video.shape[1:], dtype=int)
    for k in range(1, len(video)):
        diff = video[k] - reference
        n = np.floor(np.abs(diff) / 0.4 + 1e-12).astype(int)
        counts += n
        reference = reference + np.sign(diff) * 0.4 * n
    got = np.zeros_like(counts)
    np.add.at(got, (ours["y"], ours["x"]), 1)
    np.testing.assert_array_equal(got, counts)


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"threshold_pos": 0.2, "threshold_neg": 0.3},
        {"refractory_us": 700},
        {"threshold_sigma": 0.08, "seed": 4},
        {"shot_noise_hz": 40.0, "leak_hz": 15.0, "seed": 9},
        {"threshold_sigma": 0.05, "refractory_us": 200, "shot_noise_hz": 20.0, "threshold_pos": 0.15},
    ],
)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_numba_kernel_equals_numpy_reference(params: dict, dtype) -> None:  # type: ignore[no-untyped-def]
    video, t_us, labels = _random_video(11, dtype=dtype)
    for with_labels in (False, True):
        lab = labels if with_labels else None
        fast = simulate_events(video, t_us, labels=lab, **params)
        slow = simulate_events_reference(video, t_us, labels=lab, **params)
        assert fast.dtype == slow.dtype == (LABELED_EVENT_DTYPE if with_labels else EVENT_DTYPE)
        assert len(fast) > 100
        assert fast.tobytes() == slow.tobytes()


def test_output_sorted_stable_and_after_first_frame() -> None:
    video, t_us, _ = _random_video(5)
    events = simulate_events(video, t_us, shot_noise_hz=100.0)
    t = events["t"]
    assert (np.diff(t) >= 0).all()
    assert t.min() > t_us[0] and t.max() <= t_us[-1]
    pix = events["y"].astype(np.int64) * video.shape[2] + events["x"]
    ties = np.diff(t) == 0
    assert (np.diff(pix)[ties] >= 0).all()  # ties ordered by pixel index
    assert events["x"].max() < video.shape[2] and events["y"].max() < video.shape[1]


def test_determinism_with_noise() -> None:
    video, t_us, labels = _random_video(6)
    params = {"threshold_sigma": 0.05, "shot_noise_hz": 50.0, "leak_hz": 10.0, "refractory_us": 100}
    a = simulate_events(video, t_us, labels=labels, seed=123, **params)
    b = simulate_events(video, t_us, labels=labels, seed=123, **params)
    c = simulate_events(video, t_us, labels=labels, seed=124, **params)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_noise_rates_and_polarities() -> None:
    frames, height, width = 21, 40, 50
    static = np.zeros((frames, height, width))
    t_us = np.arange(frames, dtype=np.int64) * 5000  # 0.1 s
    duration_s, npix = 0.1, height * width
    shot = simulate_events(static, t_us, shot_noise_hz=20.0, seed=1)
    expected = 20.0 * npix * duration_s
    assert abs(len(shot) - expected) < 5 * np.sqrt(expected)
    assert abs((shot["p"] == 1).mean() - 0.5) < 0.06
    leak = simulate_events(static, t_us, leak_hz=10.0, seed=1)
    assert abs(len(leak) - 10.0 * npix * duration_s) < 5 * np.sqrt(10.0 * npix * duration_s)
    assert (leak["p"] == 1).all()
    assert len(simulate_events(static, t_us)) == 0


def test_threshold_mismatch_statistics_and_effect() -> None:
    c_pos, c_neg = draw_thresholds(200, 300, 0.4, 0.3, 0.05, seed=2)
    assert c_pos.shape == (60000,)
    assert abs(c_pos.mean() - 0.4) < 0.002 and abs(c_pos.std() - 0.05) < 0.002
    assert abs(c_neg.mean() - 0.3) < 0.002
    assert np.corrcoef(c_pos, c_neg)[0, 1] < 0.05  # independent draws
    wide, _ = draw_thresholds(100, 100, 0.1, 0.1, 0.2, seed=2)
    assert wide.min() == MIN_THRESHOLD and (wide >= MIN_THRESHOLD).all()
    same, _ = draw_thresholds(200, 300, 0.4, 0.3, 0.05, seed=2)
    np.testing.assert_array_equal(same, c_pos)
    # a uniform jump of 2.0 gives floor(2 / C_pixel) events per pixel with the pixel's own threshold
    sim = EventSimulator(20, 30, threshold_sigma=0.05, seed=8)
    sim.reset(np.zeros((20, 30)), 0)
    events = sim.step(np.full((20, 30), 2.0), 10_000)
    counts = np.zeros(600, dtype=int)
    np.add.at(counts, events["y"].astype(int) * 30 + events["x"], 1)
    expected = np.zeros(600, dtype=int)
    for i in range(600):  # walk the levels exactly as the simulator adds them
        level, n = 0.0, 0
        while level + sim.c_pos[i] <= 2.0:
            level += sim.c_pos[i]
            n += 1
        expected[i] = n
    assert len(np.unique(expected)) > 1  # the mismatch really changes per-pixel counts
    np.testing.assert_array_equal(counts, expected)


def test_incremental_equals_batch() -> None:
    video, t_us, labels = _random_video(7, frames=40)
    params = {"threshold_sigma": 0.03, "refractory_us": 150, "shot_noise_hz": 30.0, "leak_hz": 5.0, "seed": 5}
    batch = simulate_events(video, t_us, labels=labels, **params)
    sim = EventSimulator(video.shape[1], video.shape[2], **params)
    sim.reset(video[0], int(t_us[0]), labels[0])
    one_by_one = np.concatenate([sim.step(video[k], int(t_us[k]), labels[k]) for k in range(1, len(video))])
    assert one_by_one.tobytes() == batch.tobytes()
    sim.reset(video[0], int(t_us[0]), labels[0])
    chunked = np.concatenate(
        [sim.step_many(video[a:b], t_us[a:b], labels[a:b]) for a, b in ((1, 4), (4, 5), (5, 33), (33, 40))]
    )
    assert chunked.tobytes() == batch.tobytes()
    assert sim.time_us == t_us[-1]


def _moving_edge(frames: int, width: int, speed_px_per_us: float, dt_us: int):  # type: ignore[no-untyped-def]
    """Bright region x < s(t) = 2 + speed t, area-sampled per pixel, on one row; label 1 where covered."""
    t_us = np.arange(frames, dtype=np.int64) * dt_us
    edge = 2.0 + speed_px_per_us * t_us
    coverage = np.clip(edge[:, None] - np.arange(width)[None, :], 0.0, 1.0)
    intensity = 0.02 + 0.98 * coverage
    labels = (coverage >= 0.5).astype(np.uint8)
    return np.log(intensity + 1e-4)[:, None, :], t_us, labels[:, None, :], edge


def test_labels_follow_the_nearer_frame_on_a_moving_edge() -> None:
    video, t_us, labels, _ = _moving_edge(frames=60, width=40, speed_px_per_us=0.0005, dt_us=1000)
    events = simulate_events(video, t_us, labels=labels, threshold_pos=0.2, threshold_neg=0.2)
    assert events.dtype == LABELED_EVENT_DTYPE and len(events) > 50
    frame = np.searchsorted(t_us, events["t"])  # t in (t_{k-1}, t_k]
    near_prev = 2 * (events["t"] - t_us[frame - 1]) <= t_us[frame] - t_us[frame - 1]
    nearest = np.where(near_prev, frame - 1, frame)
    np.testing.assert_array_equal(events["label"], labels[nearest, 0, events["x"]])
    assert set(np.unique(events["label"]).tolist()) == {0, 1}


def test_labelled_events_lie_in_the_mask_at_their_time() -> None:
    # dense sub-frames (0.05 px per frame): the label at the event time is the true mask value there
    speed, dt_us = 0.00005, 1000
    video, t_us, labels, _ = _moving_edge(frames=400, width=25, speed_px_per_us=speed, dt_us=dt_us)
    events = simulate_events(video, t_us, labels=labels, threshold_pos=0.2, threshold_neg=0.2)
    edge_at_event = 2.0 + speed * events["t"]
    true_label = (edge_at_event - events["x"] >= 0.5).astype(np.uint8)
    margin = np.abs(edge_at_event - events["x"] - 0.5) > speed * dt_us  # away from the label switch
    assert margin.sum() > 0.8 * len(events) > 40
    np.testing.assert_array_equal(events["label"][margin], true_label[margin])
    # labelled events of the bright region all lie inside its rendered mask of the nearest frame
    nearest = np.clip(np.rint(events["t"] / dt_us).astype(int), 0, len(t_us) - 1)
    inside = labels[nearest, 0, events["x"]]
    assert (inside[events["label"] == 1] == 1).all()


def test_single_frame_and_empty_steps() -> None:
    assert len(simulate_events(np.zeros((1, 3, 3)), np.array([5]))) == 0
    sim = EventSimulator(3, 3)
    sim.reset(np.zeros((3, 3)), 0)
    assert len(sim.step_many(np.zeros((0, 3, 3)), np.zeros(0, np.int64))) == 0


def test_invalid_inputs_raise() -> None:
    video = np.zeros((3, 4, 5))
    t_us = np.array([0, 10, 20])
    with pytest.raises(ValueError, match="log_intensity"):
        simulate_events(np.zeros((4, 5)), t_us)
    with pytest.raises(ValueError, match="t_us"):
        simulate_events(video, np.array([0, 10]))
    with pytest.raises(ValueError, match="t_us"):
        simulate_events(video, np.array([0, 10, 10]))
    with pytest.raises(ValueError, match="t_us"):
        simulate_events(video, np.array([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="NaN"):
        simulate_events(np.full((3, 4, 5), np.nan), t_us)
    with pytest.raises(ValueError, match="labels"):
        simulate_events(video, t_us, labels=np.zeros((3, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="threshold_pos"):
        simulate_events(video, t_us, threshold_pos=0.0)
    with pytest.raises(ValueError, match="refractory_us"):
        simulate_events(video, t_us, refractory_us=-1)
    with pytest.raises(ValueError, match="shot_noise_hz"):
        simulate_events(video, t_us, shot_noise_hz=-1.0)
    sim = EventSimulator(4, 5)
    with pytest.raises(ValueError, match="reset"):
        sim.step(np.zeros((4, 5)), 10)
    sim.reset(np.zeros((4, 5)), 10, labels=np.zeros((4, 5), np.uint8))
    with pytest.raises(ValueError, match="labels"):
        sim.step(np.zeros((4, 5)), 20)
    with pytest.raises(ValueError, match="t_us"):
        sim.step(np.zeros((4, 5)), 5, labels=np.zeros((4, 5), np.uint8))


def test_output_growth_inside_a_step_keeps_results_exact() -> None:
    # ~20 events per pixel in one frame pair: far more than the simulator's first output estimate, so the
    # kernel's scratch and output buffers grow mid-step; noise and labels must stay merged correctly
    rng = np.random.default_rng(12)
    video = np.cumsum(rng.normal(0.0, 1.0, (4, 60, 70)), axis=0)
    video[1] += 2.0
    t_us = np.array([0, 500, 1000, 5000])
    labels = rng.integers(0, 3, video.shape).astype(np.uint8)
    params = {"threshold_pos": 0.1, "threshold_neg": 0.1, "shot_noise_hz": 2000.0, "seed": 2}
    fast = simulate_events(video, t_us, labels=labels, **params)
    assert len(fast) > 3 * 60 * 70 * 10
    assert fast.tobytes() == simulate_events_reference(video, t_us, labels=labels, **params).tobytes()
