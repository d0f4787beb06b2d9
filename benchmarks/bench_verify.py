"""Cost of dataset verification on open (issue 10): ``verify="none" | "quick" | "full"`` side by side, and the
per-item checks; plus the shard writer's guarded file object against h5py's own file driver.

Run: ``.venv/bin/python benchmarks/bench_verify.py`` (writes temporary shards with the test fixture builder,
which records the same content summary, size and sha256 as the generator).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.data.conftest import ShardSpec, write_dataset

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.data.synthetic import SyntheticEventsDataset


def _open_seconds(root: Path, verify: str, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        SyntheticEventsDataset(root, "val", verify=verify, show_progress=False)
        best = min(best, time.perf_counter() - t0)
    return best


def _items_per_second(ds: SyntheticEventsDataset, n: int = 300) -> float:
    ds[0]
    idx = np.linspace(0, len(ds) - 1, n).astype(int)
    t0 = time.perf_counter()
    for i in idx:
        ds[int(i)]
    return n / (time.perf_counter() - t0)


def _check_item_us() -> float:
    import timeit

    from ev2hands.data.verify import check_item

    rng = np.random.default_rng(0)
    n = 2048
    x, y = rng.integers(0, 346, n).astype(np.uint16), rng.integers(0, 260, n).astype(np.uint16)
    t, p = np.sort(rng.integers(0, 10**6, n)), rng.choice([-1, 1], n).astype(np.int8)
    label = rng.integers(0, 3, n).astype(np.uint8)
    gt = {k: rng.normal(size=(2, 21, 3)) for k in ("joints", "global_orient", "hand_pose", "betas", "transl")}
    present = np.ones(2, bool)

    def both() -> None:
        check_item("f", x, y, t, p, label, 346, 260, {}, present, 0, 0)
        check_item("f", *([np.zeros(0, np.int64)] * 5), 346, 260, gt, present, 0, 0)

    return min(timeit.repeat(both, number=1000, repeat=5)) * 1e3


def _write_seconds(path: Path, guarded: bool, n: int = 4_000_000) -> float:
    from ev2hands.synth.dataset.writer import _GuardedFile

    rng = np.random.default_rng(0)
    data = np.sort(rng.integers(0, 1 << 40, n))
    t0 = time.perf_counter()
    handle = _GuardedFile(path) if guarded else None
    with h5py.File(handle if guarded else path, "w") as f:
        ds = f.create_dataset(
            "t", shape=(0,), maxshape=(None,), dtype="i8", chunks=(1 << 16,), compression="gzip"
        )
        for i0 in range(0, n, 1 << 18):
            block = data[i0 : i0 + (1 << 18)]
            ds.resize(ds.shape[0] + len(block), axis=0)
            ds[-len(block) :] = block
    if handle is not None:
        handle.close()
    return time.perf_counter() - t0


def main() -> None:
    torch.set_num_threads(1)
    print(f"CPU: {cpu_model()}; load average (1 min): {load_average()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "synthetic"
        # 4 shards × 4 sequences of 0.5 s at 1 M events/s = 8 M events, 2,000 GT rows per shard
        write_dataset(root, {"val": [ShardSpec(num_sequences=4, duration_us=500_000, rate_per_ms=1000, seed=s)
                                     for s in range(4)]})  # fmt: skip
        none = _open_seconds(root, "none")
        print(f"{'open, 8 M events, 4 shards':<34} {'seconds':>8} {'x none':>7}")
        for mode in ("none", "quick", "full"):
            sec = _open_seconds(root, mode)
            print(f"  verify={mode:<25} {sec:8.2f} {sec / none:7.2f}")
        ds = SyntheticEventsDataset(root, "val", show_progress=False)
        rate = _items_per_second(ds)
        print(f"item rate with per-item checks (EC, M=2048): {rate:,.0f} items/s ({1e6 / rate:,.0f} µs/item)")
        print(f"per-item checks alone (2,048 events + one GT row): {_check_item_us():.0f} µs/item")
        a = min(_write_seconds(Path(tmp) / "a.h5", guarded=False) for _ in range(3))
        b = min(_write_seconds(Path(tmp) / "b.h5", guarded=True) for _ in range(3))
        same = (Path(tmp) / "a.h5").read_bytes() == (Path(tmp) / "b.h5").read_bytes()
        print(f"write 4 M int64 (gzip): h5py file driver {a:.2f} s, guarded file object {b:.2f} s "
              f"({b / a:.2f}x), identical bytes: {same}")  # fmt: skip


if __name__ == "__main__":
    main()
