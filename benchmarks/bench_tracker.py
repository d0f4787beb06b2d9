"""Tracker speed (windows/s, real-time factor, latency, share of each stage) and presence false positives.

Run: ``.venv/bin/python benchmarks/bench_tracker.py [--seconds 0.2] [--sizes null small paper] [--batch 64]
[--device cpu]`` and ``... --real [--ckpt CKPT]`` for the presence false-positive rate on the recordings of
``../shared/real_events`` (no hands in any of them).

Throughput: a synthetic stream (two moving blobs + background, 3,000 events/ms on 346×260) written as an
``.h5`` file is tracked end to end with ``track_recording`` (lazy reading, 2 ms windows every 1 ms with the
Ev2Hands-R rule, EC of 2048 points, network, 1€ smoothing, hand model for the meshes of every 10th step,
``predictions.npz`` + CSV + GLB written). Networks are untrained ``Ev2HandsNet`` of each size (speed does
not depend on the weights); ``null`` is a constant-output stand-in, i.e. the tracker's own cost. Baseline,
same process and stream: the unbatched per-window pipeline (``batch_size=1``, what a naive loop over
windows does). Latency of a live pipeline = the time to collect a
batch (``(B-1)·stride``) plus the time to process it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _machine import cpu_model, load_average

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real_events"


def synthetic_stream(seconds: float, rate_per_ms: int = 3000, seed: int = 0):
    from ev2hands.events.stream import EventStream

    rng = np.random.default_rng(seed)
    n = int(seconds * 1000 * rate_per_ms)
    t = np.sort(rng.integers(0, int(seconds * 1e6), n)).astype(np.int64)
    phase = 2 * np.pi * t / 1e6
    blob = rng.random(n) < 0.8
    side = rng.random(n) < 0.5
    cx = np.where(side, 120, 226) + 40 * np.sin(phase)
    x = np.where(blob, cx + rng.normal(0, 15, n), rng.uniform(0, 346, n))
    y = np.where(blob, 130 + rng.normal(0, 20, n), rng.uniform(0, 260, n))
    x = np.clip(x, 0, 345).astype(np.uint16)
    y = np.clip(y, 0, 259).astype(np.uint16)
    p = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8)
    return EventStream.from_arrays(x, y, t, p, width=346, height=260)


def null_net():
    """A stand-in with the network's output contract and ~zero cost: measures the tracker without a net."""
    import torch

    class NullNet(torch.nn.Module):
        in_channels = 5

        def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
            B = points.shape[0]
            transl = (
                torch.zeros(B, 2, 3) + torch.tensor([0.0, 0.0, 0.5]) + points[:, :1, :3].mean(1)[:, None] * 0
            )
            return {
                "global_orient": torch.zeros(B, 2, 3), "hand_pose": torch.zeros(B, 2, 6),
                "betas": torch.zeros(B, 2, 10), "transl": transl, "presence_logit": torch.full((B, 2), 3.0),
                "joints": transl[:, :, None, :].expand(B, 2, 21, 3).clone(),
                "vertices": transl[:, :, None, :].expand(B, 2, 778, 3).clone(),
                "seg_logits": torch.zeros(B, points.shape[1], 4),
            }  # fmt: skip

    return NullNet()


def make_tracker(size: str, batch: int, device: str, seed: int = 0):
    import torch

    from ev2hands.model import build_network
    from ev2hands.predict import Tracker

    torch.manual_seed(seed)
    net = null_net() if size == "null" else build_network({"name": "ev2hands", "size": size})
    rep = {"name": "ec", "num_points": 2048, "counts": "raw"}
    return Tracker(net, rep, batch_size=batch, device=device)


def throughput(size: str, path: Path, batch: int, device: str, out: Path) -> dict:
    from ev2hands.predict import track_recording

    tr = make_tracker(size, batch, device)
    res = track_recording(
        path, output_dir=out, tracker=tr, table="csv", meshes="glb", mesh_every=10, video=None, progress=False
    )
    total = sum(res.timings.values())
    per_batch = res.wall_s / max(res.num_steps / batch, 1)
    return {
        "size": size,
        "batch": batch,
        "windows": res.num_steps,
        "wall_s": res.wall_s,
        "windows_per_s": res.windows_per_s,
        "realtime_factor": res.realtime_factor,
        "ms_per_window": 1e3 * res.wall_s / max(res.num_steps, 1),
        "latency_ms": (batch - 1) * tr.stride_us / 1e3 + 1e3 * per_batch,
        "shares": {k: v / total for k, v in res.timings.items()},
    }


