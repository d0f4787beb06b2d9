"""Benchmark of the synthetic data engine (scene renderer, ESIM inside the pipeline, end-to-end generation).

    .venv/bin/python benchmarks/bench_generate.py [--frames 200] [--seconds 0.25] [--skip-e2e]
    .venv/bin/python benchmarks/bench_generate.py --poses DIR [DIR ...]   # distinct training poses, poses/s

Prints a table: CPU, threads, what was timed, rates, and the ratio to the goals of issue 3
(renderer: frames/s for two hands + forearms + background at 346×260; end-to-end: simulated seconds per wall
second with 2 shards in parallel on 2 cores; projected wall time of a paper-size dataset, both from the
event rate (3.12e8 events, Ev2Hands-S) and from the simulated seconds of ``size=paper``; goal ≤ 12 h on
2 cores). Simulator kernel frames/s and events/s on its own: ``benchmarks/bench_esim.py``; rasterizer alone:
``benchmarks/bench_renderer.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _machine import cpu_model, load_average  # same folder (run as a script)

PAPER_EVENTS = 3.12e8
GOAL_HOURS = 12.0


def bench_render(frames: int, distractors: bool) -> dict[str, float]:
    """Scene.render frames/s (rasterize + fused shading) on a palm wave, geometry precomputed."""
    import torch

    torch.set_num_threads(1)
    from ev2hands.synth.dataset.pipeline import build_scene, load_hand_models
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subjects
    from ev2hands.synth.render.camera import PinholeCamera
    from ev2hands.synth.render.raster import rasterize

    models = load_hand_models(6, False)
    subject = make_subjects("train", 1)[0]
    motion = make_action("palm_wave", 1.0, subject, seed=0, models=models)
    cfg = {"distractors_max": 2 if distractors else 0, "distractor_probability": 1.0 if distractors else 0.0}
    scene, _ = build_scene(motion, subject, cfg, PinholeCamera.davis346(), 0, models)
    t = np.linspace(0, motion.duration_us, frames).round().astype(np.int64)
    geo = scene.geometry(t)
    scene.render(geo, 0)  # numba warm-up
    start = time.perf_counter()
    for i in range(frames):
        scene.render(geo, i)
    render_s = time.perf_counter() - start
    faces = scene._merged_topology((True, True))[0]
    start = time.perf_counter()
    for i in range(frames):
        rasterize(scene.frame_vertices(geo, i), faces, scene.camera)
    raster_s = time.perf_counter() - start
    start = time.perf_counter()
    scene.geometry(t)
    geo_s = time.perf_counter() - start
    return {
        "render_fps": frames / render_s,
        "raster_fps": frames / raster_s,
        "geometry_fps": frames / geo_s,
        "faces": float(len(faces)),
    }


def bench_pipeline(seconds: float, sensor: str = "ideal") -> dict[str, float]:
    """simulate_sequence on a palm wave: sub-frames, events, time split between sampling, render and ESIM.

    ``sensor``: a ``conf/sensor`` preset; its nominal parameters (no per-sequence randomisation) are used.
    """
    import torch

    torch.set_num_threads(1)
    from ev2hands.synth.dataset.pipeline import load_hand_models, simulate_sequence
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subjects
    from ev2hands.synth.render.camera import PinholeCamera
    from ev2hands.synth.sensor.config import load_sensor_preset, nominal_params

    esim = nominal_params(load_sensor_preset(sensor))
    models = load_hand_models(6, False)
    subject = make_subjects("train", 1)[0]
    warm = make_action("palm_wave", 0.01, subject, seed=0, models=models)
    simulate_sequence(warm, subject, None, PinholeCamera.davis346(), esim, 0, models=models)
    motion = make_action("palm_wave", seconds, subject, seed=0, models=models)
    res = simulate_sequence(motion, subject, None, PinholeCamera.davis346(), esim, 0, models=models)
    s = res.stats
    return {
        "events": float(res.events.size),
        "subframes": float(s["num_subframes"]),
        "wall_s": s["wall_s"],
        "sampling_s": s["sampling_s"],
        "render_s": s["render_s"],
        "esim_s": s["esim_s"],
        "esim_events_per_s": res.events.size / s["esim_s"],
        "esim_frames_per_s": s["num_subframes"] / s["esim_s"],
        "events_per_s": res.events.size / s["wall_s"],
        "sim_s_per_wall_s": seconds / s["wall_s"],
    }


def bench_set_overrides(seconds: float) -> list[str]:
    """Generate overrides of the benchmark set: 8 training sequences of ``seconds`` in 2 shards. The scene
    variety follows the sensor (``size.variety=null``: the ``quick`` size itself turns it off)."""
    return [
        "size=quick",
        "size.variety=null",
        "size.sequences_per_shard=4",
        "size.splits.train.num_sequences=8",
        f"size.splits.train.duration_s={seconds}",
        "size.splits.val.num_sequences=0",
        "size.splits.test.num_sequences=0",
        "progress=false",
    ]


def bench_end_to_end(seconds: float, sensor: str = "davis346", *extra: str) -> dict[str, float]:
    """2 shards in parallel through the CLI (Hydra multirun, joblib launcher, n_jobs=2), ``sensor=...``
    (``ideal`` also turns the scene variety off, i.e. the generator as before the sensor model)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ds"
        overrides = [f"sensor={sensor}", *extra, *bench_set_overrides(seconds), f"output_dir={out}"]
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "ev2hands.generate",
                "-m",
                *overrides,
                "shard=0,1",
                "hydra/launcher=joblib",
                "hydra.launcher.n_jobs=2",
            ],
            check=True,
            capture_output=True,
            env=env,
        )
        wall = time.perf_counter() - start
        subprocess.run(
            [sys.executable, "-m", "ev2hands.generate", *overrides, "stage=manifest"],
            check=True,
            capture_output=True,
            env=env,
        )
        man = json.loads((out / "manifest.json").read_text())
    events = man["totals"]["num_events"]
    simulated = man["totals"]["duration_s"]
    per_shard_wall = [s["wall_s"] for s in man["shards"]]
    return {
        "events": float(events),
        "simulated_s": simulated,
        "wall_s": wall,
        "events_per_s": events / wall,
        "sim_s_per_wall_s": simulated / wall,
        "shard_wall_s": float(np.mean(per_shard_wall)),
        "paper_hours": PAPER_EVENTS / (events / wall) / 3600.0,
        "paper_size_hours": paper_size_seconds() / (simulated / wall) / 3600.0,
    }


