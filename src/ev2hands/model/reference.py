"""Straightforward reference implementations (the baseline for tests and benchmarks).

The point ops here are written the obvious way, as the official code (yanx27's PointNet++ utilities) does:
a Python loop FPS (deterministic start 0), a ball query that sorts the full ``(B, S, N)`` index matrix, a
3-NN that sorts every row of the distance matrix. :func:`reference_forward` runs a whole
:class:`~ev2hands.model.Ev2HandsNet` with these ops and ``Conv2d``-style MLPs on ``(B, C, K, S)`` grouped
tensors — every scale samples, groups and concatenates ``[features, xyz − centroid]`` on its own, batch-norm
applied separately — using the network's own weights, so its outputs can be compared with the optimised
path. Not for training (inference only).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
from torch import Tensor

from ev2hands.model.pointnet2 import interpolation_weights, square_distance

if TYPE_CHECKING:
    from ev2hands.model.ev2hands_net import Ev2HandsNet
    from ev2hands.model.layers import PointwiseLayer, SetAbstraction, SharedMLP

__all__ = [
    "reference_ball_query",
    "reference_farthest_point_sample",
    "reference_forward",
    "reference_index_points",
    "reference_three_nn",
]


def reference_farthest_point_sample(xyz: Tensor, npoint: int) -> Tensor:
    """FPS as in yanx27 (a Python loop over ``npoint``), but seeded with index 0: ``(B, npoint)``."""
    batch, num, _ = xyz.shape
    centroids = torch.zeros(batch, npoint, dtype=torch.long)
    distance = torch.ones(batch, num) * 1e10
    farthest = torch.zeros(batch, dtype=torch.long)
    batch_indices = torch.arange(batch)
    for i in range(npoint):
        centroids[:, i] = farthest
        centroid = xyz[batch_indices, farthest, :].view(batch, 1, 3)
        dist = torch.sum((xyz - centroid) ** 2, -1)
        mask = dist < distance
        distance[mask] = dist[mask]
        farthest = torch.max(distance, -1)[1]
    return centroids


def reference_index_points(points: Tensor, idx: Tensor) -> Tensor:
    """``points (B, N, C)`` at ``idx (B, ...)`` by advanced indexing → ``(B, ..., C)``."""
    batch = points.shape[0]
    view_shape = [batch] + [1] * (idx.ndim - 1)
    repeat_shape = [1, *idx.shape[1:]]
    batch_indices = torch.arange(batch, dtype=torch.long).view(view_shape).repeat(repeat_shape)
    return points[batch_indices, idx, :]


def reference_ball_query(radius: float, nsample: int, xyz: Tensor, new_xyz: Tensor) -> Tensor:
    """Sort-based ball query (yanx27): out-of-ball indices set to N, full sort, first ``nsample``, pad."""
    batch, num, _ = xyz.shape
    rows = new_xyz.shape[1]
    group_idx = torch.arange(num, dtype=torch.long).view(1, 1, num).repeat([batch, rows, 1])
    sqrdists = square_distance(new_xyz, xyz)
    group_idx[sqrdists > radius**2] = num
    group_idx = group_idx.sort(dim=-1)[0][:, :, :nsample]
    if group_idx.shape[-1] < nsample:  # fewer points than nsample
        pad = torch.full((batch, rows, nsample - group_idx.shape[-1]), num, dtype=torch.long)
        group_idx = torch.cat([group_idx, pad], -1)
    group_first = group_idx[:, :, 0].view(batch, rows, 1).repeat([1, 1, nsample])
    group_first[group_first == num] = 0
    mask = group_idx == num
    group_idx[mask] = group_first[mask]
    return group_idx


def reference_three_nn(xyz1: Tensor, xyz2: Tensor) -> tuple[Tensor, Tensor]:
    """3-NN by a full stable sort of every distance row: ``(dist, idx)`` ``(B, N, min(3, S))``."""
    dists = square_distance(xyz1, xyz2)
    dists, idx = dists.sort(dim=-1, stable=True)
    k = min(3, xyz2.shape[1])
    return dists[:, :, :k], idx[:, :, :k]


# ----------------------------------------------------------------------------------------------------------
# The whole network, Conv2d style.


def _conv_bn_relu(x: Tensor, layer: PointwiseLayer, relu: bool = True) -> Tensor:
    """1×1 conv on ``(B, C, K, S)`` (or ``(B, C, N)``) with the layer's weights, eval BN, ReLU."""
    weight = layer.linear.weight
    if x.ndim == 4:
        y = F.conv2d(x, weight[:, :, None, None], layer.linear.bias)
    else:
        y = F.conv1d(x, weight[:, :, None], layer.linear.bias)
    if layer.bn is not None:
        bn = layer.bn
        y = F.batch_norm(y, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)
    return F.relu(y) if relu and layer.relu else y


def _mlp(x: Tensor, mlp: SharedMLP) -> Tensor:
    for layer in mlp.layers:
        x = _conv_bn_relu(x, layer)
    return x


