"""The fused grouped MLP's blocks: padded neighbour slots are skipped exactly."""

from __future__ import annotations

import pytest
import torch

from ev2hands.model import layers
from ev2hands.model.layers import SetAbstraction
from ev2hands.model.pointnet2 import ball_query_multi, farthest_point_sample, index_points


def _padded_rows(lengths: list[int], nsample: int, seed: int = 0) -> torch.Tensor:
    """Rows of ``nsample`` distinct indices whose slots after ``length`` repeat slot 0 (a ball query's)."""
    gen = torch.Generator().manual_seed(seed)
    rows = []
    for length in lengths:
        row = torch.randperm(1000, generator=gen)[:nsample]
        row[length:] = row[0]
        rows.append(row)
    return torch.stack(rows)


def test_row_blocks_cover_every_row_once_with_enough_slots() -> None:
    nsample = 64
    lengths = [1, 64, 9, 16, 17, 3, 64, 40, 8, 33] * 30
    flat_idx = _padded_rows(lengths, nsample)
    blocks = layers._row_blocks(flat_idx, torch.device("cpu"))
    seen: list[int] = []
    skipped = 0
    for order, k, s0, s1 in blocks:
        rows = list(range(s0, s1)) if order is None else order[s0:s1].tolist()
        assert 1 <= k <= nsample and (k % layers.SLOT_QUANTUM == 0 or k == nsample)
        assert (s1 - s0) * k <= max(layers.GROUP_BLOCK_ROWS, k)
        for r in rows:
            assert k >= lengths[r], (r, k, lengths[r])  # every non-padding slot is inside the block
        seen.extend(rows)
        skipped += (s1 - s0) * (nsample - k)
    assert sorted(seen) == list(range(len(lengths)))
    assert skipped > 0.4 * len(lengths) * nsample  # short rows really run on fewer slots


def test_row_blocks_full_rows_and_small_nsample_use_every_slot() -> None:
    full = _padded_rows([32] * 50, 32)
    short = _padded_rows([1, 2, 3] * 20, layers.SLOT_QUANTUM)
    for flat_idx in (full, short):
        blocks = layers._row_blocks(flat_idx, torch.device("cpu"))
        assert all(order is None and k == flat_idx.shape[1] for order, k, _, _ in blocks)


def test_row_blocks_trailing_distinct_slot_counts_even_after_a_repeat() -> None:
    # A repeat of slot 0 in the middle does not end the row: the length runs to the last distinct slot.
    row = torch.arange(32)
    row[5:20] = row[0]
    blocks = layers._row_blocks(row[None], torch.device("cpu"))
    assert blocks[0][1] == 32


@pytest.mark.parametrize("narrow", [True, False], ids=["raw_gather", "per_point_first_layer"])
def test_fused_set_abstraction_equals_plain_on_a_sparse_cloud(narrow: bool) -> None:
    torch.manual_seed(0)
    chans = 2 if narrow else 40
    sa = SetAbstraction(64, (0.1, 0.3, 0.6), (16, 32, 64), chans, ((32, 32, 48), (32, 48), (64,)))
    for m in sa.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 2.0)
    sa.eval()
    gen = torch.Generator().manual_seed(3)
    xyz = torch.rand(3, 400, 3, generator=gen) * 2 - 1
    feats = torch.randn(3, 400, chans, generator=gen)
    new_xyz = index_points(xyz, farthest_point_sample(xyz, 64))
    groups = ball_query_multi(xyz, new_xyz, sa.specs())
    padded = [(g[..., 1:] == g[..., :1]).float().mean().item() for g in groups]
    assert min(padded) > 0.2  # the balls are far from full: the skipping is exercised
    with torch.no_grad():
        fused = sa(xyz, feats, new_xyz, groups, fused=True)
        plain = sa(xyz, feats, new_xyz, groups, fused=False)
    torch.testing.assert_close(fused, plain, atol=1e-5, rtol=1e-5)