def bench_cpu(seconds: float, configs: dict[str, list[str]], rounds: int = 2) -> dict[str, dict[str, float]]:
    """In-process generation of the end-to-end set (8 sequences × ``seconds``, 2 shards one after the
    other) per config, timed by this process's **CPU time** (robust to other load), interleaved, best of
    ``rounds``."""
    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import generate_dataset

    torch.set_num_threads(1)
    base = bench_set_overrides(seconds)
    best: dict[str, dict[str, float]] = {}
    for r in range(rounds + 1):  # round 0 warms up numba caches and the hand models
        for name, extra in configs.items():
            with tempfile.TemporaryDirectory() as tmp:
                with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                    cfg = compose("generate", overrides=[*base, *extra, f"output_dir={tmp}/ds"])
                container = OmegaConf.to_container(cfg, resolve=True)
                start, start_wall = time.process_time(), time.perf_counter()
                summary = generate_dataset(container)  # type: ignore[arg-type]
                cpu, wall = time.process_time() - start, time.perf_counter() - start_wall
            if r == 0:
                continue
            row = {"cpu_s": cpu, "wall_s": wall, "events": float(summary["num_events"]),
                   "simulated_s": float(summary["simulated_s"])}  # fmt: skip
            if name not in best or cpu < best[name]["cpu_s"]:
                best[name] = row
    return best


