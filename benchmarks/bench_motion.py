"""Motion sampling speed: MotionSequence.sample of 1 s at 1 kHz (goal: well under 50 ms), and build time.

Run: ``.venv/bin/python benchmarks/bench_motion.py``
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
import torch

from ev2hands.synth.motion.actions import ACTIONS, make_action
from ev2hands.synth.motion.interhand import interhand_sequences
from ev2hands.synth.motion.subjects import make_subjects

FIXTURES = os.path.join(os.path.dirname(__file__), "..", "tests", "synth", "fixtures")
GOAL_MS = 50.0


def _best(fn, repeats: int = 7) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * min(times)


def main() -> None:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"CPU: {cpu}; torch threads: {torch.get_num_threads()}; numpy {np.__version__}")
    subject = make_subjects("train", 1)[0]
    print(f"{'what':34s} {'build ms':>9s} {'sample 1 s @1 kHz ms':>21s} {'goal/actual':>12s}")
    for name in ACTIONS:
        start = time.perf_counter()
        seq = make_action(name, 10.0, subject, seed=0)
        build = 1e3 * (time.perf_counter() - start)
        t = np.arange(1001, dtype=np.int64) * 1000
        ms = _best(lambda seq=seq, t=t: seq.sample(t))
        print(f"{'action ' + name:34s} {build:9.1f} {ms:21.2f} {GOAL_MS / ms:11.1f}x")
    seq = interhand_sequences(
        os.path.join(FIXTURES, "InterHand2.6M_test_MANO_NeuralAnnot.json"),
        os.path.join(FIXTURES, "InterHand2.6M_test_camera.json"),
        0,
        "400002",
    )[0]
    t = np.arange(1001, dtype=np.int64) * 1000
    ms = _best(lambda: seq.sample(t))
    print(f"{'interhand fixture (5 fps keys)':34s} {'-':>9s} {ms:21.2f} {GOAL_MS / ms:11.1f}x")


if __name__ == "__main__":
    main()
