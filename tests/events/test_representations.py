"""Event cloud (EC), raw points and LNES against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events import event_cloud, lnes, raw_points
from ev2hands.events.representations import NO_CLASS, event_clouds
from ev2hands.events.windows import count_window_bounds

W, H = 346, 260


def random_events(n: int = 3000, seed: int = 0, spread: int = 40):
    """Events clustered on a few pixels (many pixels get several events), times unsorted within µs ties."""
    rng = np.random.default_rng(seed)
    x = np.clip(rng.normal(170, spread, n), 0, W - 1).astype(np.uint16)
    y = np.clip(rng.normal(130, spread, n), 0, H - 1).astype(np.uint16)
    t = np.sort(rng.integers(5_000_000, 5_002_000, n)).astype(np.int64)
    p = rng.choice(np.array([-1, 1], np.int8), n)
    return x, y, t, p


def reference_cloud(x, y, t, p, counts="raw"):
    """Per-pixel aggregates in raster order with plain numpy (np.unique)."""
    pid = y.astype(np.int64) * W + x.astype(np.int64)
    uniq, inv, cnt = np.unique(pid, return_inverse=True, return_counts=True)
    tmean = np.bincount(inv, weights=(t - t[0]).astype(np.float64)) / cnt
    pos = np.bincount(inv, weights=(p > 0).astype(np.float64))
    neg = cnt - pos
    if counts == "normalized":
        pos, neg = pos / cnt, neg / cnt
    lo, hi = tmean.min(), tmean.max()
    tn = 2 * (tmean - lo) / (hi - lo) - 1 if hi > lo else np.zeros_like(tmean)
    return np.stack([2 * (uniq % W) / W - 1, 2 * (uniq // W) / H - 1, tn, pos, neg], 1).astype(np.float32)


@pytest.mark.parametrize("counts", ["raw", "normalized"])
def test_event_cloud_unsampled_equals_reference(counts):
    x, y, t, p = random_events()
    cloud = event_cloud(x, y, t, p, W, H, num_points=None, counts=counts)
    ref = reference_cloud(x, y, t, p, counts)
    assert cloud.dtype == np.float32 and cloud.shape == ref.shape
    assert len(cloud) < len(t)  # pixels were merged
    np.testing.assert_allclose(cloud, ref, atol=1e-6)
    assert cloud[:, 2].min() == -1 and cloud[:, 2].max() == 1
    if counts == "raw":
        assert cloud[:, 3:].sum() == len(t)  # every event counted once
    else:
        np.testing.assert_allclose(cloud[:, 3] + cloud[:, 4], 1.0, atol=1e-6)


def test_event_cloud_resampling_is_seeded_with_replacement():
    x, y, t, p = random_events(800, spread=10)
    full = event_cloud(x, y, t, p, W, H, num_points=None)
    k = len(full)
    assert k < 2048  # fewer active pixels than M → resampling with replacement
    cloud = event_cloud(x, y, t, p, W, H, num_points=2048, seed=7)
    u = np.random.default_rng(7).random(2048)
    np.testing.assert_array_equal(cloud, full[np.floor(u * k).astype(np.int64)])
    np.testing.assert_array_equal(cloud, event_cloud(x, y, t, p, W, H, seed=7))
    assert not np.array_equal(cloud, event_cloud(x, y, t, p, W, H, seed=8))
    # a Generator is used as is (its state advances)
    rng = np.random.default_rng(7)
    np.testing.assert_array_equal(event_cloud(x, y, t, p, W, H, seed=rng), cloud)
    assert not np.array_equal(event_cloud(x, y, t, p, W, H, seed=rng), cloud)


def test_event_cloud_more_pixels_than_points_subsamples():
    x, y, t, p = random_events(5000, spread=200)
    k = len(event_cloud(x, y, t, p, W, H, num_points=None))
    assert k > 512
    cloud = event_cloud(x, y, t, p, W, H, num_points=512)
    assert cloud.shape == (512, 5)


def test_time_normalisation_window_and_degenerate():
    x, y, t, p = random_events(500)
    tw = (int(t[0]) - 1000, int(t[0]) + 3000)
    cloud = event_cloud(x, y, t, p, W, H, num_points=None, t_window=tw)
    ref = reference_cloud(x, y, t, p)
    pid = y.astype(np.int64) * W + x
    _, inv = np.unique(pid, return_inverse=True)
    tmean_abs = np.bincount(inv, weights=(t - tw[0]).astype(np.float64)) / np.bincount(inv)
    np.testing.assert_allclose(cloud[:, 2], 2 * tmean_abs / (tw[1] - tw[0]) - 1, atol=1e-6)
    np.testing.assert_allclose(cloud[:, [0, 1, 3, 4]], ref[:, [0, 1, 3, 4]])
    same_t = np.full_like(t, 42)
    assert np.all(event_cloud(x, y, same_t, p, W, H, num_points=None)[:, 2] == 0)


def test_labels_aligned_with_points_where_the_official_order_bug_fails():
    # left half of the sensor = class 1, right half = class 2; events interleave in time, so the time order of
    # raw events and the raster order of pixels differ (the official release pairs them anyway)
    rng = np.random.default_rng(3)
    n = 2048
    x = rng.integers(0, W, n).astype(np.uint16)
    y = rng.integers(0, H, n).astype(np.uint16)
    t = np.arange(n, dtype=np.int64)
    p = np.ones(n, np.int8)
    labels = np.where(x < W // 2, 1, 2).astype(np.uint8)
    cloud, point_labels = event_cloud(x, y, t, p, W, H, num_points=4096, labels=labels)
    assert point_labels.shape == (4096,) and point_labels.dtype == np.uint8
    expected = np.where(np.rint((cloud[:, 0] + 1) * W / 2) < W // 2, 1, 2)
    np.testing.assert_array_equal(point_labels, expected)
    # the official bug: labels taken per raw event in time order, points in raster order → ~50% agreement
    full, full_labels = event_cloud(x, y, t, p, W, H, num_points=None, labels=labels)
    buggy = labels[: len(full)]
    assert np.mean(buggy == full_labels) < 0.7
    assert np.all(full_labels == np.where(np.rint((full[:, 0] + 1) * W / 2) < W // 2, 1, 2))


def test_mixed_pixel_labels():
    # pixel A: labels 1,1,1 → 1; pixel B: 1,2 → 3 (unanimous) / 3 (majority tie);
    # pixel C: 2,2,0 → 3 (unanimous) / 2 (majority); pixel D: 0 → 0
    x = np.array([5, 5, 5, 9, 9, 20, 20, 20, 30], np.uint16)
    y = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1], np.uint16)
    t = np.arange(9, dtype=np.int64)
    p = np.ones(9, np.int8)
    lab = np.array([1, 1, 1, 1, 2, 2, 2, 0, 0], np.uint8)
    _, unanimous = event_cloud(x, y, t, p, W, H, num_points=None, labels=lab)
    _, majority = event_cloud(x, y, t, p, W, H, num_points=None, labels=lab, label_rule="majority")
    np.testing.assert_array_equal(unanimous, [1, NO_CLASS, NO_CLASS, 0])
    np.testing.assert_array_equal(majority, [1, NO_CLASS, 2, 0])
    with pytest.raises(ValueError, match=r"labels in 0\.\.3"):
        event_cloud(x, y, t, p, W, H, labels=lab + 4, label_rule="majority")


def test_batched_clouds_equal_single_windows():
    x, y, t, p = random_events(12_000, spread=60)
    lab = np.random.default_rng(1).integers(0, 3, len(t)).astype(np.uint8)
    starts, ends, _ = count_window_bounds(t, 2048, 1000)
    starts = np.append(starts, 5)
    ends = np.append(ends, 5)  # an empty window at the end
    res = event_clouds(x, y, t, p, starts, ends, W, H, num_points=1024, seed=11, labels=lab)
    u = np.random.default_rng(11).random((len(starts), 1024))
    for b in range(len(starts) - 1):
        s, e = starts[b], ends[b]
        full, full_lab = event_cloud(x[s:e], y[s:e], t[s:e], p[s:e], W, H, None, labels=lab[s:e])
        assert res.num_active[b] == len(full)
        idx = np.floor(u[b] * len(full)).astype(np.int64)
        np.testing.assert_array_equal(res.points[b], full[idx])
        np.testing.assert_array_equal(res.labels[b], full_lab[idx])
    assert res.num_active[-1] == 0
    assert np.all(res.points[-1] == 0) and np.all(res.labels[-1] == NO_CLASS)
    ragged = event_clouds(x, y, t, p, starts, ends, W, H, num_points=None)
    np.testing.assert_array_equal(np.diff(ragged.offsets), res.num_active)
    s, e = starts[2], ends[2]
    np.testing.assert_array_equal(
        ragged.points[ragged.offsets[2] : ragged.offsets[3]],
        event_cloud(x[s:e], y[s:e], t[s:e], p[s:e], W, H, None),
    )


def test_event_cloud_bad_input():
    x, y, t, p = random_events(100)
    with pytest.raises(ValueError, match="no events"):
        event_cloud(x[:0], y[:0], t[:0], p[:0], W, H)
    with pytest.raises(ValueError, match="'x' must lie in"):
        event_cloud(x + W, y, t, p, W, H)
    with pytest.raises(ValueError, match="counts"):
        event_cloud(x, y, t, p, W, H, counts="mean")
    with pytest.raises(ValueError, match="'y' must be 1-D"):
        event_cloud(x, y[:5], t, p, W, H)
    with pytest.raises(ValueError, match="window bounds"):
        event_clouds(x, y, t, p, np.array([0]), np.array([101]), W, H)
    # integer-valued floats (np.loadtxt output) are accepted; fractional coordinates are not
    as_float = [a.astype(np.float64) for a in (x, y, t, p)]
    np.testing.assert_array_equal(event_cloud(*as_float, W, H), event_cloud(x, y, t, p, W, H))
    with pytest.raises(ValueError, match="'x' must hold integers"):
        event_cloud(x + 0.5, y, t, p, W, H)


def test_raw_points_sampling():
    x, y, t, p = random_events(3000)
    t = np.arange(3000, dtype=np.int64) * 3  # distinct times identify events
    lab = (np.arange(3000) % 3).astype(np.uint8)
    pts, plab = raw_points(x, y, t, p, W, H, num_points=2048, seed=1, labels=lab)
    assert pts.shape == (2048, 4) and pts.dtype == np.float32
    idx = np.rint((pts[:, 2] + 1) / 2 * (t[-1] - t[0]) / 3).astype(np.int64)
    assert len(np.unique(idx)) == 2048  # without replacement
    assert np.all(np.diff(idx) > 0)  # event order
    np.testing.assert_array_equal(plab, lab[idx])
    np.testing.assert_allclose(pts[:, 0], 2 * x[idx] / W - 1, atol=1e-6)
    np.testing.assert_array_equal(pts[:, 3], np.where(p[idx] > 0, 1, -1))
    few, _ = raw_points(x[:100], y[:100], t[:100], p[:100], W, H, 2048, labels=lab[:100])
    idx_few = np.rint((few[:, 2] + 1) / 2 * (t[99] - t[0]) / 3).astype(np.int64)
    assert set(idx_few.tolist()) == set(range(100))  # every event at least once
    assert few[:, 2].min() == -1 and few[:, 2].max() == 1
    np.testing.assert_array_equal(raw_points(x, y, t, p, W, H, seed=1), pts)
    with pytest.raises(ValueError, match="no events"):
        raw_points(x[:0], y[:0], t[:0], p[:0], W, H)


def test_lnes_latest_wins_any_order():
    x = np.array([3, 3, 3, 3, 10, 11], np.uint16)
    y = np.array([2, 2, 2, 2, 4, 4], np.uint16)
    t = np.array([10_000, 90_000, 50_000, 70_000, 1_000, 99_999], np.int64)
    p = np.array([1, 1, 1, -1, 1, -1], np.int8)
    img = lnes(x, y, t, p, 20, 8, window_us=100_000, t_now_us=100_000)
    assert img.shape == (2, 8, 20) and img.dtype == np.float32
    assert img[0, 2, 3] == pytest.approx(0.9)  # latest ON at (3, 2): 90 ms
    assert img[1, 2, 3] == pytest.approx(0.7)  # OFF channel
    assert img[0, 4, 10] == pytest.approx(0.01)
    assert img[1, 4, 11] == pytest.approx(0.99999)
    assert np.count_nonzero(img) == 4
    perm = np.random.default_rng(0).permutation(6)
    np.testing.assert_array_equal(lnes(x[perm], y[perm], t[perm], p[perm], 20, 8, t_now_us=100_000), img)
    # events before t_now - T or at/after t_now are ignored
    short = lnes(x, y, t, p, 20, 8, window_us=30_000, t_now_us=90_001)
    assert short[0, 2, 3] == pytest.approx(29_999 / 30_000)
    assert short[1, 2, 3] == pytest.approx(9_999 / 30_000)
    assert np.count_nonzero(short) == 2
    binned = lnes(x, y, t, p, 20, 8, t_now_us=100_000, num_bins=100)
    assert binned[1, 4, 11] == pytest.approx(0.99) and binned[0, 4, 10] == pytest.approx(0.01)
    # default t_now = last event + 1 µs
    np.testing.assert_allclose(lnes(x, y, t, p, 20, 8)[1, 4, 11], 99_999 / 100_000, rtol=1e-6)
    assert not lnes(x[:0], y[:0], t[:0], p[:0], 20, 8).any()


def test_inlined_pcg64_matches_numpy_and_advances_generators():
    from ev2hands.events._ec_kernels import pcg64_uniform
    from ev2hands.events.representations import _pcg_words, _seed_state

    for seed in (0, 1, 2**40 + 3):
        words = _pcg_words(*_seed_state(seed))
        np.testing.assert_array_equal(pcg64_uniform(words, 3000), np.random.default_rng(seed).random(3000))
    x, y, t, p = random_events(6000, spread=50)
    starts, ends, _ = count_window_bounds(t, 1024, 1024)
    ragged = event_clouds(x, y, t, p, starts, ends, W, H, num_points=None)
    for make in (lambda: np.random.default_rng(5), lambda: np.random.Generator(np.random.MT19937(5))):
        rng, twin = make(), make()
        res = event_clouds(x, y, t, p, starts, ends, W, H, num_points=300, seed=rng)
        u = twin.random((len(starts), 300))
        for b in range(len(starts)):
            full = ragged.points[ragged.offsets[b] : ragged.offsets[b + 1]]
            np.testing.assert_array_equal(res.points[b], full[np.floor(u[b] * len(full)).astype(np.int64)])
        np.testing.assert_array_equal(rng.random(7), twin.random(7))  # advanced by exactly B*M draws


@pytest.mark.parametrize("width, height", [(1, 1), (7, 5), (1280, 720)])
def test_event_cloud_any_sensor_size_equals_reference(width, height):
    rng = np.random.default_rng(4)
    n = 1500
    x = rng.integers(0, width, n).astype(np.uint16)
    y = rng.integers(0, height, n).astype(np.uint16)
    t = np.sort(rng.integers(0, 3000, n)).astype(np.int64)
    p = rng.choice(np.array([-1, 1], np.int8), n)
    cloud = event_cloud(x, y, t, p, width, height, num_points=None)
    pid = y.astype(np.int64) * width + x
    uniq, inv, cnt = np.unique(pid, return_inverse=True, return_counts=True)
    tmean = np.bincount(inv, weights=(t - t[0]).astype(np.float64)) / cnt
    pos = np.bincount(inv, weights=(p > 0).astype(np.float64))
    span = tmean.max() - tmean.min()
    tn = 2 * (tmean - tmean.min()) / span - 1 if span > 0 else np.zeros_like(tmean)
    ref = np.stack([2 * (uniq % width) / width - 1, 2 * (uniq // width) / height - 1, tn, pos, cnt - pos], 1)
    np.testing.assert_allclose(cloud, ref.astype(np.float32), atol=1e-6)


def test_out_of_sensor_events_checked_inside_windows_only():
    x, y, t, p = random_events(3000)
    bad_y = y.copy()
    bad_y[2500] = H
    with pytest.raises(ValueError, match=r"'y' must lie in \[0, 260\), got range \[\d+, 260\]"):
        event_clouds(x, bad_y, t, p, np.array([0, 2048]), np.array([1024, 3000]), W, H)
    with pytest.raises(ValueError, match="'y' must lie in"):
        event_clouds(x, bad_y, t, p, np.array([2048]), np.array([3000]), W, H, num_points=None)
    ok = event_clouds(x, bad_y, t, p, np.array([0, 1000]), np.array([1024, 2048]), W, H, num_points=64)
    ref = event_clouds(x, y, t, p, np.array([0, 1000]), np.array([1024, 2048]), W, H, num_points=64)
    np.testing.assert_array_equal(ok.points, ref.points)  # the bad event lies in no window
