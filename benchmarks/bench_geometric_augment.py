"""Cost of the geometric augmentation per training item (camera rotation / mirror of events and GT), and,
given a generated dataset, how well the projected GT encloses the hand events with and without it.

Run: ``.venv/bin/python benchmarks/bench_geometric_augment.py [DATASET_DIR]`` (e.g. a ``size=tiny`` set).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from _machine import cpu_model, load_average, median_seconds  # same folder (run as a script)
from ev2hands.data.geometric_targets import hand_param_spaces, transform_targets
from ev2hands.events.geometric import GeometricAugmentation, warp_events
from ev2hands.events.stream import EventStream

WIDTH, HEIGHT = 346, 260
FOCAL = 130.0 / np.tan(np.deg2rad(15.0))
K = np.array([[FOCAL, 0.0, 173.0], [0.0, FOCAL, 130.0], [0.0, 0.0, 1.0]])
OPTIONS = {"rotate_deg": 180.0, "tilt_deg": 10.0, "mirror_prob": 0.5}


def _cost_rows() -> list[tuple[str, str]]:
    rng = np.random.default_rng(0)
    rows = []
    aug = GeometricAugmentation(**OPTIONS)
    spaces = hand_param_spaces({"name": "standin-v1", "num_pca_comps": 6})
    hands = {
        "global_orient": rng.normal(size=(2, 3)), "hand_pose": rng.normal(size=(2, 6)),
        "betas": rng.normal(size=(2, 10)), "transl": rng.normal(size=(2, 3)),
        "joints": rng.normal(size=(2, 21, 3)),
    }  # fmt: skip
    present = np.array([True, True])
    for n in (2048, 100_000):
        events = EventStream(
            rng.integers(0, WIDTH, n).astype(np.uint16), rng.integers(0, HEIGHT, n).astype(np.uint16),
            np.sort(rng.integers(0, 2000, n)).astype(np.int64), np.ones(n, np.int8), WIDTH, HEIGHT,
            rng.integers(0, 4, n).astype(np.uint8),
        )  # fmt: skip

        seeds = iter(range(10**9))

        def step(events: EventStream = events, seeds: Iterator[int] = seeds) -> None:
            transform = aug.sample(np.random.default_rng(next(seeds)))
            warp_events(events, K, transform)
            transform_targets(hands, present, transform, spaces)

        median, best = median_seconds(step, repeats=300 if n < 10_000 else 30)
        rows.append(
            (f"draw + warp {n:,} events + move GT", f"{median * 1e6:,.0f} µs (min {best * 1e6:,.0f})")
        )
    return rows


def _enclosure_rows(root: Path) -> list[tuple[str, str]]:
    """Share of the hand-labelled raw points inside the margin-padded box of their hand's projected joints."""
    from ev2hands.data import SyntheticEventsDataset
    from ev2hands.events.augment import EventAugmentation

    rows = []
    for margin in (5.0, 10.0):
        for name, augment in (("without", None), ("with", EventAugmentation(**OPTIONS))):
            ds = SyntheticEventsDataset(
                root, "train", representation="raw", window="count", count=2048, num_points=2048,
                augment=augment, train=True, show_progress=False,
            )  # fmt: skip
            inside = total = 0
            for epoch in range(3):
                for i in np.linspace(0, len(ds) - 1, 150).astype(int):
                    item = ds[(epoch, int(i))]
                    pts, labels = item["events"].numpy(), item["point_labels"].numpy()
                    u, v = (
                        (pts[:, 0] + 1) * ds.shards[0].width / 2 + 0.5,
                        (pts[:, 1] + 1) * ds.shards[0].height / 2 + 0.5,
                    )
                    for h in np.flatnonzero(item["present"].numpy()):
                        box = item["joints_2d"][h].numpy()
                        lo, hi = box.min(0) - margin, box.max(0) + margin
                        mine = labels == h + 1
                        inside += int(
                            np.sum(mine & (u >= lo[0]) & (u <= hi[0]) & (v >= lo[1]) & (v <= hi[1]))
                        )
                        total += int(mine.sum())
            rows.append(
                (f"hand points in GT box ± {margin:g} px, {name} augmentation", f"{inside / total:.4f}")
            )
    return rows


def main() -> None:
    torch.set_num_threads(1)
    rows = _cost_rows()
    if len(sys.argv) > 1:
        rows += _enclosure_rows(Path(sys.argv[1]))
    print(f"CPU: {cpu_model()}, load average {load_average()}")
    for name, value in rows:
        print(f"| {name} | {value} |")


if __name__ == "__main__":
    main()
