"""The numba point kernels' thread splitting (the kernels' results are tested in test_pointnet2.py)."""

from __future__ import annotations

import multiprocessing as mp
import os

import pytest
import torch

from ev2hands.model import pointnet2
from ev2hands.model._point_kernels import run_split
from ev2hands.model.pointnet2 import farthest_point_sample


def test_run_split_covers_every_row_once() -> None:
    for total, workers, min_rows in [(10, 3, 1), (5, 8, 1), (100, 2, 64), (0, 2, 1), (7, 1, 1)]:
        seen: list[int] = []
        run_split(lambda r0, r1, seen=seen: seen.extend(range(r0, r1)), total, workers, min_rows)
        assert sorted(seen) == list(range(total))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_kernels_run_in_a_forked_child_after_the_parent_used_its_threads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(pointnet2, "NUMBA_POINT_OPS", True)
    torch.set_num_threads(2)
    gen = torch.Generator().manual_seed(9)
    xyz = torch.rand(4, 800, 3, generator=gen)
    expected = farthest_point_sample(xyz, 200)  # two clouds per worker: the parent's thread pool now exists
    with mp.get_context("fork").Pool(1) as pool:
        got = pool.apply_async(farthest_point_sample, (xyz, 200)).get(timeout=60)
    assert torch.equal(got, expected)
