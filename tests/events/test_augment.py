"""Each augmentation changes the data exactly as specified, never in place, and is seeded."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events.augment import (
    NOISE_LABEL,
    EventAugmentation,
    add_noise_events,
    drop_events,
    flip_polarity,
    jitter_positions,
    jitter_times,
    jitter_window_us,
    swap_polarities,
)
from ev2hands.events.stream import EventStream

W, H = 346, 260


def window(n: int = 20_000, seed: int = 0) -> EventStream:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(1_000_000, 1_002_000, n))
    return EventStream.from_arrays(
        rng.integers(0, W, n),
        rng.integers(0, H, n),
        t,
        rng.choice([-1, 1], n),
        W,
        H,
        label=rng.integers(0, 3, n),
    )


def snapshot(s: EventStream) -> list[np.ndarray]:
    return [a.copy() for a in (s.x, s.y, s.t, s.p, s.label)]


def assert_unchanged(s: EventStream, snap: list[np.ndarray]) -> None:
    for a, b in zip((s.x, s.y, s.t, s.p, s.label), snap):
        np.testing.assert_array_equal(a, b)


def test_noise_events_inside_window_with_label_3():
    s = window()
    snap = snapshot(s)
    tw = (1_000_500, 1_001_500)
    out = add_noise_events(s, np.random.default_rng(1), 5000, tw)
    assert_unchanged(s, snap)
    assert len(out) == len(s) + 5000
    assert np.all(np.diff(out.t) >= 0)
    noise = out.label == NOISE_LABEL
    assert noise.sum() == 5000
    assert np.all((out.t[noise] >= tw[0]) & (out.t[noise] < tw[1]))
    assert out.x[noise].max() >= W - 5 and out.y[noise].max() >= H - 5  # whole sensor
    assert 0.45 < np.mean(out.p[noise] > 0) < 0.55
    # the real events are all still there
    np.testing.assert_array_equal(np.sort(out.t[~noise]), s.t)


def test_noise_fraction_rate_and_default_window():
    s = window()
    counts = [
        int(np.sum(EventAugmentation(noise_fraction=0.1).apply(s, np.random.default_rng(i)).label == 3))
        for i in range(20)
    ]
    assert abs(np.mean(counts) - 2000) < 3 * np.sqrt(2000 / 20)  # Poisson mean 0.1 * N
    out = EventAugmentation(noise_fraction=0.1).apply(s, np.random.default_rng(0))
    noise = out.label == 3
    assert out.t[noise].min() >= s.t.min() and out.t[noise].max() <= s.t.max()
    rate = EventAugmentation(noise_rate_hz_per_pixel=10.0)
    out = rate.apply(s, np.random.default_rng(0), t_window=(1_000_000, 1_002_000))
    expected = 10.0 * W * H * 0.002  # ≈ 1799
    assert abs(int(np.sum(out.label == 3)) - expected) < 4 * np.sqrt(expected)
    with pytest.raises(ValueError, match="t_window"):
        EventAugmentation(noise_fraction=0.5, noise_rate_hz_per_pixel=1.0).apply(
            EventStream.empty(W, H, with_label=True), np.random.default_rng(0)
        )


def test_position_jitter_bounds_and_clipping():
    s = window()
    snap = snapshot(s)
    out = jitter_positions(s, np.random.default_rng(2), 3)
    assert_unchanged(s, snap)
    dx = out.x.astype(int) - s.x
    dy = out.y.astype(int) - s.y
    assert np.abs(dx).max() == 3 and np.abs(dy).max() == 3
    assert np.mean(dx != 0) > 0.8  # most events moved (6/7 expected)
    assert out.x.max() <= W - 1 and out.y.max() <= H - 1 and out.x.min() >= 0
    np.testing.assert_array_equal(out.t, s.t)
    np.testing.assert_array_equal(out.label, s.label)


def test_time_jitter_bounds_clipping_and_order():
    s = window()
    snap = snapshot(s)
    tw = (int(s.t.min()), int(s.t.max()) + 1)
    out = jitter_times(s, np.random.default_rng(3), 200, tw)
    assert_unchanged(s, snap)
    assert np.all(np.diff(out.t) >= 0)
    assert out.t.min() >= tw[0] and out.t.max() <= tw[1] - 1
    # follow the events by their identity (x, y, p, label are a near-unique key here) via a stable order
    key = lambda e: np.lexsort((e.label, e.p, e.y, e.x))  # noqa: E731
    a, b = s[key(s)], out[key(out)]
    same_key = (a.x == b.x) & (a.y == b.y)
    assert same_key.mean() > 0.99
    dt = b.t[same_key].astype(int) - a.t[same_key]
    assert np.abs(dt).max() <= 200 and np.mean(dt != 0) > 0.9


def test_polarity_swaps_count():
    s = window()
    snap = snapshot(s)
    out = swap_polarities(s, np.random.default_rng(4), 0.25)
    assert_unchanged(s, snap)
    swapped = out.p != s.p
    assert np.all(out.p[swapped] == -s.p[swapped])
    assert abs(swapped.sum() - 0.25 * len(s)) < 4 * np.sqrt(len(s) * 0.25 * 0.75)
    expected = int(np.sum(np.random.default_rng(4).random(len(s)) < 0.25))  # exactly the drawn count
    assert swapped.sum() == expected
    flipped = flip_polarity(s, np.random.default_rng(0), 1.0)
    np.testing.assert_array_equal(flipped.p, -s.p)
    np.testing.assert_array_equal(flip_polarity(s, np.random.default_rng(0), 0.0).p, s.p)


def test_dropout_count():
    s = window()
    snap = snapshot(s)
    out = drop_events(s, np.random.default_rng(5), 0.3)
    assert_unchanged(s, snap)
    keep = np.random.default_rng(5).random(len(s)) >= 0.3
    assert len(out) == keep.sum()
    assert abs(len(out) - 0.7 * len(s)) < 4 * np.sqrt(len(s) * 0.21)
    np.testing.assert_array_equal(out.t, s.t[keep])
    np.testing.assert_array_equal(out.label, s.label[keep])
    assert len(drop_events(s, np.random.default_rng(5), 1.0)) == 0


def test_window_length_jitter():
    rng = np.random.default_rng(6)
    values = np.array([jitter_window_us(2000, rng, (0.5, 2.0)) for _ in range(2000)])
    assert values.min() >= 1000 and values.max() <= 4000
    assert len(np.unique(values)) > 100
    assert abs(np.median(values) - 2000) < 100  # log-uniform: median at the geometric mean
    aug = EventAugmentation(window_scale_range=(0.8, 1.25))
    assert aug.window_us(2000, np.random.default_rng(0)) == jitter_window_us(
        2000, np.random.default_rng(0), (0.8, 1.25)
    )
    assert EventAugmentation().window_us(2000, rng) == 2000
    with pytest.raises(ValueError, match="scale_range"):
        jitter_window_us(2000, rng, (0.0, 1.0))


def test_composed_apply_is_deterministic_and_changes_data():
    s = window(5000)
    snap = snapshot(s)
    aug = EventAugmentation(
        noise_fraction=0.05,
        position_jitter_px=1,
        time_jitter_us=50,
        polarity_swap_prob=0.1,
        dropout_prob=0.1,
    )
    a = aug.apply(s, np.random.default_rng(9))
    b = aug.apply(s, np.random.default_rng(9))
    c = aug.apply(s, np.random.default_rng(10))
    assert_unchanged(s, snap)
    for fa, fb in zip(snapshot(a), snapshot(b)):
        np.testing.assert_array_equal(fa, fb)
    assert len(a) != len(s) or not np.array_equal(a.x, s.x)
    assert not (len(a) == len(c) and np.array_equal(a.t, c.t))
    assert np.all(np.diff(a.t) >= 0)
    # identity when everything is off (a copy, not the same arrays)
    same = EventAugmentation().apply(s, np.random.default_rng(0))
    np.testing.assert_array_equal(same.t, s.t)
    assert not np.shares_memory(same.t, s.t)


def test_unlabelled_stream_stays_unlabelled_and_bad_config():
    s = window(1000)
    unl = EventStream(s.x, s.y, s.t, s.p, W, H)
    out = EventAugmentation(noise_fraction=0.5).apply(unl, np.random.default_rng(0))
    assert out.label is None and len(out) > len(unl)
    with pytest.raises(ValueError, match="dropout_prob"):
        EventAugmentation(dropout_prob=1.5)
    with pytest.raises(ValueError, match="position_jitter_px"):
        EventAugmentation(position_jitter_px=-1)
