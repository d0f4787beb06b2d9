"""Tracker speed (windows/s, real-time factor, latency, share of each stage) and presence false positives.

Run: ``.venv/bin/python benchmarks/bench_tracker.py [--seconds 0.2] [--sizes null small paper] [--batch 64]
[--device cpu]`` and ``... --real [--ckpt CKPT]`` for the shared real recordings
(``$EV2HANDS_REAL_EVENTS_DIR``, default ``../shared/real_events``; skipped with a message when absent;
either mode with ``--tta mirror``: the mirror test-time augmentation; ``--real --counts normalized`` feeds
the event cloud's P/N channels normalised whatever the network trained on, a diagnostic of the count cue):
four without hands and the EDAT24 DAVIS240C one-hand recording (read with ``flip_y=True``). Per
recording: the share of valid steps with at least one hand present and with both present, the label-free
density lift of the present hands' boxes and the constant median-pose prediction's
(``ev2hands.predict.agreement``), the wild share, and the median share of a valid window's points that the
segmentation labels background (what the network makes of the events, whatever presence says). ``--ckpt``
defaults to the shipped pretrained model (``ev2hands.pretrained_checkpoint()``), else an untrained net.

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

REAL = Path(
    os.environ.get(
        "EV2HANDS_REAL_EVENTS_DIR", Path(__file__).resolve().parents[1].parent / "shared" / "real_events"
    )
)
#: The shared real recordings: (folder, file, reader options, hands in view).
REAL_RECORDINGS = (
    ("davis346_newtons_cradle", "demo-01.aedat4", {}, 0),
    ("davis346_traffic", "sample.aedat4", {}, 0),
    ("dvxplorer_person", "sample.aedat4", {}, 0),
    ("prophesee_gen4_evt3_driving", "evt3_sample.raw", {}, 0),
    ("edat24_place_davis240c", "place_example_events.npy", {"flip_y": True}, 1),
)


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


def make_tracker(size: str, batch: int, device: str, seed: int = 0, tta: str = "none"):
    import torch

    from ev2hands.model import build_network
    from ev2hands.predict import Tracker

    torch.manual_seed(seed)
    net = null_net() if size == "null" else build_network({"name": "ev2hands", "size": size})
    rep = {"name": "ec", "num_points": 2048, "counts": "raw"}
    return Tracker(net, rep, batch_size=batch, device=device, tta="none" if size == "null" else tta)


def throughput(size: str, path: Path, batch: int, device: str, out: Path, tta: str = "none") -> dict:
    from ev2hands.predict import track_recording

    tr = make_tracker(size, batch, device, tta=tta)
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


#: Table columns of the agreement figures: (column, ``TrackOutputs.agreement`` key).
AGREEMENT_COLUMNS = (
    ("lift", "lift_mean"),
    ("constant_lift", "constant_lift_mean"),
    ("lift_vs_constant", "lift_vs_constant"),
    ("wild_pct", "wild_pct"),
)


def _or_nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _pct(mask: np.ndarray, valid: np.ndarray) -> float:
    return 100.0 * float(mask[valid].mean()) if valid.any() else float("nan")


class SegmentationShare:
    """Wraps the tracker's network and keeps, per valid window, the share of its points the segmentation calls
    background (class 0): what the network makes of the events, hand or not, whatever presence says."""

    def __init__(self, net):
        self.net, self.in_channels, self.shares = net, getattr(net, "in_channels", None), []

    def __call__(self, points):
        out = self.net(points)
        if "seg_logits" in out:
            self.shares.append((out["seg_logits"].argmax(-1) == 0).float().mean(1).cpu().numpy())
        return out

    def median(self) -> float:
        return float(np.median(np.concatenate(self.shares))) if self.shares else float("nan")


def real_recordings(
    ckpt: str | None, device: str, batch: int, out: Path, tta: str = "none", counts: str | None = None
) -> list[dict]:
    """Track each shared real recording; presence shares, agreement and speed per recording.

    ``counts`` overrides the event cloud's P/N channels (``"raw"``/``"normalized"``) whatever the network
    was trained on: a diagnostic of what the network makes of the same windows without the count cue."""
    from ev2hands.predict import Tracker, track_recording

    rows = []
    for folder, name, read_options, hands in REAL_RECORDINGS:
        rec = REAL / folder / name
        if not rec.is_file():
            print(f"{rec}: absent, skipped", flush=True)
            continue
        if ckpt:
            tr = Tracker.from_checkpoint(ckpt, map_location=device, batch_size=batch, tta=tta)
        else:
            tr = make_tracker("small", batch, device, seed=0, tta=tta)
        if counts is not None:
            tr.counts = counts
        seg = tr.net = SegmentationShare(tr.net)
        res = track_recording(
            rec, output_dir=out / folder, tracker=tr, video=None, progress=False, read_options=read_options
        )
        pred = np.load(res.predictions)
        valid, present = pred["valid"], pred["present"]
        a = res.agreement
        rows.append(
            {
                "recording": folder,
                "hands": hands,
                "steps": res.num_steps,
                "valid": int(valid.sum()),
                "any_hand_pct": _pct(present.any(1), valid),
                "both_hands_pct": _pct(present.all(1), valid),
                **{key: _or_nan(a.get(name)) for key, name in AGREEMENT_COLUMNS},
                "background_share": seg.median(),
                "windows_per_s": res.windows_per_s,
                "dropped_events": res.num_dropped_events,
                "intrinsics": res.intrinsics,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _ratio(value: float) -> str:
    return f"{value:.2f}x" if np.isfinite(value) else "– (constant 0)"


def real_table(rows: list[dict]) -> str:
    """The rows as a Markdown table (docs/benchmarks.md)."""
    lines = [
        "| recording | hands | valid steps | ≥ 1 hand present | both present | lift | constant lift | "
        "lift / constant | wild | background share | windows/s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['recording']} | {r['hands']} | {r['valid']:,} | {r['any_hand_pct']:.1f} % | "
            f"{r['both_hands_pct']:.1f} % | {r['lift']:.2f} | {r['constant_lift']:.2f} | "
            f"{_ratio(r['lift_vs_constant'])} | {r['wild_pct']:.1f} % | {r['background_share']:.2f} | "
            f"{r['windows_per_s']:.0f} |"
        )
    free = [r for r in rows if r["hands"] == 0]
    steps = sum(r["valid"] for r in free)
    if steps:
        fp = sum(r["any_hand_pct"] * r["valid"] for r in free) / steps
        lines.append(f"\nhand-free recordings: a hand present in {fp:.1f} % of all {steps:,} valid steps")
    return "\n".join(lines)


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
        "--real", action="store_true", help="presence and agreement on the shared real recordings"
    )
    parser.add_argument(
        "--tta", default="none", choices=["none", "mirror"], help="mirror test-time augmentation (not null)"
    )
    parser.add_argument(
        "--counts",
        default=None,
        choices=["raw", "normalized"],
        help="--real diagnostic: feed the event cloud's P/N as these, not as the network was trained",
    )
    parser.add_argument(
        "--ckpt",
        default=None,
        help="checkpoint for --real (default: the shipped model, else an untrained net)",
    )
    args = parser.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores, torch threads {torch.get_num_threads()}")
    if args.device.startswith("cuda"):
        print(f"GPU: {torch.cuda.get_device_name(0)}")
    print(f"load average at start: {load_average()}, tta: {args.tta}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.real:
            if not REAL.is_dir():
                print(f"{REAL} is absent: nothing to measure")
                return 0
            ckpt = args.ckpt
            if ckpt is None:
                from ev2hands import pretrained_checkpoint

                try:
                    ckpt = str(pretrained_checkpoint())
                except FileNotFoundError as err:
                    print(err)
            if ckpt:
                from ev2hands.pretrained import checkpoint_label

                label = checkpoint_label(ckpt)
            else:
                label = "UNTRAINED small Ev2HandsNet (seed 0): presence logits of random weights"
            print(f"network: {label}")
            if args.counts:
                print(f"event-cloud counts forced to {args.counts!r} (diagnostic)")
            rows = real_recordings(ckpt, args.device, args.batch, tmp, args.tta, args.counts)
            print(real_table(rows))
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
            r = throughput(size, path, args.batch, args.device, tmp / f"out_{size}", args.tta)
            b = throughput(size, base_path, 1, args.device, tmp / f"base_{size}", args.tta)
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
