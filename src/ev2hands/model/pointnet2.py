"""PointNet++ point operations in pure torch (CPU and CUDA, no compiled extension), with numba kernels on CPU.

On CPU, float32 inputs go by default (:data:`NUMBA_POINT_OPS`) to the JIT-compiled kernels of
:mod:`ev2hands.model._point_kernels` (no build step; cached after the first call), which return the same
indices and distances bit for bit and are 3–17× faster; the torch ops below serve CUDA, other dtypes and
``NUMBA_POINT_OPS = False``. Both are tested against :mod:`ev2hands.model.reference`.

All point sets are channels-last: coordinates ``(B, N, 3)`` in the normalised (x', y', t') space, features
``(B, N, C)``. Index tensors are int64.

* :func:`farthest_point_sample` — FPS vectorised over the batch, **deterministic start at index 0**; the
  result for ``S`` points is the prefix of the result for any larger ``S`` (used to share one FPS between
  the backbone and the hand regressors).
* :func:`ball_query` / :func:`ball_query_multi` — the first ``K`` point indices *in index order* within
  radius ``r`` (``d² ≤ r²``), padded with the first one, as PointNet++ (yanx27) defines it, computed with a
  cumulative count over the in-ball mask on cache-sized blocks instead of a full sort.
* :func:`index_points` — grouping by advanced indexing.
* :func:`three_nn` / :func:`three_interpolate` — 3-NN inverse squared-distance interpolation (feature
  propagation) by three first-occurrence ``min`` passes instead of a full sort.

Squared distances are always ``(dx·dx + dy·dy) + dz·dz`` of coordinate differences (:func:`square_distance`):
exact and non-negative, and bit-identical however the work is blocked, which is what makes the fast ops
return *exactly* the indices of the straightforward ones in :mod:`ev2hands.model.reference`. (The official
code expands ``|a|² + |b|² − 2a·b``, which can go slightly negative; decisions at the ball's border can
therefore differ from it at the 1e-7 level.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from ev2hands.model import _point_kernels as kernels

__all__ = [
    "ball_query",
    "ball_query_multi",
    "farthest_point_sample",
    "index_points",
    "interpolation_weights",
    "square_distance",
    "three_interpolate",
    "three_nn",
]

#: Elements of one distance block in the ball query and 3-NN on CPU (1 MiB of float32: stays in cache).
BLOCK_ELEMENTS = 1 << 18
#: The same on CUDA, where fewer, larger kernels are what counts.
CUDA_BLOCK_ELEMENTS = 1 << 26
#: Whether float32 CPU tensors use the numba kernels of :mod:`ev2hands.model._point_kernels` (the same
#: indices and distances bit for bit; ``False``: the blocked torch ops, as on CUDA).
NUMBA_POINT_OPS = True


def _use_kernels(*tensors: Tensor) -> bool:
    return NUMBA_POINT_OPS and all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)


def _planar_numpy(xyz: Tensor) -> np.ndarray:
    """``(3, B, N)`` planar copy of ``xyz (B, N, 3)`` as a numpy array (it keeps the tensor alive)."""
    return xyz.detach().permute(2, 0, 1).contiguous().numpy()


def _check_xyz(name: str, xyz: Tensor) -> None:
    if not isinstance(xyz, Tensor) or xyz.ndim != 3 or xyz.shape[-1] != 3 or not xyz.is_floating_point():
        raise ValueError(
            f"{name} must be a float tensor of shape (B, N, 3), got {getattr(xyz, 'shape', xyz)}"
        )


def square_distance(src: Tensor, dst: Tensor) -> Tensor:
    """Squared Euclidean distances ``(B, S, N)`` between ``src (B, S, 3)`` and ``dst (B, N, 3)``.

    Computed as ``(dx·dx + dy·dy) + dz·dz`` with separate IEEE multiplies and adds (no fused multiply-add),
    so every element is the same whatever block of rows or batch it is computed in.
    """
    out: Tensor | None = None
    for c in range(3):
        diff = src[:, :, None, c] - dst[:, None, :, c]
        diff = diff * diff
        out = diff if out is None else out.add_(diff)
    assert out is not None
    return out


class _PlanarDistance:
    """Blocked :func:`square_distance` on planar ``(3, B, ·)`` copies into reused buffers (same IEEE ops,
    so bit-identical to it): contiguous, vectorised rows and no allocation per block."""

    def __init__(self, src: Tensor, dst: Tensor, max_elements: int) -> None:
        self.src = src.detach().permute(2, 0, 1).contiguous()  # (3, B, S)
        self.dst = dst.detach().permute(2, 0, 1).contiguous()  # (3, B, N)
        self.acc = torch.empty(max_elements, dtype=src.dtype, device=src.device)
        self.tmp = torch.empty_like(self.acc)

    def __call__(self, b0: int, b1: int, s0: int, s1: int) -> Tensor:
        """Squared distances ``(b1 − b0, s1 − s0, N)`` of centroids ``s0:s1`` of clouds ``b0:b1``."""
        shape = (b1 - b0, s1 - s0, self.dst.shape[-1])
        size = shape[0] * shape[1] * shape[2]
        acc, tmp = self.acc[:size].view(shape), self.tmp[:size].view(shape)
        for c in range(3):
            out = acc if c == 0 else tmp
            torch.sub(self.src[c, b0:b1, s0:s1, None], self.dst[c, b0:b1, None, :], out=out)
            out.mul_(out)
            if c:
                acc.add_(tmp)
        return acc


def farthest_point_sample(xyz: Tensor, npoint: int) -> Tensor:
    """Farthest point sampling: indices ``(B, npoint)`` int64, starting from point 0 of every cloud.

    Iteration ``i`` picks ``argmax_j min_{s<i} |p_j − p_s|²`` (first index on ties), all clouds of the batch
    at once; ``npoint`` sequential steps of a few planar ``(B, N)`` ops each.
    """
    _check_xyz("xyz", xyz)
    batch, num, _ = xyz.shape
    if not isinstance(npoint, int) or not 1 <= npoint <= num:
        raise ValueError(f"npoint must be an int in 1..{num} (the number of points), got {npoint!r}")
    if _use_kernels(xyz):
        planar_np = _planar_numpy(xyz)
        result = torch.empty(batch, npoint, dtype=torch.long)
        out_np = result.numpy()
        kernels.run_split(
            lambda b0, b1: kernels.farthest_point_rows(planar_np, npoint, out_np, b0, b1),
            batch,
            torch.get_num_threads(),
        )
        return result
    planar = xyz.detach().permute(2, 0, 1).contiguous()  # (3, B, N)
    flat = planar.view(3, batch * num)
    offsets = torch.arange(batch, device=xyz.device) * num
    out = torch.zeros(npoint, batch, dtype=torch.long, device=xyz.device)
    dist = torch.full((batch, num), 1e10, dtype=xyz.dtype, device=xyz.device)
    flat_idx = torch.empty(batch, dtype=torch.long, device=xyz.device)
    cen = torch.empty(3, batch, 1, dtype=xyz.dtype, device=xyz.device)
    cen_rows = cen.view(3, batch)
    sq = torch.empty_like(planar)
    d = torch.empty_like(dist)
    farthest = torch.empty_like(dist[:, 0])
    sq_x, sq_y, sq_z = sq.unbind(0)
    rows = out.unbind(0)
    for i in range(npoint - 1):
        torch.add(rows[i], offsets, out=flat_idx)
        torch.index_select(flat, 1, flat_idx, out=cen_rows)
        torch.sub(planar, cen, out=sq)
        sq.mul_(sq)
        torch.add(sq_x, sq_y, out=d).add_(sq_z)  # (dx·dx + dy·dy) + dz·dz
        torch.minimum(dist, d, out=dist)
        torch.max(dist, dim=-1, out=(farthest, rows[i + 1]))  # first index on ties
    return out.t().contiguous()


def index_points(points: Tensor, idx: Tensor) -> Tensor:
    """Gather ``points (B, N, C)`` at ``idx (B, ...)`` → ``(B, ..., C)``."""
    batch = points.shape[0]
    flat = idx + torch.arange(batch, device=idx.device).view(-1, *([1] * (idx.ndim - 1))) * points.shape[1]
    return points.reshape(-1, points.shape[-1]).index_select(0, flat.reshape(-1)).view(*idx.shape, -1)


def _blocks(batch: int, rows: int, cols: int, device: torch.device) -> list[tuple[int, int, int, int]]:
    """(b0, b1, s0, s1) blocks of a (batch, rows, cols) matrix with about BLOCK_ELEMENTS entries each."""
    size = CUDA_BLOCK_ELEMENTS if device.type == "cuda" else BLOCK_ELEMENTS
    per_sample = rows * cols
    if per_sample <= size:
        step = max(1, size // max(per_sample, 1))
        return [(b, min(b + step, batch), 0, rows) for b in range(0, batch, step)]
    step = max(1, size // max(cols, 1))
    return [(b, b + 1, s, min(s + step, rows)) for b in range(batch) for s in range(0, rows, step)]


def _sync_free(device: torch.device) -> bool:
    """Whether the ball query avoids ``nonzero`` (a host sync on CUDA) and scatters instead."""
    return device.type == "cuda"


def _ball_block(d: Tensor, radius: float, nsample: int, out: Tensor) -> None:
    """First ``nsample`` in-ball indices of each row of ``d (b, s, N)`` into ``out (b, s, K)``."""
    num = d.shape[-1]
    mask = d <= radius * radius
    rank = torch.cumsum(mask, dim=-1, dtype=torch.int16 if num < 32767 else torch.int32)
    count = rank[..., -1:].long()
    arange = torch.arange(nsample, device=d.device)
    if _sync_free(d.device):  # no host sync: scatter every point, the out-of-ball ones into a spare slot
        slot = torch.where(mask & (rank <= nsample), rank.long() - 1, nsample)
        dense = torch.zeros(*out.shape[:-1], nsample + 1, dtype=torch.long, device=d.device)
        dense.scatter_(-1, slot, torch.arange(num, device=d.device).expand_as(slot))
        dense = dense[..., :nsample]
        out.copy_(torch.where(arange < count, dense, dense[..., :1]))
        return
    total = int(count.sum())
    kept = int(count.clamp(max=nsample).sum())
    if total > 2 * kept:  # mostly beyond the first K: drop those before compacting
        mask.logical_and_(rank <= nsample)
    flat = mask.view(-1).nonzero().squeeze(1)  # flat (row·N + n), rows and n ascending
    slot = rank.view(-1)[flat].long() - 1
    if kept < total <= 2 * kept:  # every in-ball point compacted: drop the few beyond K
        inside = slot < nsample
        flat, slot = flat[inside], slot[inside]
    row = torch.div(flat, num, rounding_mode="floor")
    dense = torch.zeros(out.numel(), dtype=torch.long, device=d.device)
    dense[row * nsample + slot] = flat - row * num
    dense = dense.view(out.shape)
    out.copy_(torch.where(arange < count, dense, dense[..., :1]))


def ball_query_multi(xyz: Tensor, new_xyz: Tensor, specs: Sequence[tuple[int, float, int]]) -> list[Tensor]:
    """Several ball queries on the same points and centroids, sharing the distance blocks.

    ``specs``: ``(num_centroids, radius, nsample)`` each; a query uses the first ``num_centroids`` rows of
    ``new_xyz (B, S, 3)``. Returns one ``(B, num_centroids, nsample)`` int64 tensor per spec. Requests with
    the same radius are answered from one query with the largest ``K`` (the first ``K`` in index order is a
    prefix of the first ``K' > K``). A ball without any point (impossible when the centroids are input
    points) gives index 0.
    """
    _check_xyz("xyz", xyz)
    _check_xyz("new_xyz", new_xyz)
    batch, num, _ = xyz.shape
    rows_total = new_xyz.shape[1]
    merged: dict[float, list[int]] = {}
    for rows, radius, nsample in specs:
        if not 1 <= rows <= rows_total or not 1 <= nsample or radius <= 0:
            raise ValueError(
                f"bad ball query spec (num_centroids, radius, nsample) = {(rows, radius, nsample)}"
            )
        entry = merged.setdefault(float(radius), [0, 0])
        entry[0], entry[1] = max(entry[0], rows), max(entry[1], nsample)
    if _use_kernels(xyz, new_xyz):
        return _ball_query_kernel(xyz, new_xyz, merged, specs)
    results = {
        r: torch.empty(batch, rows, k, dtype=torch.long, device=xyz.device) for r, (rows, k) in merged.items()
    }
    max_rows = max(rows for rows, _ in merged.values())
    blocks = _blocks(batch, max_rows, num, xyz.device)
    distance = _PlanarDistance(new_xyz, xyz, max((b1 - b0) * (s1 - s0) * num for b0, b1, s0, s1 in blocks))
    for b0, b1, s0, s1 in blocks:
        d = distance(b0, b1, s0, s1)
        for r, (rows, k) in merged.items():
            if s0 < rows:
                e = min(s1, rows)
                _ball_block(d[:, : e - s0], r, k, results[r][b0:b1, s0:e])
    return [results[float(r)][:, :rows, :k] for rows, r, k in specs]


def _ball_query_kernel(
    xyz: Tensor, new_xyz: Tensor, merged: dict[float, list[int]], specs: Sequence[tuple[int, float, int]]
) -> list[Tensor]:
    batch = xyz.shape[0]
    radii = list(merged)
    rows = np.array([merged[r][0] for r in radii], dtype=np.int64)
    nsamples = np.array([merged[r][1] for r in radii], dtype=np.int64)
    sizes = batch * rows * nsamples
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    radii_sq = np.array([r * r for r in radii], dtype=np.float64).astype(
        np.float32
    )  # r² rounded as torch does
    flat = torch.empty(int(sizes.sum()), dtype=torch.long)
    planar = _planar_numpy(xyz)
    centroids = _planar_numpy(new_xyz[:, : int(rows.max())])
    flat_np = flat.numpy()
    args = (planar, centroids, radii_sq, nsamples, rows, offsets, flat_np)
    kernels.run_split(
        lambda q0, q1: kernels.ball_query_rows(*args, q0, q1),
        batch * int(rows.max()),
        torch.get_num_threads(),
        min_rows=32,
    )
    results = {
        r: flat[offsets[i] : offsets[i] + sizes[i]].view(batch, int(rows[i]), int(nsamples[i]))
        for i, r in enumerate(radii)
    }
    return [results[float(r)][:, :n, :k] for n, r, k in specs]


def ball_query(radius: float, nsample: int, xyz: Tensor, new_xyz: Tensor) -> Tensor:
    """First ``nsample`` indices (index order) of ``xyz (B, N, 3)`` within ``radius`` of each centroid.

    ``new_xyz (B, S, 3)`` → ``(B, S, nsample)`` int64; rows with fewer points are padded with their first.
    """
    return ball_query_multi(xyz, new_xyz, [(new_xyz.shape[1], radius, nsample)])[0]


def three_nn(xyz1: Tensor, xyz2: Tensor) -> tuple[Tensor, Tensor]:
    """The 3 nearest points of ``xyz2 (B, S, 3)`` for each point of ``xyz1 (B, N, 3)``.

    Returns squared distances and indices ``(B, N, k)``, ``k = min(3, S)``, nearest first (ties: lowest
    index first), by ``k`` first-occurrence ``min`` passes over cache-sized distance blocks.
    """
    _check_xyz("xyz1", xyz1)
    _check_xyz("xyz2", xyz2)
    batch, num, _ = xyz1.shape
    k = min(3, xyz2.shape[1])
    dist = torch.empty(batch, num, k, dtype=xyz1.dtype, device=xyz1.device)
    idx = torch.empty(batch, num, k, dtype=torch.long, device=xyz1.device)
    if _use_kernels(xyz1, xyz2):
        fine, coarse = _planar_numpy(xyz1), _planar_numpy(xyz2)
        dist_np, idx_np = dist.view(batch * num, k).numpy(), idx.view(batch * num, k).numpy()
        kernels.run_split(
            lambda q0, q1: kernels.three_nn_rows(fine, coarse, k, dist_np, idx_np, q0, q1),
            batch * num,
            torch.get_num_threads(),
            min_rows=256,
        )
        return dist, idx
    blocks = _blocks(batch, num, xyz2.shape[1], xyz1.device)
    cols = xyz2.shape[1]
    distance = _PlanarDistance(xyz1, xyz2, max((b1 - b0) * (s1 - s0) * cols for b0, b1, s0, s1 in blocks))
    for b0, b1, s0, s1 in blocks:
        d = distance(b0, b1, s0, s1)
        for i in range(k):
            value, j = d.min(dim=-1, keepdim=True)  # first occurrence; ~2.5x faster than argmin on CPU
            dist[b0:b1, s0:s1, i : i + 1] = value
            idx[b0:b1, s0:s1, i : i + 1] = j
            if i < k - 1:
                d.scatter_(-1, j, float("inf"))
    return dist, idx


def interpolation_weights(dist: Tensor) -> Tensor:
    """Inverse squared-distance weights ``1/(d² + 1e-8)``, normalised over the last axis."""
    recip = 1.0 / (dist + 1e-8)
    return recip / recip.sum(-1, keepdim=True)


def three_interpolate(points: Tensor, idx: Tensor, weight: Tensor) -> Tensor:
    """Weighted sum of ``points (B, S, C)`` at ``idx (B, N, k)`` with ``weight (B, N, k)`` → ``(B, N, C)``."""
    gathered = index_points(points, idx)  # (B, N, k, C)
    return (gathered * weight.unsqueeze(-1).to(gathered.dtype)).sum(2)