def paper_size_seconds() -> float:
    """Simulated seconds of ``size=paper`` (``conf/size/paper.yaml``: Σ num_sequences · duration_s)."""
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR

    splits = OmegaConf.load(Path(CONF_DIR) / "size" / "paper.yaml")["splits"]
    return float(sum(float(s["num_sequences"]) * float(s["duration_s"]) for s in splits.values()))


def print_distinct_poses(roots: list[str]) -> None:
    """Distinct train poses (window targets, 10/20/30 mm) of each dataset, with its generation CPU time.

    The CPU time is read from ``DIR/generate.time`` if present (``/usr/bin/time -v`` output of the
    ``python -m ev2hands.generate`` run: user + system seconds), else the shards' recorded wall seconds."""
    from ev2hands.synth.dataset.manifest import read_shard_record
    from ev2hands.synth.dataset.poses import distinct_pose_count

    for root in roots:
        path = Path(root)
        cpu_s, what = _cpu_seconds(path / "generate.time"), "CPU s (user+sys)"
        if cpu_s is None:
            records = [read_shard_record(p) for p in sorted(path.glob("*.h5"))]
            cpu_s, what = sum(float(r["wall_s"]) for r in records if r), "shard wall s"
        counts = {eps: distinct_pose_count(path, "train", eps_mm=eps) for eps in (10.0, 20.0, 30.0)}
        per_20 = counts[20.0]["total"]
        distinct = ", ".join(f"{eps:g} mm: {c['total']}" for eps, c in counts.items())
        rate = f"{per_20 / cpu_s:.2f} distinct poses (20 mm) per second" if cpu_s > 0 else "no timing found"
        print(
            f"{root}: {cpu_s:.1f} {what}; train window targets {counts[20.0]['targets']}; "
            f"distinct hand poses {distinct}; {rate}"
        )


