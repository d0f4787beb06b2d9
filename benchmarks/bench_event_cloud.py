"""Event-cloud (EC) building speed: ev2hands.events vs per-window implementations of the official algorithm.

Run: ``.venv/bin/python benchmarks/bench_event_cloud.py [--windows 2000] [--repeats 7]``

One core (``NUMBA_NUM_THREADS=1``, BLAS/OpenMP threads 1, torch not imported). Windows are 2048 consecutive
events (stride 1024) from (a) a synthetic stream of two moving blobs plus background noise on a 346×260
sensor and (b) the real DAVIS346 recording ``../shared/real_events/davis346_newtons_cradle`` when present.
Two baselines: ``official_cloud`` performs every step of the official sample (four ``np.add.at`` grids, sort
by mean time, ``rng.choice``), ``official_style_cloud`` is a leaner numpy version of the same aggregation,
checked before timing to give clouds identical to ev2hands' (same seed → same points). All implementations
are timed in turn within every repeat (best of N each), so the ratios see the same load.
"""

from __future__ import annotations

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from _machine import cpu_model  # noqa: E402  (same folder, run as a script)
from ev2hands.events.representations import event_cloud, event_clouds  # noqa: E402
from ev2hands.events.windows import count_window_bounds  # noqa: E402

WIDTH, HEIGHT, NUM_POINTS, WINDOW_EVENTS = 346, 260, 2048, 2048
REFERENCE_WPS = 530.0  # issue 4: the official algorithm does about 530 windows/s on this class of machine
REAL_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "real_events"
REAL_FILE = REAL_DIR / "davis346_newtons_cradle" / "demo-01.aedat4"


def official_style_cloud(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    rng: np.random.Generator,
    num_points: int = NUM_POINTS,
    normalize_after_sampling: bool = True,
) -> np.ndarray:
    """Baseline: the official ERPC algorithm written straightforwardly for one window.

    ``np.add.at`` on H×W grids (event count, time sum, positive count), ``nonzero`` (raster order), mean time,
    resampling with replacement to M, normalisation of x, y by W, H and min-max of t to [-1, 1]. The official
    code normalises t after resampling; ``normalize_after_sampling=False`` normalises over all active pixels
    (as ev2hands does) so that the two can be compared point for point.
    """
    count = np.zeros((HEIGHT, WIDTH), np.int64)
    tsum = np.zeros((HEIGHT, WIDTH), np.float64)
    pos = np.zeros((HEIGHT, WIDTH), np.int64)
    yi, xi = y.astype(np.int64), x.astype(np.int64)
    np.add.at(count, (yi, xi), 1)
    np.add.at(tsum, (yi, xi), (t - t[0]).astype(np.float64))
    np.add.at(pos, (yi, xi), (p > 0).astype(np.int64))
    py, px = np.nonzero(count)
    c = count[py, px]
    points = np.stack(
        [px.astype(np.float64), py.astype(np.float64), tsum[py, px] / c, pos[py, px], c - pos[py, px]], axis=1
    )
    k = len(points)
    if not normalize_after_sampling:
        tmin, tmax = points[:, 2].min(), points[:, 2].max()
    idx = np.minimum((rng.random(num_points) * k).astype(np.int64), k - 1)
    points = points[idx]
    if normalize_after_sampling:
        tmin, tmax = points[:, 2].min(), points[:, 2].max()
    points[:, 0] = 2.0 * points[:, 0] / WIDTH - 1.0
    points[:, 1] = 2.0 * points[:, 1] / HEIGHT - 1.0
    points[:, 2] = 2.0 * (points[:, 2] - tmin) / (tmax - tmin) - 1.0 if tmax > tmin else 0.0
    return points.astype(np.float32)