def real_false_positives(ckpt: str | None, device: str, batch: int, out: Path) -> list[dict]:
    from ev2hands.predict import Tracker, track_recording

    tracker_kw = {"batch_size": batch}
    rows = []
    for rec in sorted(p for p in REAL.glob("*/*") if p.suffix in (".aedat4", ".raw")):
        if ckpt:
            tr = Tracker.from_checkpoint(ckpt, map_location=device, **tracker_kw)
        else:
            tr = make_tracker("small", batch, device, seed=0)
        res = track_recording(rec, output_dir=out / rec.parent.name, tracker=tr, video=None, progress=False)
        pred = np.load(res.predictions)
        valid, present = pred["valid"], pred["present"]
        rows.append(
            {
                "recording": rec.parent.name,
                "steps": len(valid),
                "valid": int(valid.sum()),
                "any_hand_pct": 100.0 * float(present[valid].any(1).mean()) if valid.any() else float("nan"),
                "left_pct": 100.0 * float(present[valid, 0].mean()) if valid.any() else float("nan"),
                "right_pct": 100.0 * float(present[valid, 1].mean()) if valid.any() else float("nan"),
                "windows_per_s": res.windows_per_s,
                "dropped_events": res.num_dropped_events,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=0.2, help="recording length (s) per measurement")
    parser.add_argument("--sizes", nargs="+", default=["null", "small", "paper"], help="null: no network")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument(
        "--baseline-seconds", type=float, default=0.03, help="length for the batch_size=1 run"
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument(
        "--real", action="store_true", help="presence false positives on ../shared/real_events"
    )
    parser.add_argument("--ckpt", default=None, help="checkpoint for --real (default: untrained small net)")
    args = parser.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores, torch threads {torch.get_num_threads()}")
    if args.device.startswith("cuda"):
        print(f"GPU: {torch.cuda.get_device_name(0)}")
    print(f"load average at start: {load_average()}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.real:
            if not REAL.is_dir():
                print(f"{REAL} is absent: nothing to measure")
                return 0
            label = args.ckpt or "UNTRAINED small Ev2HandsNet (seed 0): presence logits of random weights"
            print(f"network: {label}")
            rows = real_false_positives(args.ckpt, args.device, args.batch, tmp)
            steps = sum(r["valid"] for r in rows)
            fp = sum(r["any_hand_pct"] * r["valid"] for r in rows) / max(steps, 1)
            print(f"all recordings: {steps} valid steps, a hand wrongly present in {fp:.1f}% of them")
            print(f"load average at end: {load_average()}")
            return 0
        from ev2hands.events.readers import write_events

        results = []
        path = tmp / "synthetic.h5"
        write_events(path, synthetic_stream(args.seconds))
        base_path = tmp / "baseline.h5"
        write_events(base_path, synthetic_stream(args.baseline_seconds))
        throughput("null", base_path, 4, args.device, tmp / "warmup")  # numba kernels, hand model, torch init
        for size in args.sizes:
            t0 = time.perf_counter()
            r = throughput(size, path, args.batch, args.device, tmp / f"out_{size}")
            b = throughput(size, base_path, 1, args.device, tmp / f"base_{size}")
            r["baseline_windows_per_s"] = b["windows_per_s"]
            r["baseline_latency_ms"] = b["latency_ms"]
            results.append(r)
            shares = ", ".join(f"{k} {v:.1%}" for k, v in r["shares"].items())
            print(
                f"{size:>5}: {r['windows']} windows in {r['wall_s']:.1f} s = "
                f"{r['windows_per_s']:.2f} windows/s "
                f"(real-time factor {r['realtime_factor']:.4f}; goal 1000 windows/s = 1.0), "
                f"{r['ms_per_window']:.1f} ms/window, "
                f"latency {r['latency_ms']:.0f} ms at batch {args.batch}; "
                f"baseline batch 1: {b['windows_per_s']:.2f} windows/s, latency {b['latency_ms']:.0f} ms "
                f"(batched/baseline {r['windows_per_s'] / max(b['windows_per_s'], 1e-9):.2f}x) "
                f"[{time.perf_counter() - t0:.0f} s]"
            )
            print(f"       stages: {shares}")
        print(f"load average at end: {load_average()}")
        print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