def _cpu_seconds(path: Path) -> float | None:
    if not path.is_file():
        return None
    values = {}
    for line in path.read_text().splitlines():
        key, _, value = line.strip().partition(": ")
        values[key] = value
    try:
        return float(values["User time (seconds)"]) + float(values["System time (seconds)"])
    except (KeyError, ValueError):
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=0.25, help="simulated seconds per sequence")
    parser.add_argument("--skip-e2e", action="store_true")
    parser.add_argument("--cpu-only", action="store_true", help="only the CPU-time comparison of the sensors")
    parser.add_argument(
        "--poses",
        nargs="+",
        metavar="DIR",
        help="only count the distinct training poses of generated datasets (docs/generate.md) and poses/s",
    )
    args = parser.parse_args()
    if args.poses:
        print_distinct_poses(args.poses)
        return
    print(
        f"CPU: {cpu_model()}, cores: {os.cpu_count()}, load {load_average()}, "
        f"1 torch thread per process, python {platform.python_version()}"
    )
    rows = []
    cpu_configs = {
        "sensor=ideal": ["sensor=ideal"],
        "sensor=davis346": [],
        "sensor=davis346 variety.enabled=false": ["variety.enabled=false"],
    }
    cpu = bench_cpu(args.seconds, cpu_configs)
    ideal_cpu = cpu["sensor=ideal"]
    for name, r in cpu.items():
        rate = r["simulated_s"] / r["cpu_s"]
        rows.append(
            (
                f"in-process generation, 8 sequences x {args.seconds} s, CPU time (1 core), {name}",
                f"{rate:.3f} sim s / CPU s",
                f"{r['events']:.0f} events, {r['cpu_s']:.1f} CPU s ({r['wall_s']:.1f} s wall); ratio to "
                f"sensor=ideal {rate / (ideal_cpu['simulated_s'] / ideal_cpu['cpu_s']):.2f}",
            )
        )
    if args.cpu_only:
        _print(rows)
        return
    for distractors in (False, True):
        r = bench_render(args.frames, distractors)
        what = "scene.render 346x260, 2 hands + 2 forearms + background" + (
            " + 2 distractors" if distractors else ""
        )
        rows.append(
            (
                what,
                f"{r['render_fps']:.0f} frames/s",
                f"rasterize alone {r['raster_fps']:.0f} frames/s, "
                f"geometry {r['geometry_fps']:.0f} frames/s, {int(r['faces'])} faces",
            )
        )
    p_davis = bench_pipeline(args.seconds, "davis346")
    p = bench_pipeline(args.seconds, "ideal")
    rows.append(
        (
            "pipeline: palm_wave end to end, sensor=davis346 nominal (1 core)",
            f"{p_davis['sim_s_per_wall_s']:.3f} sim s / wall s",
            f"{p_davis['events']:.0f} events; esim {p_davis['esim_s']:.2f} s vs {p['esim_s']:.2f} s ideal; "
            f"wall ratio to sensor=ideal {p['wall_s'] / p_davis['wall_s']:.2f}",
        )
    )
    rows.append(
        (
            "pipeline: ESIM inside simulate_sequence (1 core)",
            f"{p['esim_events_per_s'] / 1e6:.2f} M events/s",
            f"{p['esim_frames_per_s']:.0f} frames/s; ratio to the 4 M ev/s plain-numba reference "
            f"{p['esim_events_per_s'] / 4e6:.2f}",
        )
    )
    rows.append(
        (
            "pipeline: palm_wave end to end (1 core)",
            f"{p['sim_s_per_wall_s']:.3f} sim s / wall s",
            f"{p['events']:.0f} events, {p['subframes']:.0f} sub-frames, {p['events_per_s']:.0f} events/s; "
            f"time split sampling {p['sampling_s']:.1f} s / render {p['render_s']:.1f} s / "
            f"esim {p['esim_s']:.1f} s of {p['wall_s']:.1f} s",
        )
    )
    if not args.skip_e2e:
        base = bench_end_to_end(args.seconds, "ideal")
        e = bench_end_to_end(args.seconds, "davis346")
        plain = bench_end_to_end(args.seconds, "davis346", "variety.enabled=false")
        for name, r in (("ideal", base), ("davis346", e), ("davis346 variety.enabled=false", plain)):
            rows.append(
                (
                    f"CLI: 2 shards in parallel (joblib, 2 cores), 8 sequences of 8 actions, sensor={name}",
                    f"{r['sim_s_per_wall_s']:.3f} sim s / wall s",
                    f"{r['events']:.0f} events in {r['wall_s']:.1f} s wall = {r['events_per_s']:.0f} ev/s; "
                    f"ratio to sensor=ideal {r['sim_s_per_wall_s'] / base['sim_s_per_wall_s']:.2f}",
                )
            )
        rows.append(
            (
                "projected paper size (3.12e8 events) on 2 cores",
                f"{e['paper_hours']:.1f} h",
                f"goal <= {GOAL_HOURS:.0f} h: ratio {e['paper_hours'] / GOAL_HOURS:.2f} of the budget",
            )
        )
        rows.append(
            (
                f"projected size=paper ({paper_size_seconds():.0f} simulated s) on 2 cores",
                f"{e['paper_size_hours']:.1f} h",
                f"from the simulated s / wall s above; goal <= {GOAL_HOURS:.0f} h: ratio "
                f"{e['paper_size_hours'] / GOAL_HOURS:.2f}",
            )
        )
    _print(rows)


def _print(rows: list[tuple[str, str, str]]) -> None:
    width = max(len(r[0]) for r in rows)
    print(f"{'what'.ljust(width)} | {'rate':<22} | notes")
    print("-" * (width + 60))
    for what, rate, notes in rows:
        print(f"{what.ljust(width)} | {rate:<22} | {notes}", flush=True)


if __name__ == "__main__":
    main()