def official_cloud(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    rng: np.random.Generator,
    num_points: int = NUM_POINTS,
) -> np.ndarray:
    """Baseline: every step of the official ERPC sample (ev2hands_official.md §2), one window at a time.

    Time in ms; ``np.add.at`` on four H×W grids (time sum, event count, positive count, negative count);
    ``nonzero``; mean time; points sorted by mean time and shifted to start at 0; ``rng.choice`` with
    replacement to M; x, y divided by W, H to [-1, 1]; min-max t to [-1, 1] after resampling.
    """
    t_ms = t * 1e-3
    tsum = np.zeros((HEIGHT, WIDTH))
    count = np.zeros((HEIGHT, WIDTH))
    pos = np.zeros((HEIGHT, WIDTH))
    neg = np.zeros((HEIGHT, WIDTH))
    yi, xi = y.astype(np.int64), x.astype(np.int64)
    np.add.at(tsum, (yi, xi), t_ms)
    np.add.at(count, (yi, xi), 1)
    np.add.at(pos, (yi, xi), p == 1)
    np.add.at(neg, (yi, xi), p != 1)
    py, px = np.nonzero(count)
    points = np.stack([px, py, tsum[py, px] / count[py, px], pos[py, px], neg[py, px]], axis=1)
    points = points[np.argsort(points[:, 2], kind="stable")]
    points[:, 2] -= points[0, 2]
    points = points[rng.choice(len(points), num_points, replace=True)]
    points[:, 0] = 2.0 * points[:, 0] / WIDTH - 1.0
    points[:, 1] = 2.0 * points[:, 1] / HEIGHT - 1.0
    tmin, tmax = points[:, 2].min(), points[:, 2].max()
    points[:, 2] = 2.0 * (points[:, 2] - tmin) / (tmax - tmin) - 1.0 if tmax > tmin else 0.0
    return points.astype(np.float32)


def synthetic_stream(num_events: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """Two blobs (σ = 12 px) circling over the sensor plus 10% uniform noise, ≈1 event/µs."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.exponential(1.0, num_events)).astype(np.int64)
    phase = t * 2e-6 * np.pi
    blob = rng.integers(0, 2, num_events)
    cx = np.where(blob == 0, 110 + 50 * np.cos(phase), 236 + 50 * np.cos(-phase))
    cy = 130 + 60 * np.sin(phase) * np.where(blob == 0, 1, -1)
    x = np.clip(np.rint(cx + rng.normal(0, 12, num_events)), 0, WIDTH - 1)
    y = np.clip(np.rint(cy + rng.normal(0, 12, num_events)), 0, HEIGHT - 1)
    noise = rng.random(num_events) < 0.1
    x[noise] = rng.integers(0, WIDTH, noise.sum())
    y[noise] = rng.integers(0, HEIGHT, noise.sum())
    p = rng.choice(np.array([-1, 1], np.int8), num_events)
    return x.astype(np.uint16), y.astype(np.uint16), t, p


def real_stream() -> tuple[np.ndarray, ...] | None:
    """The DAVIS346 recording's events, or ``None`` when the shared recordings are absent."""
    if not REAL_FILE.is_file():
        return None
    from ev2hands.events import read_events

    s = read_events(REAL_FILE)
    return s.x, s.y, s.t, s.p


def interleaved_best(timed: dict[str, tuple[Callable[[], object], int]], repeats: int) -> dict[str, float]:
    """Best seconds per window of each ``name: (fn, windows)``, the candidates run in turn in every repeat.

    Interleaving keeps the ratios fair on a loaded machine: every implementation sees the same load phases.
    """
    best = {name: float("inf") for name in timed}
    for _ in range(repeats):
        for name, (fn, windows) in timed.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / windows)
    return best


def check_identical(x, y, t, p, starts, ends, num_check: int = 50) -> int:
    """Assert that ev2hands and the baseline give the same points for the same seed; returns #windows."""
    rng = np.random.default_rng(123)
    ours = event_clouds(x, y, t, p, starts[:num_check], ends[:num_check], WIDTH, HEIGHT, NUM_POINTS, seed=rng)
    rng = np.random.default_rng(123)
    for b in range(min(num_check, len(starts))):
        s, e = starts[b], ends[b]
        ref = official_style_cloud(x[s:e], y[s:e], t[s:e], p[s:e], rng, normalize_after_sampling=False)
        np.testing.assert_allclose(ours.points[b], ref, rtol=0, atol=2e-6)
    return min(num_check, len(starts))


