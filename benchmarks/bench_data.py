"""Throughput of ev2hands.data: window-index building and item loading (synthetic shards, real pickles).

Run: ``.venv/bin/python benchmarks/bench_data.py`` (writes a temporary dataset with the test fixture builder).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.data.conftest import ShardSpec, make_real_pickle, write_dataset

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.data.real import RealEventsDataset
from ev2hands.data.synthetic import SyntheticEventsDataset


def _items_per_second(ds, num_items: int, shuffled: bool = False) -> float:
    ds[0]
    idx = np.linspace(0, len(ds) - 1, num_items).astype(int)
    if shuffled:
        idx = np.random.default_rng(0).permutation(len(ds))[:num_items]
    t0 = time.perf_counter()
    for i in idx:
        ds[int(i)]
    return num_items / (time.perf_counter() - t0)


def main() -> None:
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "synthetic"
        # 4 sequences of 0.5 s at 1 M events/s (2000 events per 2 ms window)
        write_dataset(root, {"val": [ShardSpec(num_sequences=4, duration_us=500_000, rate_per_ms=1000)]})
        t0 = time.perf_counter()
        ds = SyntheticEventsDataset(root, "val")
        build = time.perf_counter() - t0
        rate = f"{len(ds) / build:,.0f} windows/s"
        rows.append(("synthetic index build (2M events)", rate, f"{build:.2f} s"))
        for rep in ("ec", "raw", "lnes"):
            ds = SyntheticEventsDataset(root, "val", representation=rep)
            rate = _items_per_second(ds, 300)
            rows.append((f"synthetic item, {rep}, M=2048", f"{rate:,.0f} items/s", ""))
        rate = _items_per_second(SyntheticEventsDataset(root, "val"), 300, shuffled=True)
        rows.append(("synthetic item, ec, shuffled order", f"{rate:,.0f} items/s", ""))
        path = Path(tmp) / "subject_1_event.pickle"
        make_real_pickle(path, num_frames=30, rate_per_ms=1000)
        t0 = time.perf_counter()
        real = RealEventsDataset([path])
        build = time.perf_counter() - t0
        rate = f"{len(real) / build:,.0f} windows/s"
        rows.append(("real load + index (1M events)", rate, f"{build:.2f} s"))
        rows.append(("real item, ec, M=2048", f"{_items_per_second(real, 300):,.0f} items/s", ""))
    print(
        f"CPU: {cpu_model()} (load {load_average()})"
        f"; torch threads: {torch.get_num_threads()}; numpy {np.__version__}"
    )
    print(f"{'what':<38} {'rate':>20} {'time':>8}")
    for what, rate, extra in rows:
        print(f"{what:<38} {rate:>20} {extra:>8}")


if __name__ == "__main__":
    main()
