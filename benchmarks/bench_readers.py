"""Decoding speed of the event readers (events/s), single process.

Run: ``.venv/bin/python benchmarks/bench_readers.py`` (uses ../shared/real_events when present, plus
synthetic npy/npz/h5/txt files written to a temp folder).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from ev2hands.events import EventStream, iter_event_chunks, read_events
from ev2hands.events.readers import write_events

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real_events"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _time(fn, repeats: int = 5) -> float:
    fn()  # warm-up (numba compilation, page cache)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    print(f"CPU: {_cpu()}; threads: {os.cpu_count()}; best of 5 runs after a warm-up")
    print(f"{'what':58s} {'events':>10s} {'seconds':>9s} {'M events/s':>11s}")
    rows = []
    for name in (
        "prophesee_gen4_evt3_driving/evt3_sample.raw",
        "davis346_newtons_cradle/demo-01.aedat4",
        "dvxplorer_person/sample.aedat4",
    ):
        path = REAL / name
        if not path.exists():
            continue
        n = len(read_events(path))
        rows.append((f"read_events {name}", n, _time(lambda p=path: read_events(p))))
        rows.append(
            (f"iter_event_chunks(chunk_us=2000) {name.split('/')[0]}", n,
             _time(lambda p=path: sum(len(c) for c in iter_event_chunks(p, chunk_us=2000))))
        )  # fmt: skip
        if path.suffix == ".aedat4":
            rows.append((f"  same, validate=False {name.split('/')[0]}", n,
                         _time(lambda p=path: read_events(p, validate=False))))  # fmt: skip
    rng = np.random.default_rng(0)
    n = 2_000_000
    stream = EventStream.from_arrays(
        rng.integers(0, 346, n), rng.integers(0, 260, n), np.sort(rng.integers(0, 10**7, n)),
        rng.choice([-1, 1], n), 346, 260,
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for ext in ("npy", "npz", "h5"):
            path = Path(tmp) / f"ev.{ext}"
            write_events(path, stream)
            kw = {"width": 346, "height": 260} if ext == "npy" else {}
            rows.append((f"read_events synthetic .{ext}", n, _time(lambda p=path, k=kw: read_events(p, **k))))
        small = stream[:200_000]
        path = Path(tmp) / "ev.txt"
        write_events(path, small)
        rows.append(("read_events synthetic .txt", len(small), _time(lambda: read_events(path), repeats=2)))
    for what, count, seconds in rows:
        print(f"{what:58s} {count:10d} {seconds:9.4f} {count / seconds / 1e6:11.1f}")


if __name__ == "__main__":
    main()
