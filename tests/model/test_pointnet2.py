"""PointNet++ ops: the fast versions (numba kernels and blocked torch ops) equal the straightforward
references exactly."""

from __future__ import annotations

import pytest
import torch

from ev2hands.model import pointnet2
from ev2hands.model.pointnet2 import (
    ball_query,
    ball_query_multi,
    farthest_point_sample,
    index_points,
    interpolation_weights,
    square_distance,
    three_interpolate,
    three_nn,
)
from ev2hands.model.reference import (
    reference_ball_query,
    reference_farthest_point_sample,
    reference_index_points,
    reference_three_nn,
)


@pytest.fixture(autouse=True, params=["numba", "torch"])
def point_ops(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test runs on both CPU backends: the numba kernels and the blocked torch ops (CUDA's)."""
    monkeypatch.setattr(pointnet2, "NUMBA_POINT_OPS", request.param == "numba")
    return request.param


def _cloud(batch: int, num: int, seed: int = 0, duplicates: bool = True) -> torch.Tensor:
    """Points in [-1, 1]³ on a thin slab (like x', y', t' of an event window), with exact duplicates."""
    gen = torch.Generator().manual_seed(seed)
    xyz = torch.rand(batch, num, 3, generator=gen) * 2 - 1
    xyz[..., 2] *= 0.3
    if duplicates:  # EC clouds are resampled with replacement
        q = num // 4
        xyz[:, q : 2 * q] = xyz[:, :q]
    return xyz


@pytest.mark.parametrize(("batch", "num", "npoint"), [(1, 512, 128), (3, 700, 256), (2, 256, 256)])
def test_fps_equals_python_loop(batch: int, num: int, npoint: int) -> None:
    xyz = _cloud(batch, num)
    fast = farthest_point_sample(xyz, npoint)
    ref = reference_farthest_point_sample(xyz, npoint)
    assert fast.dtype == torch.long and fast.shape == (batch, npoint)
    assert torch.equal(fast, ref)
    assert (fast[:, 0] == 0).all()  # deterministic start
    # Distinct picks while distinct points remain (duplicates have distance 0).
    assert all(len(set(row.tolist())) == npoint for row in fast) or npoint == num


def test_fps_prefix_and_batch_independence() -> None:
    xyz = _cloud(4, 600, seed=1)
    big = farthest_point_sample(xyz, 300)
    assert torch.equal(farthest_point_sample(xyz, 50), big[:, :50])
    for b in range(4):  # each cloud sampled alone gives the same indices
        assert torch.equal(farthest_point_sample(xyz[b : b + 1], 300)[0], big[b])


def test_fps_picks_farthest_first() -> None:
    xyz = torch.tensor([[[0.0, 0, 0], [0.1, 0, 0], [1.0, 0, 0], [0.5, 0, 0]]])
    assert farthest_point_sample(xyz, 4).tolist() == [[0, 2, 3, 1]]


def test_fps_bad_input() -> None:
    with pytest.raises(ValueError, match="npoint"):
        farthest_point_sample(_cloud(1, 10), 11)
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        farthest_point_sample(torch.zeros(1, 10, 4), 2)


@pytest.mark.parametrize(("radius", "nsample"), [(0.1, 32), (0.2, 64), (0.4, 128), (0.8, 16), (3.5, 8)])
def test_ball_query_equals_sort(radius: float, nsample: int) -> None:
    xyz = _cloud(2, 800, seed=2)
    centroids = index_points(xyz, farthest_point_sample(xyz, 200))
    fast = ball_query(radius, nsample, xyz, centroids)
    ref = reference_ball_query(radius, nsample, xyz, centroids)
    assert fast.shape == (2, 200, nsample)
    assert torch.equal(fast, ref)
    # Semantics: every listed index is inside the ball, rows are ascending until the padding.
    d = square_distance(centroids, xyz).gather(-1, fast)
    assert (d <= radius * radius).all()


def test_ball_query_fewer_points_than_nsample() -> None:
    xyz = _cloud(1, 40, seed=3)
    fast = ball_query(0.3, 64, xyz, xyz[:, :5])
    assert torch.equal(fast, reference_ball_query(0.3, 64, xyz, xyz[:, :5]))


def test_ball_query_multi_blocks_and_prefixes(monkeypatch: pytest.MonkeyPatch) -> None:
    xyz = _cloud(3, 500, seed=4)
    centroids = index_points(xyz, farthest_point_sample(xyz, 160))
    specs = [(160, 0.1, 16), (160, 0.4, 64), (40, 0.4, 32), (40, 0.8, 64)]
    expected = [reference_ball_query(r, k, xyz, centroids[:, :s]) for s, r, k in specs]
    for block in (1 << 20, 5000, 700):  # whole batch per block, one sample, row blocks inside a sample
        monkeypatch.setattr(pointnet2, "BLOCK_ELEMENTS", block)
        got = ball_query_multi(xyz, centroids, specs)
        assert all(torch.equal(g, e) for g, e in zip(got, expected))


def test_three_nn_and_interpolation() -> None:
    xyz = _cloud(2, 300, seed=5)
    coarse = index_points(xyz, farthest_point_sample(xyz, 64))
    dist, idx = three_nn(xyz, coarse)
    ref_dist, ref_idx = reference_three_nn(xyz, coarse)
    assert torch.equal(idx, ref_idx) and torch.equal(dist, ref_dist)
    feats = torch.randn(2, 64, 7)
    w = interpolation_weights(dist)
    torch.testing.assert_close(w.sum(-1), torch.ones(2, 300))
    got = three_interpolate(feats, idx, w)
    want = (reference_index_points(feats, ref_idx) * w[..., None]).sum(2)
    torch.testing.assert_close(got, want)
    # A fine point that is itself a coarse point gets exactly that point's features.
    first = farthest_point_sample(xyz, 64)[:, 0]
    torch.testing.assert_close(got[torch.arange(2), first], feats[:, 0], atol=1e-5, rtol=1e-5)


def test_three_nn_ties_lowest_index_first() -> None:
    xyz1 = torch.zeros(1, 1, 3)
    xyz2 = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [-1.0, 0, 0]]])
    _, idx = three_nn(xyz1, xyz2)
    assert idx.tolist() == [[[0, 1, 2]]]
    _, ref = reference_three_nn(xyz1, xyz2)
    assert torch.equal(idx, ref)