def _sa_msg(xyz: Tensor, points: Tensor, sa: SetAbstraction) -> tuple[Tensor, Tensor]:
    """yanx27 MSG: FPS, then per scale ball query + group ``[features, xyz_rel]`` + conv MLP + max."""
    fps_idx = reference_farthest_point_sample(xyz, sa.npoint)
    new_xyz = reference_index_points(xyz, fps_idx)
    outs = []
    for radius, nsample, mlp in zip(sa.radii, sa.nsamples, sa.mlps):
        group_idx = reference_ball_query(radius, nsample, xyz, new_xyz)
        grouped_xyz = reference_index_points(xyz, group_idx) - new_xyz[:, :, None, :]
        grouped = torch.cat([reference_index_points(points, group_idx), grouped_xyz], dim=-1)
        grouped = grouped.permute(0, 3, 2, 1)  # (B, C, K, S)
        outs.append(torch.max(_mlp(grouped, mlp), 2)[0])  # (B, C', S)
    return new_xyz, torch.cat(outs, 1).permute(0, 2, 1)


def _sa_all(xyz: Tensor, points: Tensor, mlp: SharedMLP) -> Tensor:
    grouped = torch.cat([points, xyz], dim=-1).unsqueeze(1).permute(0, 3, 2, 1)  # (B, C, N, 1)
    return torch.max(_mlp(grouped, mlp), 2)[0].squeeze(-1)  # (B, C')


def _fp(xyz1: Tensor, xyz2: Tensor, points1: Tensor | None, points2: Tensor, mlp: SharedMLP) -> Tensor:
    batch, num, _ = xyz1.shape
    if xyz2.shape[1] == 1:
        interpolated = points2.repeat(1, num, 1)
    else:
        dists, idx = reference_three_nn(xyz1, xyz2)
        weight = interpolation_weights(dists)
        interpolated = torch.sum(reference_index_points(points2, idx) * weight.view(batch, num, -1, 1), dim=2)
    new = interpolated if points1 is None else torch.cat([points1, interpolated], dim=-1)
    return _mlp(new.permute(0, 2, 1), mlp).permute(0, 2, 1)


def _head(x: Tensor, head: Any) -> Tensor:
    """Per-point head ``Linear → ReLU → BN → (Dropout) → Linear [→ BN]`` as conv1d on ``(B, C, N)``."""
    h = x.permute(0, 2, 1)
    for layer in head.layers:
        h = F.conv1d(h, layer.linear.weight[:, :, None], layer.linear.bias)
        if layer.relu:
            h = F.relu(h)
        if layer.bn is not None:
            bn = layer.bn
            h = F.batch_norm(h, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)
    return h.permute(0, 2, 1)


@torch.no_grad()
def reference_forward(net: Ev2HandsNet, points: Tensor) -> dict[str, Tensor]:
    """Straightforward eval-mode forward of ``net`` on ``points (B, N, C)`` with its weights.

    Returns the same keys as ``net.forward`` (``seg_logits``, parameters, ``joints``, ``vertices``, ...).
    """
    if net.training:
        raise ValueError("reference_forward is an eval-mode reference: call net.eval() first")
    xyz = points[..., :3].contiguous()
    l1_xyz, l1 = _sa_msg(xyz, points, net.sa1)
    l2_xyz, l2 = _sa_msg(l1_xyz, l1, net.sa2)
    l3 = _sa_all(l2_xyz, l2, net.sa3.mlp)[:, None, :]  # (B, 1, C)
    l3_xyz = torch.zeros(points.shape[0], 1, 3)
    l2 = _fp(l2_xyz, l3_xyz, l2, l3, net.fp3.mlp)
    l1 = _fp(l1_xyz, l2_xyz, l1, l2, net.fp2.mlp)
    feats = _fp(xyz, l1_xyz, None, l1, net.fp1.mlp)  # (B, N, F)
    seg_logits = _head(feats, net.seg_head)
    raws = []
    for hand in range(2):
        if net.attention_kind in ("feature_wise", "feature_wise_concat"):
            query = _head(feats, net.query[hand])  # (B, N, F)
            scores = torch.bmm(seg_logits.transpose(1, 2), query) / (seg_logits.shape[-1] ** 0.5)
            attn = torch.softmax(scores, dim=1)  # (B, 4, F)
            hand_feats = torch.bmm(feats, attn.transpose(1, 2))  # (B, N, 4)
            if net.attention_kind == "feature_wise_concat":
                hand_feats = torch.cat([feats, hand_feats], dim=-1)  # (B, N, F + 4)
        else:
            hand_feats = feats
        reg = net.regressors[hand]
        r_xyz, r_feats = _sa_msg(xyz, hand_feats, reg.sa)
        glob = _sa_all(r_xyz, r_feats, reg.sa_all.mlp)  # (B, C)
        raws.append(_head(glob[:, None, :], reg.head)[:, 0])
    out = net.decode(torch.stack(raws, 1))
    out["seg_logits"] = seg_logits
    return out
