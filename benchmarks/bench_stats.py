"""Benchmark of ``ev2hands.events.stats.event_statistics`` (goal: about a million events in a few seconds).

    .venv/bin/python benchmarks/bench_stats.py [--events 1000000] [--repeats 3]

Times the full statistics on uniform random events over a DAVIS346 sensor (1 s) and, if present, on the
real DAVIS346 Newton's-cradle recording; best of N, one core (numpy only).
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np

from _machine import cpu_model, load_average, median_seconds  # same folder (run as a script)

REAL = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "real_events"
    / "davis346_newtons_cradle"
    / "demo-01.aedat4"
)


def _best(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    return median_seconds(fn, repeats, warmup=0)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--events", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from ev2hands.events import EventStream, read_events
    from ev2hands.events.stats import event_statistics

    print(
        f"CPU: {cpu_model()}, cores: {os.cpu_count()}, load {load_average()}, "
        f"python {platform.python_version()}"
    )
    rng = np.random.default_rng(0)
    n = args.events
    t = np.sort(rng.integers(0, 1_000_000, n))
    stream = EventStream.from_arrays(
        rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.choice([-1, 1], n), 346, 260
    )
    rows = [("uniform random events, 346x260, 1 s", n, _best(lambda: event_statistics(stream), args.repeats))]
    if REAL.is_file():
        real = read_events(REAL, relative_time=True)
        rows.append(
            (
                "DAVIS346 Newton's cradle (real)",
                len(real),
                _best(lambda: event_statistics(real), args.repeats),
            )
        )
    print(f"{'what':40s} {'events':>10s} {'s':>7s} {'M events/s':>11s}")
    for what, count, seconds in rows:
        print(f"{what:40s} {count:10d} {seconds:7.2f} {count / seconds / 1e6:11.2f}")


if __name__ == "__main__":
    main()