def test_ball_query_sync_free_variant_equals(monkeypatch: pytest.MonkeyPatch) -> None:
    """The scatter variant used on CUDA (no host sync) gives the same indices (run here on CPU)."""
    xyz = _cloud(2, 600, seed=6)
    centroids = index_points(xyz, farthest_point_sample(xyz, 150))
    monkeypatch.setattr(pointnet2, "_sync_free", lambda device: True)
    for radius, nsample in [(0.1, 16), (0.4, 64), (0.9, 128)]:
        got = ball_query(radius, nsample, xyz, centroids)
        assert torch.equal(got, reference_ball_query(radius, nsample, xyz, centroids))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_ops_cuda_match_cpu() -> None:
    xyz = _cloud(3, 1024, seed=7)
    fps = farthest_point_sample(xyz, 256)
    assert torch.equal(farthest_point_sample(xyz.cuda(), 256).cpu(), fps)
    centroids = index_points(xyz, fps)
    for radius, nsample in [(0.1, 32), (0.4, 128)]:
        assert torch.equal(
            ball_query(radius, nsample, xyz.cuda(), centroids.cuda()).cpu(),
            ball_query(radius, nsample, xyz, centroids),
        )


def _grid_cloud(batch: int, num: int, seed: int) -> torch.Tensor:
    """Coordinates on a 0.1 grid: many equal distances and points exactly on a ball's border."""
    gen = torch.Generator().manual_seed(seed)
    return torch.randint(-10, 11, (batch, num, 3), generator=gen).float() / 10


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_numba_kernels_equal_torch_ops_on_ties_and_borders(
    threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    torch.set_num_threads(threads)  # the kernels split their rows over this many workers
    xyz = _grid_cloud(3, 700, seed=8)
    specs = [(200, 0.1, 16), (200, 0.2, 32), (200, 0.3, 64), (50, 0.5, 128), (50, 2.0, 8)]

    def run() -> tuple[torch.Tensor, list[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        fps = farthest_point_sample(xyz, 200)
        centroids = index_points(xyz, fps)
        return fps, ball_query_multi(xyz, centroids, specs), three_nn(xyz, centroids[:, :50])

    monkeypatch.setattr(pointnet2, "NUMBA_POINT_OPS", True)
    fps, groups, (dist, idx) = run()
    monkeypatch.setattr(pointnet2, "NUMBA_POINT_OPS", False)
    fps_t, groups_t, (dist_t, idx_t) = run()
    assert torch.equal(fps, fps_t)
    assert torch.equal(fps, reference_farthest_point_sample(xyz, 200))
    assert all(torch.equal(g, t) for g, t in zip(groups, groups_t))
    on_border = (square_distance(index_points(xyz, fps), xyz) == torch.tensor(0.3 * 0.3)).sum()
    assert on_border > 0  # the d² = r² case is exercised (inside, as d² ≤ r²)
    assert torch.equal(idx, idx_t) and torch.equal(dist, dist_t)
