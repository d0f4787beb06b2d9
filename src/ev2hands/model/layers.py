"""PointNet++ building blocks on channels-last tensors, with an exact fast inference path.

Every "1×1 conv" is a :class:`PointwiseLayer` (``nn.Linear`` + ``BatchNorm1d`` + ReLU) applied to rows of a
``(M, C)`` matrix. Two pieces of exact algebra remove work, in training and inference alike:

* **Grouped first layer once per point.** The first layer of a set-abstraction MLP is linear in its input
  ``[f_j, x_j − c]``: ``W [f_j; x_j − c] + b = (W_f f_j + W_x x_j) − (W_x c − b)``. It is evaluated once per
  input point and once per centroid, and the grouping gathers the result (``N`` rows instead of
  ``S·K``; for the backbone's SA2 that is 512 rows instead of 24,576 per sample).
* **Feature propagation's first layer before interpolating.** Interpolation is linear with weights summing
  to 1, so ``W_2 · interp(p_2) = interp(W_2 p_2)``: the coarse features are projected before they are
  spread to the fine points.

In eval mode with gradients off (and :meth:`~ev2hands.model.Ev2HandsNet.fuse_for_inference` not disabled)
batch-norm is folded into the preceding linear layer, the grouped MLPs run in cache-sized blocks of
centroids with in-place ReLUs, and the max over neighbours is taken before the last bias and ReLU
(``max_k relu(W h_k + b) = relu(max_k W h_k + b)``, ReLU and ``+b`` being monotonic). On CPU two more
exact savings: a ball with fewer than ``K`` points is padded with its first one, and a repeated neighbour
cannot change a max, so each centroid's MLP runs only on the slots up to its last distinct one (rounded up
to 8; 15 % of the paper network's FLOPs on a uniform cloud); per-point MLPs run in blocks of rows whose
hidden activations stay in cache. The first layer and
the interpolation stay in float32 under autocast (the ``W_x x_j − W_x c`` difference would lose precision
in bfloat16).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ev2hands.model.pointnet2 import index_points, interpolation_weights, three_nn

__all__ = ["FeaturePropagation", "MLPHead", "PointwiseLayer", "SetAbstraction", "SharedMLP"]

#: Rows (centroids × neighbours) of one block of the fused grouped MLP on CPU (≤ 2 MiB per activation, about
#: one core's L2; 2048 rows measured 8–10 % faster than 8192 at B = 16, docs/benchmarks/model.md); on CUDA
#: ``CUDA_GROUP_BLOCK_ROWS`` (fewer kernel launches).
GROUP_BLOCK_ROWS = 2048
CUDA_GROUP_BLOCK_ROWS = 1 << 21
#: Activations (rows × widest layer) of one block of a fused per-point MLP or feature propagation on CPU
#: (1 MiB of float32: the block's activations stay in cache).
ROW_BLOCK_ELEMENTS = 1 << 18
#: Neighbour slots are skipped in multiples of this (padding after a ball's last point, CPU fused path).
SLOT_QUANTUM = 8
#: Whether the fused path also gathers raw inputs for narrow layers (else: per-point first layer).
RAW_GATHER_FUSED = True


def _fp32(device: torch.device) -> torch.autocast:
    return torch.autocast(device_type=device.type, enabled=False)


class PointwiseLayer(nn.Module):
    """``Linear(c_in → c_out)`` then BN and ReLU, on rows ``(M, c_in)``.

    ``order="bn_relu"``: linear → BN → ReLU (PointNet++ MLPs); ``"relu_bn"``: linear → ReLU → BN (the
    official heads).
    """

    def __init__(self, c_in: int, c_out: int, bn: bool = True, relu: bool = True, order: str = "bn_relu"):
        super().__init__()
        if order not in ("bn_relu", "relu_bn"):
            raise ValueError(f"order must be 'bn_relu' or 'relu_bn', got {order!r}")
        self.linear = nn.Linear(c_in, c_out)
        self.bn = nn.BatchNorm1d(c_out) if bn else None
        self.relu = relu
        self.order = order

    def forward(self, x: Tensor) -> Tensor:
        y = self.linear(x)
        if self.order == "relu_bn" and self.relu:
            y = F.relu(y)
        if self.bn is not None:
            y = self.bn(y.reshape(-1, y.shape[-1])).view(y.shape)
        if self.order == "bn_relu" and self.relu:
            y = F.relu(y)
        return y

    def folded(self) -> tuple[Tensor, Tensor]:
        """Weight ``(c_out, c_in)`` and bias ``(c_out,)`` with the eval BN folded in (``bn_relu`` only)."""
        w, b = self.linear.weight, self.linear.bias
        if self.bn is None:
            return w, b
        if self.order != "bn_relu":
            raise ValueError("only a linear → BN layer can be folded")
        bn = self.bn
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        return w * scale[:, None], (b - bn.running_mean) * scale + bn.bias


class SharedMLP(nn.Module):
    """A stack of :class:`PointwiseLayer` (linear → BN → ReLU) of the given widths."""

    def __init__(self, c_in: int, widths: Sequence[int]):
        super().__init__()
        if not widths:
            raise ValueError("an MLP needs at least one layer width")
        chans = [c_in, *widths]
        self.layers = nn.ModuleList(PointwiseLayer(a, b) for a, b in itertools.pairwise(chans))

    @property
    def out_channels(self) -> int:
        return self.layers[-1].linear.out_features

    def forward(self, x: Tensor, fused: bool = False, start: int = 0) -> Tensor:
        """Layers ``start..`` on rows ``(..., C)``; ``fused``: folded BN, in-place ReLU (no autograd), in
        row blocks on CPU (:data:`ROW_BLOCK_ELEMENTS`)."""
        layers = self.layers[start:]
        if not fused:
            for layer in layers:
                x = layer(x)
            return x
        if not layers:
            return x
        return _row_blocked([(*layer.folded(), True) for layer in layers], x)


class MLPHead(nn.Module):
    """``[Linear → ReLU → BN → Dropout] × len(hidden)`` then a last ``Linear`` (optionally → BN).

    The official seg head, query branch and regressor head have this form (per point, or on one vector).
    """

    def __init__(
        self, c_in: int, hidden: Sequence[int], c_out: int, dropout: float = 0.0, final_bn: bool = False
    ):
        super().__init__()
        chans = [c_in, *hidden]
        layers = [PointwiseLayer(a, b, order="relu_bn") for a, b in itertools.pairwise(chans)]
        layers.append(PointwiseLayer(chans[-1], c_out, bn=final_bn, relu=False))
        self.layers = nn.ModuleList(layers)
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    @property
    def last(self) -> nn.Linear:
        return self.layers[-1].linear

    def forward(self, x: Tensor, fused: bool = False) -> Tensor:
        """Rows ``(..., c_in)`` → ``(..., c_out)``; ``fused`` (eval, no autograd): every BN folded into the
        next linear layer (:meth:`_folded`), in row blocks."""
        shape = x.shape
        x = x.reshape(-1, shape[-1])
        if not fused:
            for layer in self.layers[:-1]:
                x = self.dropout(layer(x))
            return self.layers[-1](x).view(*shape[:-1], -1)
        return _row_blocked(self._folded(), x).view(*shape[:-1], -1)

    def fused_keyed_hidden(self, x: Tensor, keys: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """For callers that only need ``keysᵀ · forward(x)`` (eval, no autograd): ``(keys_hidden (B, K, D),
        weight (c_out, D), bias (c_out,))`` with ``keysᵀ forward(x, fused=True) = keys_hidden weightᵀ +
        (keysᵀ 1) biasᵀ``, where ``keys_hidden = keysᵀ hidden`` and ``hidden`` is the input of the last layer.

        ``x (B, N, c_in)``, ``keys (B, N, K)``. On CPU ``hidden`` is reduced block by block and never stored.
        """
        batch, num, _ = x.shape
        folded = self._folded()
        w_last, b_last, _ = folded[-1]
        hidden_layers = folded[:-1]
        keys_t = keys.transpose(1, 2)  # (B, K, N)
        if x.device.type == "cuda" or not hidden_layers:
            hidden = _row_blocked(hidden_layers, x) if hidden_layers else x
            return torch.bmm(keys_t, hidden.to(keys.dtype)), w_last, b_last
        width = max(w.shape[0] for w, _, _ in hidden_layers)
        step = max(256, ROW_BLOCK_ELEMENTS // width)
        out = torch.zeros(batch, keys.shape[-1], hidden_layers[-1][0].shape[0], device=x.device)
        buffers = _BlockBuffers(x.device, hidden_layers[0][0].dtype)
        for b in range(batch):
            for r0 in range(0, num, step):
                h = _chain(hidden_layers, x[b, r0 : r0 + step], buffers)
                out[b].addmm_(keys_t[b, :, r0 : r0 + step].float(), h.float())
        return out, w_last, b_last

    def _folded(self) -> list[tuple[Tensor, Tensor, bool]]:
        """``(weight, bias, relu)`` of every layer with each BN folded into the next linear layer (a BN
        after a ReLU is an affine map of the next layer's input)."""
        scale: Tensor | None = None
        shift: Tensor | None = None
        folded: list[tuple[Tensor, Tensor, bool]] = []
        for layer in self.layers[:-1]:
            w, b = layer.linear.weight, layer.linear.bias
            if scale is not None and shift is not None:
                w, b = w * scale, b + w @ shift
            folded.append((w, b, True))
            scale, shift = _bn_affine(layer.bn) if layer.bn is not None else (None, None)
        w_last, b_last = self.layers[-1].folded()
        if scale is not None and shift is not None:
            w_last, b_last = w_last * scale, b_last + w_last @ shift
        folded.append((w_last, b_last, False))
        return folded


def _row_blocked(layers: Sequence[tuple[Tensor, Tensor, bool]], x: Tensor) -> Tensor:
    """Linear layers ``(weight, bias, relu)`` on the rows of ``x (..., C)`` (see :func:`_blocked_rows`)."""
    shape = x.shape
    rows = x.reshape(-1, shape[-1])
    width = max(w.shape[0] for w, _, _ in layers)
    out = _blocked_rows(layers, rows.shape[0], lambda r0, r1: rows[r0:r1], width, x.device)
    return out.view(*shape[:-1], -1)


def _blocked_rows(
    layers: Sequence[tuple[Tensor, Tensor, bool]],
    rows: int,
    block_input: Callable[[int, int], Tensor],
    width: int,
    device: torch.device,
) -> Tensor:
    """``(rows, C')``: linear layers ``(weight, bias, relu)`` on ``block_input(r0, r1)`` (the input rows
    ``r0:r1``). On CPU in blocks of about :data:`ROW_BLOCK_ELEMENTS` activations of ``width`` channels
    (they stay in cache), the last layer written straight into the output; on CUDA in one go."""
    step = rows if device.type == "cuda" else max(256, ROW_BLOCK_ELEMENTS // width)

    buffers = _BlockBuffers(device, layers[0][0].dtype if layers else torch.float32)

    def chain(h: Tensor, out: Tensor | None = None) -> Tensor:
        h = _chain(layers, h, buffers, out)
        if out is not None and not layers:
            out.copy_(h)
        return h

    first = chain(block_input(0, min(step, rows)))
    if rows <= step:
        return first
    autocast = torch.is_autocast_enabled(device.type)
    out = torch.empty(rows, first.shape[-1], dtype=first.dtype, device=device)
    out[:step] = first
    for r0 in range(step, rows, step):
        r1 = min(r0 + step, rows)
        if autocast:  # out= is not an autocast argument
            out[r0:r1] = chain(block_input(r0, r1))
        else:
            chain(block_input(r0, r1), out[r0:r1])
    return out


def _chain(
    layers: Sequence[tuple[Tensor, Tensor, bool]],
    h: Tensor,
    buffers: _BlockBuffers,
    out: Tensor | None = None,
) -> Tensor:
    """Linear layers ``(weight, bias, relu)`` on the rows ``h``, each into its reused buffer (the last into
    ``out`` if given)."""
    for i, (w, b, relu) in enumerate(layers):
        last = i == len(layers) - 1
        target = out if last and out is not None else buffers.get(i, h.shape[0], w.shape[0])
        if relu:
            h = _linear_relu(h, w.t(), b, target)
        else:
            h = torch.addmm(b, h, w.t(), out=target) if target is not None else torch.addmm(b, h, w.t())
    return h


def _bn_affine(bn: nn.BatchNorm1d) -> tuple[Tensor, Tensor]:
    """Eval BN as ``y = scale · x + shift``."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - bn.running_mean * scale


class SetAbstraction(nn.Module):
    """Multi-scale-grouping set abstraction (SA-MSG) on given centroids and neighbour indices.

    Each scale groups ``[features, xyz − centroid]`` of its ``nsample`` neighbours, runs its MLP and takes
    the max over neighbours; the scales are concatenated. Sampling and ball queries are done by the caller
    (:class:`~ev2hands.model.Ev2HandsNet` shares them between layers), so ``forward`` takes the indices.
    """

    def __init__(
        self,
        npoint: int,
        radii: Sequence[float],
        nsamples: Sequence[int],
        in_channels: int,
        mlps: Sequence[Sequence[int]],
    ):
        super().__init__()
        if not len(radii) == len(nsamples) == len(mlps):
            raise ValueError("radii, nsamples and mlps must have the same length (one per scale)")
        self.npoint = int(npoint)
        self.radii = tuple(float(r) for r in radii)
        self.nsamples = tuple(int(k) for k in nsamples)
        self.in_channels = int(in_channels)
        self.mlps = nn.ModuleList(SharedMLP(in_channels + 3, m) for m in mlps)

    @property
    def out_channels(self) -> int:
        return sum(m.out_channels for m in self.mlps)

    def specs(self) -> list[tuple[int, float, int]]:
        """``(num_centroids, radius, nsample)`` of every scale, for :func:`ball_query_multi`."""
        return [(self.npoint, r, k) for r, k in zip(self.radii, self.nsamples)]

    def forward(
        self, xyz: Tensor, feats: Tensor, new_xyz: Tensor, groups: Sequence[Tensor], fused: bool = False
    ) -> Tensor:
        """``xyz (B,N,3)``, ``feats (B,N,C)``, ``new_xyz (B,S,3)``, ``groups[i] (B,S,K_i)`` → ``(B,S,ΣC)``."""
        outs = [_grouped_mlp(mlp, xyz, feats, new_xyz, idx, fused) for mlp, idx in zip(self.mlps, groups)]
        return torch.cat(outs, dim=-1)


def _grouped_mlp(
    mlp: SharedMLP, xyz: Tensor, feats: Tensor, new_xyz: Tensor, idx: Tensor, fused: bool
) -> Tensor:
    """One scale: group ``[feats, xyz − centroid]`` at ``idx (B,S,K)``, MLP, max over K → ``(B,S,C')``.

    Narrow inputs (``C + 3 ≤`` the first width: SA1 on events, the regressors on 4-d attention features)
    gather the raw inputs (less memory traffic, and no wide scatter-add of gradients); wide ones (SA2) use
    the per-point first layer (see the module docstring).
    """
    batch, num, chans = feats.shape
    rows, nsample = idx.shape[1], idx.shape[2]
    first = mlp.layers[0]
    c1 = first.linear.out_features
    narrow = chans + 3 <= c1 and (RAW_GATHER_FUSED or not fused)
    flat_idx = (idx + torch.arange(batch, device=idx.device).view(-1, 1, 1) * num).view(batch * rows, nsample)
    if narrow:
        raw = torch.cat([feats, xyz.to(feats.dtype)], dim=-1).reshape(batch * num, chans + 3)
        centroids = new_xyz.reshape(batch * rows, 1, 3).to(raw.dtype)
    else:
        w, b = first.folded() if fused else (first.linear.weight, first.linear.bias)
        with _fp32(feats.device):
            w = w.float()
            w_x = w[:, chans:]
            per_point = F.linear(feats.float(), w[:, :chans]) + F.linear(xyz.float(), w_x)  # (B, N, C1)
            per_centroid = F.linear(new_xyz.float(), w_x) - b.float()  # (B, S, C1)
        point_rows = per_point.view(batch * num, c1)
        centroid_rows = per_centroid.view(batch * rows, c1)

    if not fused:
        if narrow:
            g = raw.index_select(0, flat_idx.reshape(-1)).view(batch * rows, nsample, chans + 3)
            rel = g[..., chans:] - centroids
            h = first(torch.cat([g[..., :chans], rel], dim=-1).view(-1, chans + 3))
        else:
            h = point_rows.index_select(0, flat_idx.reshape(-1)).view(batch * rows, nsample, c1)
            h = (h - centroid_rows[:, None, :]).view(-1, c1)
            if first.bn is not None:
                h = first.bn(h)
            h = F.relu(h)
        h = mlp(h, start=1)
        return _max(h.view(batch, rows, nsample, -1), dim=2)

    w1, b1 = first.folded()
    w_last, b_last = mlp.layers[-1].folded()
    hidden = [layer.folded() for layer in mlp.layers[1:-1]]
    single = len(mlp.layers) == 1
    blocks = _row_blocks(flat_idx, feats.device)
    order = blocks[0][0]
    if order is not None:  # rows in block order: every block is a slice
        flat_idx = flat_idx[order]
        if narrow:
            centroids = centroids[order]
        else:
            centroid_rows = centroid_rows[order]
    buffers = _BlockBuffers(feats.device, w1.dtype)
    w1t, w_last_t = w1.t(), w_last.t()
    hidden_t = [(wh.t(), bh) for wh, bh in hidden]
    bounds: dict[int, tuple[int, int]] = {}  # k → the rows of its blocks (contiguous: sorted by k)
    for _, k, s0, s1 in blocks:
        bounds[k] = (bounds[k][0] if k in bounds else s0, s1)
    spans = {k: (g0, flat_idx[g0:g1, :k].reshape(-1)) for k, (g0, g1) in bounds.items()}
    pooled: Tensor | None = None
    for _, k, s0, s1 in blocks:
        n = s1 - s0
        g0, span_idx = spans[k]
        block_idx = span_idx[(s0 - g0) * k : (s1 - g0) * k]
        if narrow:
            g = raw.index_select(0, block_idx).view(n, k, chans + 3)
            g[..., chans:] -= centroids[s0:s1]
            g = g.view(-1, chans + 3)
            h = torch.mm(g, w1t) if single else _linear_relu(g, w1t, b1, buffers.get(0, n * k, c1))
        else:
            buf = buffers.get(0, n * k, c1)
            h = (
                point_rows.index_select(0, block_idx)
                if buf is None
                else torch.index_select(point_rows, 0, block_idx, out=buf)
            )
            h = h.view(n, k, c1).sub_(centroid_rows[s0:s1, None, :]).view(-1, c1)
            if not single:
                h.relu_()
        if not single:
            for i, (wh_t, bh) in enumerate(hidden_t, start=1):
                h = _linear_relu(h, wh_t, bh, buffers.get(i, n * k, wh_t.shape[1]))
            h = torch.mm(h, w_last_t, **buffers.out(len(mlp.layers), n * k, w_last_t.shape[1]))
        if pooled is None:
            pooled = torch.empty(batch * rows, h.shape[-1], dtype=h.dtype, device=feats.device)
        torch.amax(h.view(n, k, -1), dim=1, out=pooled[s0:s1])
    assert pooled is not None
    pooled = pooled.float()
    if single and not narrow:  # the per-centroid term already holds the bias
        pooled.relu_()
    else:
        pooled = _add_relu(pooled, b_last.float())
    if order is not None:
        pooled = torch.empty_like(pooled).index_copy_(0, order, pooled)
    return pooled.view(batch, rows, -1)


class _BlockBuffers:
    """Reused output buffers of a block loop's matrix products, one per layer (none under autocast,
    where ``out=`` is not accepted)."""

    def __init__(self, device: torch.device, dtype: torch.dtype) -> None:
        self.device = device
        self.dtype = dtype
        self.enabled = not torch.is_autocast_enabled(device.type)
        self.buffers: dict[int, Tensor] = {}

    def get(self, layer: int, rows: int, width: int) -> Tensor | None:
        if not self.enabled:
            return None
        buf = self.buffers.get(layer)
        if buf is None or buf.numel() < rows * width:
            buf = self.buffers[layer] = torch.empty(rows * width, dtype=self.dtype, device=self.device)
        return buf[: rows * width].view(rows, width)

    def out(self, layer: int, rows: int, width: int) -> dict[str, Tensor]:
        buf = self.get(layer, rows, width)
        return {} if buf is None else {"out": buf}


def _linear_relu(h: Tensor, w_t: Tensor, b: Tensor, out: Tensor | None = None) -> Tensor:
    """``relu(h w_t + b)`` (``w_t (c_in, c_out)``, the transposed weight); on CPU a product (into ``out`` if
    given) then one fused add + ReLU pass."""
    if h.device.type != "cpu":
        return torch.addmm(b, h, w_t).relu_()
    y = torch.mm(h, w_t) if out is None else torch.mm(h, w_t, out=out)
    return _add_relu(y, b)


def _add_relu(y: Tensor, b: Tensor) -> Tensor:
    """``relu(y + b)`` in place (one pass on CPU in float32)."""
    if y.device.type == "cpu" and y.dtype == torch.float32 and b.dtype == torch.float32:
        return torch.ops.aten._add_relu_(y, b)
    return y.add_(b).relu_()


def _row_blocks(flat_idx: Tensor, device: torch.device) -> list[tuple[Tensor | None, int, int, int]]:
    """Blocks ``(order, k, s0, s1)`` of the fused grouped MLP over the rows of ``flat_idx (R, K)``.

    Rows ``order[s0:s1]`` (``order is None``: rows ``s0:s1``) need only their first ``k`` neighbour slots.
    A ball with fewer than ``K`` points is padded with its first index, and a duplicate neighbour cannot
    change a max, so the slots after a row's last non-padding one are skipped (exact): on CPU the rows are
    sorted by that length, rounded up to :data:`SLOT_QUANTUM`, and blocked per length (about
    :data:`GROUP_BLOCK_ROWS` neighbour rows a block). On CUDA: every slot, one large block.
    """
    total, nsample = flat_idx.shape
    if device.type == "cuda":
        step = max(1, CUDA_GROUP_BLOCK_ROWS // nsample)
        return [(None, nsample, s0, min(s0 + step, total)) for s0 in range(0, total, step)]
    step = max(1, GROUP_BLOCK_ROWS // nsample)
    full = [(None, nsample, s0, min(s0 + step, total)) for s0 in range(0, total, step)]
    if nsample <= SLOT_QUANTUM:
        return full
    distinct = flat_idx[:, 1:] != flat_idx[:, :1]
    slot = torch.arange(2, nsample + 1, device=flat_idx.device)
    last = (distinct * slot).amax(dim=1).clamp_min_(1)  # 1 + index of the last non-padding slot
    lengths = torch.div(last + (SLOT_QUANTUM - 1), SLOT_QUANTUM, rounding_mode="floor") * SLOT_QUANTUM
    lengths.clamp_max_(nsample)
    if bool((lengths == nsample).all()):
        return full
    sorted_lengths, order = torch.sort(lengths, stable=True)
    values, counts = torch.unique_consecutive(sorted_lengths, return_counts=True)
    blocks: list[tuple[Tensor | None, int, int, int]] = []
    start = 0
    for k, count in zip(values.tolist(), counts.tolist()):
        step = max(1, GROUP_BLOCK_ROWS // k)
        blocks.extend(
            (order, k, s0, min(s0 + step, start + count)) for s0 in range(start, start + count, step)
        )
        start += count
    return blocks


def _max(x: Tensor, dim: int) -> Tensor:
    """Max over ``dim``; with autograd ``max`` (its backward scatters into zeros, ~2.5× cheaper than
    ``amax``'s equality-mask backward), else ``amax``."""
    return torch.max(x, dim=dim)[0] if x.requires_grad else x.amax(dim=dim)


class GlobalSetAbstraction(nn.Module):
    """Group-all SA: MLP on ``[features, xyz]`` of every point, then the max over points → ``(B, C)``."""

    def __init__(self, in_channels: int, widths: Sequence[int]):
        super().__init__()
        self.mlp = SharedMLP(in_channels + 3, widths)

    @property
    def out_channels(self) -> int:
        return self.mlp.out_channels

    def forward(self, xyz: Tensor, feats: Tensor, fused: bool = False) -> Tensor:
        x = torch.cat([feats, xyz.to(feats.dtype)], dim=-1)
        return _max(self.mlp(x, fused=fused), dim=1)


class FeaturePropagation(nn.Module):
    """Feature propagation: 3-NN inverse squared-distance interpolation of coarse features, concatenated
    after the fine features ``[points1, interp(points2)]``, then an MLP. One coarse point → broadcast."""

    def __init__(self, in1: int, in2: int, widths: Sequence[int]):
        super().__init__()
        self.in1 = int(in1)
        self.mlp = SharedMLP(in1 + in2, widths)

    @property
    def out_channels(self) -> int:
        return self.mlp.out_channels

    def forward(
        self, xyz1: Tensor, xyz2: Tensor, points1: Tensor | None, points2: Tensor, fused: bool = False
    ) -> Tensor:
        """``xyz1 (B,N,3)`` fine, ``xyz2 (B,S,3)`` coarse, ``points1 (B,N,C1)|None``, ``points2 (B,S,C2)``."""
        first = self.mlp.layers[0]
        w, b = first.folded() if fused else (first.linear.weight, first.linear.bias)
        batch, num = xyz1.shape[:2]
        with _fp32(xyz1.device):
            w = w.float()
            coarse = F.linear(points2.float(), w[:, self.in1 :])  # (B, S, C')
            if fused and xyz1.device.type != "cuda" and points2.shape[1] > 1:
                dist, idx = three_nn(xyz1, xyz2)
                return self._fused_blocks(coarse, idx, interpolation_weights(dist), points1, w, b.float())
            if points2.shape[1] == 1:
                h = coarse.expand(batch, num, coarse.shape[-1])
            else:
                dist, idx = three_nn(xyz1, xyz2)
                h = _interpolate(coarse, idx, interpolation_weights(dist))
            h = h + b.float()
            if points1 is not None:
                h = h + F.linear(points1.float(), w[:, : self.in1])
        if fused:
            h = h.relu()
        else:
            if first.bn is not None:
                h = first.bn(h.reshape(-1, h.shape[-1])).view(h.shape)
            h = F.relu(h)
        return self.mlp(h, fused=fused, start=1)

    def _fused_blocks(
        self, coarse: Tensor, idx: Tensor, weight: Tensor, points1: Tensor | None, w: Tensor, b: Tensor
    ) -> Tensor:
        """Fused CPU path, a block of fine points at a time (:data:`ROW_BLOCK_ELEMENTS`): interpolation of
        the projected coarse features ``(B,S,C')`` at ``idx``/``weight (B,N,k)``, bias, fine features'
        projection, ReLU and the remaining layers, without materialising any ``(B,N,C')`` intermediate."""
        batch, num, k = idx.shape
        device = coarse.device
        coarse_rows = coarse.reshape(-1, coarse.shape[-1])
        flat_idx = (idx + torch.arange(batch, device=device).view(-1, 1, 1) * coarse.shape[1]).view(-1, k)
        weight_rows = weight.reshape(-1, k)
        w_fine = w[:, : self.in1]
        fine_rows = points1.reshape(batch * num, -1) if points1 is not None else None
        rest = [(*layer.folded(), True) for layer in self.mlp.layers[1:]]

        def block_input(r0: int, r1: int) -> Tensor:
            with _fp32(device):
                h = coarse_rows.index_select(0, flat_idx[r0:r1, 0]).mul_(weight_rows[r0:r1, 0:1])
                for j in range(1, k):
                    h.addcmul_(coarse_rows.index_select(0, flat_idx[r0:r1, j]), weight_rows[r0:r1, j : j + 1])
                h.add_(b)
                if fine_rows is not None:
                    h = torch.addmm(h, fine_rows[r0:r1].float(), w_fine.t())
                return h.relu_()

        width = max(layer.linear.out_features for layer in self.mlp.layers)
        out = _blocked_rows(rest, batch * num, block_input, width, device)
        return out.view(batch, num, -1)


def _interpolate(coarse: Tensor, idx: Tensor, weight: Tensor) -> Tensor:
    out = None
    for k in range(idx.shape[-1]):
        term = index_points(coarse, idx[..., k]) * weight[..., k : k + 1]
        out = term if out is None else out + term
    assert out is not None
    return out
