"""Event simulator throughput at 346×260 on one core: numba kernel, plain numba baseline, numpy reference.

Moving-blob video as in the reference measurement (building_blocks.md §2.5): 200 frames, C = 0.2,
about 2k events per frame pair. Run: ``.venv/bin/python benchmarks/bench_esim.py``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from numba import njit

from _machine import cpu_model, load_average, median_seconds  # same folder (run as a script)
from ev2hands.synth.sensor.esim import simulate_events, simulate_events_reference

GOAL_FPS, GOAL_EPS = 1800.0, 4.0e6


def moving_blob_video(
    frames: int = 200, height: int = 260, width: int = 346
) -> tuple[np.ndarray, np.ndarray]:
    """Log intensity (T, H, W) float32 of a bright Gaussian blob circling on a dark background; t at 1 kHz."""
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    video = np.empty((frames, height, width), dtype=np.float32)
    for k in range(frames):
        angle = 2 * np.pi * k / frames
        cy, cx = height / 2 + 60 * np.sin(angle), width / 2 + 90 * np.cos(angle)
        blob = np.exp(-((rows - cy) ** 2 + (cols - cx) ** 2) / (2 * 18.0**2))
        video[k] = np.log(0.05 + 0.9 * blob + 1e-4)
    return video, np.arange(frames, dtype=np.int64) * 1000 + 1000


@njit(cache=True)
def plain_numba_esim(video, t_us, threshold):  # type: ignore[no-untyped-def]
    """Baseline: esim_torch-style per-pixel loop (sign of L1 - r), events per frame sorted by t."""
    frames, height, width = video.shape
    reference = video[0].astype(np.float64)
    capacity = 1 << 22
    xs = np.empty(capacity, np.uint16)
    ys = np.empty(capacity, np.uint16)
    ts = np.empty(capacity, np.int64)
    ps = np.empty(capacity, np.int8)
    n = 0
    for k in range(1, frames):
        start = n
        t0 = t_us[k - 1]
        dt = t_us[k] - t0
        for y in range(height):
            for x in range(width):
                l0 = float(video[k - 1, y, x])
                l1 = float(video[k, y, x])
                r = reference[y, x]
                diff = l1 - r
                pol = 1 if diff > 0 else -1
                count = int(abs(diff) / threshold)
                if count == 0 or l1 == l0:
                    continue
                for i in range(1, count + 1):
                    level = r + pol * i * threshold
                    xs[n] = x
                    ys[n] = y
                    ts[n] = t0 + np.int64(dt * (level - l0) / (l1 - l0))
                    ps[n] = pol
                    n += 1
                reference[y, x] = r + pol * count * threshold
        order = np.argsort(ts[start:n]) + start
        xs[start:n] = xs[order]
        ys[start:n] = ys[order]
        ts[start:n] = ts[order]
        ps[start:n] = ps[order]
    return xs[:n], ys[:n], ts[:n], ps[:n]


def _best_of(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    return median_seconds(fn, repeats, warmup=1)[1]


def _davis346_nominal() -> dict:
    """The davis346 preset's nominal simulator parameters (no per-sequence draws, no flicker)."""
    from ev2hands.synth.sensor.config import load_sensor_preset, nominal_params

    params = nominal_params(load_sensor_preset("davis346"))
    params["flicker_depth"] = 0.0
    return params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    video, t_us = moving_blob_video(args.frames)
    threshold = 0.2
    pairs = args.frames - 1
    events = simulate_events(video, t_us, threshold_pos=threshold, threshold_neg=threshold)
    baseline_events = plain_numba_esim(video, t_us, threshold)
    labels = (video > np.log(0.3)).astype(np.uint8)
    cases = {
        "ev2hands simulate_events (numba)": lambda: simulate_events(
            video, t_us, threshold_pos=threshold, threshold_neg=threshold
        ),
        "  + per-event labels": lambda: simulate_events(
            video, t_us, threshold_pos=threshold, threshold_neg=threshold, labels=labels
        ),
        "  + sigma 0.03, shot 1 Hz, leak 0.1 Hz": lambda: simulate_events(
            video,
            t_us,
            threshold_pos=threshold,
            threshold_neg=threshold,
            threshold_sigma=0.03,
            shot_noise_hz=1.0,
            leak_hz=0.1,
        ),
        "  + full DVS model (davis346 nominal, labels)": lambda: simulate_events(
            video, t_us, labels=labels, **_davis346_nominal()
        ),
        "  + the same with 100 Hz flicker (m = 0.05)": lambda: simulate_events(
            video, t_us, labels=labels, **dict(_davis346_nominal(), flicker_hz=100.0, flicker_depth=0.05)
        ),
        "baseline: plain numba ESIM loop": lambda: plain_numba_esim(video, t_us, threshold),
    }
    # interleaved repeats, best of each: a shared/loaded machine then biases all cases alike
    best = dict.fromkeys(cases, np.inf)
    best_cpu = dict.fromkeys(cases, np.inf)
    for fn in cases.values():
        fn()
    for _ in range(args.repeats):
        for name, fn in cases.items():
            start, start_cpu = time.perf_counter(), time.thread_time()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
            best_cpu[name] = min(best_cpu[name], time.thread_time() - start_cpu)
    t_base = best["baseline: plain numba ESIM loop"]
    rows = [
        (name, seconds, len(baseline_events[0]) if name.startswith("baseline") else len(events))
        for name, seconds in best.items()
    ]
    ref_frames = min(args.frames, 21)
    t_ref = _best_of(
        lambda: simulate_events_reference(
            video[:ref_frames], t_us[:ref_frames], threshold_pos=threshold, threshold_neg=threshold
        ),
        1,
    )
    t_ref *= pairs / (ref_frames - 1)
    rows.append((f"numpy reference (timed on {ref_frames - 1} pairs, scaled)", t_ref, len(events)))
    print(
        f"CPU: {cpu_model()} (load {load_average()})"
        f" | single thread (numba kernels are serial) | os.cpu_count()={os.cpu_count()}"
    )
    print(
        f"video: moving blob {video.shape[2]}x{video.shape[1]}, {pairs} frame pairs, C = {threshold}, "
        f"{len(events) / pairs:.0f} events/pair (ours) vs {len(baseline_events[0]) / pairs:.0f} (baseline)"
    )
    print(f"{'what':50s} {'ms':>8s} {'frames/s':>9s} {'Mev/s':>7s} {'vs baseline':>11s} {'vs goal fps':>11s}")
    for label, seconds, count in rows:
        fps = pairs / seconds
        print(
            f"{label:50s} {seconds * 1e3:8.1f} {fps:9.0f} {count / seconds / 1e6:7.2f} "
            f"{t_base / seconds:10.2f}x {fps / GOAL_FPS:10.2f}x"
        )
    cpu_base = best_cpu["baseline: plain numba ESIM loop"]
    print("\nsame runs, this thread's CPU time (less sensitive to a loaded machine):")
    print(f"{'what':50s} {'cpu ms':>8s} {'frames/s':>9s} {'Mev/s':>7s} {'vs baseline':>11s}")
    for label, seconds in best_cpu.items():
        count = len(baseline_events[0]) if label.startswith("baseline") else len(events)
        print(
            f"{label:50s} {seconds * 1e3:8.1f} {pairs / seconds:9.0f} {count / seconds / 1e6:7.2f} "
            f"{cpu_base / seconds:10.2f}x"
        )


if __name__ == "__main__":
    main()