def run(name: str, stream: tuple[np.ndarray, ...], max_windows: int, repeats: int) -> list[tuple]:
    x, y, t, p = stream
    starts, ends, _ = count_window_bounds(t, WINDOW_EVENTS, WINDOW_EVENTS // 2)
    starts, ends = starts[:max_windows], ends[:max_windows]
    num = len(starts)
    checked = check_identical(x, y, t, p, starts, ends)
    active = event_clouds(x, y, t, p, starts, ends, WIDTH, HEIGHT, None).num_active

    def batched() -> None:
        event_clouds(x, y, t, p, starts, ends, WIDTH, HEIGHT, NUM_POINTS, seed=0)

    def per_window() -> None:
        for b, (s, e) in enumerate(zip(starts, ends)):
            event_cloud(x[s:e], y[s:e], t[s:e], p[s:e], WIDTH, HEIGHT, NUM_POINTS, seed=b)

    n_base = min(num, 400)
    base_starts, base_ends = starts[:n_base], ends[:n_base]

    def baseline() -> None:
        rng = np.random.default_rng(0)
        for s, e in zip(base_starts, base_ends):
            official_style_cloud(x[s:e], y[s:e], t[s:e], p[s:e], rng)

    def official() -> None:
        rng = np.random.default_rng(0)
        for s, e in zip(base_starts, base_ends):
            official_cloud(x[s:e], y[s:e], t[s:e], p[s:e], rng)

    batched()
    per_window()  # compile / warm up
    timed = {
        "official": (official, n_base),
        "baseline": (baseline, n_base),
        "batched": (batched, num),
        "single": (per_window, num),
    }
    best = interleaved_best(timed, repeats)
    t_official, t_base = best["official"], best["baseline"]
    t_batch, t_single = best["batched"], best["single"]
    rows = []
    for label, sec in (
        ("official algorithm, every step, per window", t_official),
        ("lean numpy baseline, per window", t_base),
        ("ev2hands event_clouds (batched)", t_batch),
        ("ev2hands event_cloud (one call/window)", t_single),
    ):
        rows.append((name, label, 1.0 / sec, WINDOW_EVENTS / sec / 1e6, t_official / sec, t_base / sec))
    print(
        f"[{name}] {num} windows of {WINDOW_EVENTS} events, mean active pixels {active.mean():.0f}, "
        f"identical clouds checked on {checked} windows"
    )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--windows", type=int, default=2000, help="windows per data set (default 2000)")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved repeats, best reported (default 7)")
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"CPU: {cpu_model()} ({os.cpu_count()} logical cores, load average {load:.2f}); threads: 1 "
        f"(NUMBA_NUM_THREADS=1); python {sys.version.split()[0]}, numpy {np.__version__}"
    )
    synthetic = synthetic_stream(WINDOW_EVENTS // 2 * (args.windows + 1))
    rows = run("synthetic", synthetic, args.windows, args.repeats)
    real = real_stream()
    if real is not None:
        rows += run("real DAVIS346", real, args.windows, args.repeats)
    print(
        f"\n{'data':<14} {'implementation':<44} {'windows/s':>10} {'M ev/s':>7} {'× official':>10} "
        f"{'× lean':>7} {'× 530 w/s':>9}"
    )
    for data, label, wps, meps, ratio_official, ratio_lean in rows:
        print(
            f"{data:<14} {label:<44} {wps:>10.0f} {meps:>7.2f} {ratio_official:>10.1f} {ratio_lean:>7.1f} "
            f"{wps / REFERENCE_WPS:>9.1f}"
        )


if __name__ == "__main__":
    main()
