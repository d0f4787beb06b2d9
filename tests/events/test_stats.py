"""ev2hands.events.stats: each statistic on a stream whose value is known in closed form."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from ev2hands.events import EventStream
from ev2hands.events.stats import STAT_KEYS, event_statistics, load_source
from ev2hands.events.stats.__main__ import main

W, H = 346, 260


def _stream(x, y, t, p, width=W, height=H) -> EventStream:
    order = np.argsort(np.asarray(t), kind="stable")
    return EventStream.from_arrays(
        np.asarray(x)[order], np.asarray(y)[order], np.asarray(t)[order], np.asarray(p)[order], width, height
    )


def _uniform_noise(rate_hz_per_px: float, seconds: float, seed: int = 0) -> EventStream:
    rng = np.random.default_rng(seed)
    n = rng.poisson(rate_hz_per_px * W * H * seconds)
    return _stream(
        rng.integers(0, W, n),
        rng.integers(0, H, n),
        rng.integers(0, int(seconds * 1e6), n),
        rng.choice([-1, 1], n),
    )


def test_required_keys_and_rates() -> None:
    s = _uniform_noise(2.0, 1.0)
    st = event_statistics(s)
    assert set(STAT_KEYS) <= set(st)
    for k in ("num_events", "duration_s", "events_per_s", "on_fraction", "window_2ms_median"):
        assert k in st
    assert st["num_events"] == len(s)
    assert st["events_per_pixel_per_s"] == pytest.approx(2.0, rel=0.02)
    assert st["on_fraction"] == pytest.approx(0.5, abs=0.01)
    # Poisson counts per 2 ms window: mean 2 Hz · 89960 px · 2 ms = 359.8
    assert st["window_2ms_median"] == pytest.approx(359.8, rel=0.03)
    assert st["window_2048_span_ms"] == pytest.approx(2048 / (2.0 * W * H) * 1e3, rel=0.03)


def test_events_per_active_pixel_in_2048_events() -> None:
    """What an event cloud's P + N sees: 512 pixels firing 4 times in every 2048 events → 4 (all busy); sparse
    uniform noise → about 1; fewer than 2048 events → NaN."""
    n = 4 * 2048
    idx = np.arange(n)
    st = event_statistics(_stream(idx % 512 % W, idx % 512 // W, idx * 10, np.ones(n, int)))
    assert st["events_per_active_pixel_2048"] == pytest.approx(4.0)
    assert st["events_in_busy_pixels_2048"] == 1.0
    noise = event_statistics(_uniform_noise(2.0, 1.0))
    assert noise["events_per_active_pixel_2048"] == pytest.approx(1.0, abs=0.03)
    assert noise["events_in_busy_pixels_2048"] < 0.01
    short = event_statistics(_stream(idx[:100] % W, np.zeros(100, int), idx[:100], np.ones(100, int)))
    assert math.isnan(short["events_per_active_pixel_2048"])
    assert math.isnan(short["events_in_busy_pixels_2048"])


def test_isolated_fraction_matches_poisson() -> None:
    """Uniform noise: an event is isolated when its 3×3 neighbourhood has no other event in ±5 ms."""
    rate = 1.0
    st = event_statistics(_uniform_noise(rate, 2.0, seed=1))
    expected = math.exp(-rate * 9 * 0.010)
    assert st["isolated_fraction"] == pytest.approx(expected, abs=0.01)
    assert st["isolated_rate_hz_per_pixel"] == pytest.approx(rate * expected, rel=0.03)
    assert st["events_per_active_pixel_2ms"] == pytest.approx(1.0, abs=0.005)


def test_single_pixel_train_intervals_flips_hot_pixel() -> None:
    """One pixel firing every 1 ms with alternating polarity over sparse background noise."""
    t = np.arange(1000, 1_001_000, 1000)
    p = np.where(np.arange(len(t)) % 2 == 0, 1, -1)
    bg = _uniform_noise(0.2, 1.0, seed=2)
    s = _stream(
        np.concatenate([np.full(len(t), 100), bg.x]),
        np.concatenate([np.full(len(t), 50), bg.y]),
        np.concatenate([t, bg.t]),
        np.concatenate([p, bg.p]),
    )
    st = event_statistics(s)
    assert st["hot_pixels"] == 1
    assert st["hot_pixel_rate_hz_median"] == pytest.approx(1000.0, rel=0.01)
    assert st["hot_pixel_event_share"] == pytest.approx(len(t) / len(s), rel=1e-6)
    pure = event_statistics(_stream(np.full(len(t), 3), np.full(len(t), 4), t, p))
    assert pure["same_pixel_interval_ms_p1"] == pytest.approx(1.0)
    assert pure["same_pixel_interval_ms_p90"] == pytest.approx(1.0)
    assert pure["polarity_flip_fraction"] == 1.0
    assert pure["events_per_active_pixel_2ms"] == pytest.approx(2.0, abs=0.01)
    assert pure["isolated_fraction"] == 0.0
    assert pure["column_even_odd_imbalance"] == -1.0  # x = 3 is odd


def test_a_burst_is_not_a_hot_pixel() -> None:
    """100 events of one pixel within 10 ms of a 1 s recording (a passing edge) is no hot pixel."""
    bg = _uniform_noise(0.2, 1.0, seed=7)
    burst = np.arange(500_000, 510_000, 100)
    s = _stream(
        np.concatenate([np.full(100, 40), bg.x]),
        np.concatenate([np.full(100, 40), bg.y]),
        np.concatenate([burst, bg.t]),
        np.concatenate([np.ones(100, int), bg.p]),
    )
    assert event_statistics(s)["hot_pixels"] == 0


def test_flicker_spectrum_and_locking() -> None:
    """Events whose rate is modulated at 100 Hz: the spectrum peaks at 100 Hz and they lock to it."""
    rng = np.random.default_rng(3)
    t = rng.integers(0, 1_000_000, 400_000)
    keep = rng.random(len(t)) < 0.5 * (1 + np.sin(2 * np.pi * 100 * t * 1e-6))
    t = t[keep]
    s = _stream(rng.integers(0, W, len(t)), rng.integers(0, H, len(t)), t, np.ones(len(t), int))
    st = event_statistics(s)
    assert st["spectrum_peak_hz"] == pytest.approx(100.0, abs=1.0)
    assert st["mains_locking_100hz"] == pytest.approx(0.5, abs=0.02)  # |E e^{iφ}| of 1 + sin φ is 1/2
    assert st["mains_locking_120hz"] < 0.05
    unmod = event_statistics(_uniform_noise(2.0, 1.0, seed=4))
    assert unmod["mains_locking_100hz"] < 0.02


def test_empty_and_zero_duration_raise() -> None:
    empty = _stream(np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
    with pytest.raises(ValueError, match="empty"):
        event_statistics(empty)
    with pytest.raises(ValueError, match="same timestamp"):
        event_statistics(_stream([1, 2], [1, 2], [5, 5], [1, 1]))


def test_isolated_matches_brute_force() -> None:
    from ev2hands.events.stats import _isolated

    rng = np.random.default_rng(5)
    n = 600
    x, y = rng.integers(0, 12, n), rng.integers(0, 9, n)
    t = np.sort(rng.integers(0, 200_000, n))
    iso = _isolated(x, y, t, 12, 9)
    near = (np.abs(x[:, None] - x[None]) <= 1) & (np.abs(y[:, None] - y[None]) <= 1)
    near &= np.abs(t[:, None] - t[None]) <= 5000
    np.testing.assert_array_equal(iso, near.sum(axis=1) == 1)
    assert 0.05 < iso.mean() < 0.95  # both cases occur


def _fake_dataset(root, seq_events: list[tuple[np.ndarray, int, int]]) -> None:
    """A one-shard synthetic dataset: sequences (t local, duration, action), 0.1 s gap between them."""
    root.mkdir()
    xs, ys, ts, ps, offs, starts, durs, acts = [], [], [], [], [0], [], [], []
    t0 = 0
    for t, dur, action in seq_events:
        xs.append(np.full(len(t), 7))
        ys.append(np.full(len(t), 9))
        ts.append(t + t0)
        ps.append(np.ones(len(t)))
        offs.append(offs[-1] + len(t))
        starts.append(t0)
        durs.append(dur)
        acts.append(action)
        t0 += dur + 100_000
    with h5py.File(root / "train-00000.h5", "w") as f:
        for k, v, dt in (("x", xs, "u2"), ("y", ys, "u2"), ("t", ts, "i8"), ("p", ps, "i1")):
            f[f"events/{k}"] = np.concatenate(v).astype(dt)
        f["sequences/event_offset"] = np.asarray(offs, np.int64)
        f["sequences/action"] = np.asarray(acts, np.int16)
        f["sequences/t_start_us"] = np.asarray(starts, np.int64)
        f["sequences/duration_us"] = np.asarray(durs, np.int64)
        g = f.create_group("camera")
        g.attrs["width"], g.attrs["height"] = W, H
    manifest = {
        "actions": ["a", "b"],
        "splits": {"train": ["train-00000.h5"], "val": []},
        "shards": [{"file": "train-00000.h5", "split": "train", "actions": ["a", "b"]}],
    }
    (root / "manifest.json").write_text(json.dumps(manifest))


def test_dataset_directory_per_split_and_action(tmp_path) -> None:
    ds = tmp_path / "ds"
    _fake_dataset(ds, [(np.arange(0, 100_000, 1000), 100_000, 0), (np.arange(0, 50_000, 500), 50_000, 1)])
    whole = load_source(ds).stream
    assert len(whole) == 200
    assert whole.t.max() < 150_000  # sequences end to end, the 0.1 s gap removed
    b = event_statistics(f"{ds}:train:b")
    assert b["num_events"] == 100
    assert b["same_pixel_interval_ms_p1"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="unknown action 'c'"):
        load_source(f"{ds}:train:c")
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        load_source(f"{ds}:dev")
    with pytest.raises(ValueError, match=r"no manifest\.json"):
        load_source(tmp_path)


def test_cli_writes_table_markdown_json_png(tmp_path, capsys) -> None:
    from PIL import Image

    from ev2hands.events.readers import write_events

    rec = tmp_path / "noise.npz"
    write_events(rec, _uniform_noise(1.0, 0.3, seed=6))
    ds = tmp_path / "ds"
    _fake_dataset(ds, [(np.arange(0, 100_000, 1000), 100_000, 0), (np.arange(0, 50_000, 500), 50_000, 1)])
    out = tmp_path / "out"
    args = ["--markdown", str(out / "t.md"), "--json", str(out / "t.json"), "--png", str(out / "f.png")]
    rc = main([str(rec), str(ds), "--per", "action", *args])
    assert rc == 0
    table = capsys.readouterr().out
    assert "events per active pixel per 2 ms" in table and "ds:train:b" in table
    data = json.loads((out / "t.json").read_text())
    assert list(data) == [f"{tmp_path.name}/noise.npz", "ds:train:a", "ds:train:b"]
    assert data["ds:train:a"]["num_events"] == 100
    assert (out / "t.md").read_text().startswith("| statistic |")
    img = np.asarray(Image.open(out / "f.png"))
    assert img.shape[0] == 260 and img.shape[1] == 3 * 346 + 2 * 6
    assert main([str(tmp_path / "missing.npz")]) == 2


def test_flicker_event_rate_locks_at_twice_the_light_frequency() -> None:
    """A 100 Hz sinusoidal light: ON events on the rise, OFF on the fall; the event *rate* peaks at 200 Hz
    (|d/dt sin|), which the 200 Hz row sees and the 100 Hz row (ON and OFF cancelling) does not."""
    rng = np.random.default_rng(5)
    t = rng.integers(0, 1_000_000, 600_000)
    rate = np.abs(np.cos(2 * np.pi * 100 * t * 1e-6))  # |derivative| of the light
    keep = rng.random(len(t)) < rate
    t = t[keep]
    p = np.where(np.cos(2 * np.pi * 100 * t * 1e-6) > 0, 1, -1)
    st = event_statistics(_stream(rng.integers(0, W, len(t)), rng.integers(0, H, len(t)), t, p))
    assert st["spectrum_peak_hz"] == pytest.approx(200.0, abs=1.0)
    assert st["mains_locking_200hz"] == pytest.approx(1 / 3, abs=0.02)  # |E e^{2iφ}| under |cos φ| is 1/3
    assert st["mains_locking_100hz"] < 0.02 and st["mains_locking_240hz"] < 0.02
    assert st["spectrum_peak_below_50hz"] == 0.0 and st["spectrum_peak_hz_median"] == st["spectrum_peak_hz"]


def test_dataset_spectrum_peak_median_and_motion_share() -> None:
    """Sequences peaking at 20, 20 and 400 Hz: the mean peak (147 Hz) is none of them; the median is 20."""
    from ev2hands.events.stats import aggregate_statistics

    parts = []
    for peak in (20.0, 20.0, 400.0):
        part = dict.fromkeys(STAT_KEYS, 0.0)
        part.update(num_events=1000.0, duration_s=1.0, width=W, height=H, spectrum_peak_hz=peak)
        part["spectrum_peak_below_50hz"] = float(peak < 50)
        parts.append(part)
    agg = aggregate_statistics(parts)
    assert agg["spectrum_peak_hz"] == pytest.approx(440 / 3)
    assert agg["spectrum_peak_hz_median"] == 20.0
    assert agg["spectrum_peak_below_50hz"] == pytest.approx(2 / 3)


def test_cli_flip_y_reads_that_file_upside_down(tmp_path, capsys) -> None:
    """``--flip-y FILE``: the frame of that source is mirrored top-bottom; a path not among the sources is
    refused."""
    from PIL import Image

    from ev2hands.events.readers import write_events

    rec = tmp_path / "top.npz"
    n = 4000
    rng = np.random.default_rng(0)
    write_events(
        rec, _stream(rng.integers(0, W, n), rng.integers(0, 20, n), np.arange(n) * 5, np.ones(n, int))
    )
    normal, flipped = tmp_path / "a.png", tmp_path / "b.png"
    assert main([str(rec), "--png", str(normal)]) == 0
    assert main([str(rec), "--flip-y", str(rec), "--png", str(flipped)]) == 0
    a, b = np.asarray(Image.open(normal)), np.asarray(Image.open(flipped))
    drawn_a = np.flatnonzero((a != 255).any(axis=(1, 2)))
    drawn_b = np.flatnonzero((b != 255).any(axis=(1, 2)))
    assert drawn_a.max() < 20 and drawn_b.min() >= H - 20  # rows 0..19 became rows 240..259
    assert main([str(rec), "--flip-y", str(tmp_path / "other.npz")]) == 2
    assert "not one of the sources" in capsys.readouterr().err
