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


def _randomize_bn(module: torch.nn.Module) -> None:
    gen = torch.Generator().manual_seed(7)
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
            m.bias.data.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)


@pytest.mark.parametrize("with_fine", [True, False], ids=["points1", "no_points1"])
def test_fused_feature_propagation_blocks_equal_plain(with_fine: bool) -> None:
    torch.manual_seed(0)
    in1 = 24 if with_fine else 0
    fp = layers.FeaturePropagation(in1, 40, (32, 48))
    _randomize_bn(fp)
    fp.eval()
    gen = torch.Generator().manual_seed(1)
    batch, num, coarse = 3, 4000, 200
    assert batch * num > 2 * layers.ROW_BLOCK_ELEMENTS // 48  # several blocks of fine points
    xyz1 = torch.rand(batch, num, 3, generator=gen) * 2 - 1
    xyz2 = xyz1[:, :coarse].clone()
    points1 = torch.randn(batch, num, in1, generator=gen) if with_fine else None
    points2 = torch.randn(batch, coarse, 40, generator=gen)
    with torch.no_grad():
        fused = fp(xyz1, xyz2, points1, points2, fused=True)
        plain = fp(xyz1, xyz2, points1, points2, fused=False)
    assert fused.shape == (batch, num, 48)
    torch.testing.assert_close(fused, plain, atol=1e-5, rtol=1e-5)
    assert plain.std() > 0.1


def test_fused_row_blocked_mlps_equal_plain() -> None:
    torch.manual_seed(0)
    shared = layers.SharedMLP(16, (32, 24))
    head = layers.MLPHead(16, [32], 5, final_bn=True)
    for module in (shared, head):
        _randomize_bn(module)
        module.eval()
    x = torch.randn(2, layers.ROW_BLOCK_ELEMENTS // 32 + 1234, 16)  # several row blocks and a partial one
    with torch.no_grad():
        torch.testing.assert_close(shared(x, fused=True), shared(x), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(head(x, fused=True), head(x), atol=1e-5, rtol=1e-5)
