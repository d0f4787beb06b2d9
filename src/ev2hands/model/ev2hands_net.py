"""The Ev2Hands network (paper Sec. 3.3): PointNet++ backbone, segmentation, feature-wise attention and
one mini-PointNet++ regressor per hand. See docs/model.md for the layer table and the deviations from the
official code."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import torch
from torch import Tensor, nn

from ev2hands.model.hand_head import HandRegressionNet
from ev2hands.model.layers import FeaturePropagation, GlobalSetAbstraction, MLPHead, SetAbstraction
from ev2hands.model.pointnet2 import ball_query_multi, farthest_point_sample, index_points

__all__ = ["ATTENTIONS", "SIZES", "Ev2HandsNet", "FeatureWiseAttention", "NetSpec"]

#: ``feature_wise``: the paper's regressors read ``H (B,N,d_s)`` (Eq. 3); ``feature_wise_concat``: they read
#: ``[F ‖ H] (B,N,D+d_s)``, the event features with the hand's attention output appended; ``none``: ``F``.
ATTENTIONS = ("feature_wise", "feature_wise_concat", "none")


@dataclass(frozen=True)
class SASpec:
    """One SA-MSG layer: centroids, radii (normalised units), neighbours and MLP widths per scale."""

    npoint: int
    radii: tuple[float, ...]
    nsamples: tuple[int, ...]
    mlps: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class NetSpec:
    """All widths of an :class:`Ev2HandsNet` (a ``size`` preset, then the overrides)."""

    sa1: SASpec
    sa2: SASpec
    sa3: tuple[int, ...]
    fp3: tuple[int, ...]
    fp2: tuple[int, ...]
    fp1: tuple[int, ...]
    seg_hidden: int
    query_dim: int
    reg_sa: SASpec
    reg_global: tuple[int, ...]
    reg_hidden: int
    seg_dropout: float = 0.3
    query_dropout: float = 0.1
    reg_dropout: float = 0.3


SIZES: dict[str, NetSpec] = {
    # Official TEHNet widths (ev2hands_official.md §3).
    "paper": NetSpec(
        sa1=SASpec(512, (0.1, 0.2, 0.4), (32, 64, 128), ((32, 32, 64), (64, 64, 128), (64, 96, 128))),
        sa2=SASpec(128, (0.4, 0.8), (64, 128), ((128, 128, 256), (128, 196, 256))),
        sa3=(256, 512, 1024),
        fp3=(256, 256),
        fp2=(256, 128),
        fp1=(128, 128, 256),
        seg_hidden=256,
        query_dim=256,
        reg_sa=SASpec(128, (0.4, 0.8), (64, 128), ((128, 128, 256), (128, 196, 256))),
        reg_global=(256, 512),
        reg_hidden=1024,
    ),
    # CPU-trainable: 4× fewer centroids, 4× fewer neighbours, narrower; 32-d per-point features (the
    # per-point work at N = 2048 dominates a net this small).
    "small": NetSpec(
        sa1=SASpec(128, (0.1, 0.2, 0.4), (8, 16, 32), ((16, 16, 32), (16, 16, 32), (32, 32, 64))),
        sa2=SASpec(32, (0.4, 0.8), (16, 32), ((64, 64, 128), (64, 64, 128))),
        sa3=(128, 256),
        fp3=(128,),
        fp2=(64,),
        fp1=(32,),
        seg_hidden=32,
        query_dim=32,
        reg_sa=SASpec(32, (0.4, 0.8), (16, 32), ((32, 32, 64), (32, 32, 64))),
        reg_global=(128, 128),
        reg_hidden=256,
        seg_dropout=0.0,  # per-point dropout costs more than it helps a net this small (CPU RNG)
        query_dropout=0.0,
    ),
}


class FeatureWiseAttention(nn.Module):
    """Eq. 3: ``H = F · softmax(Qᵀ S / √d_s)`` with the softmax over the ``d_s`` segmentation classes.

    ``query (B,N,D)``, ``keys`` = segmentation logits ``(B,N,d_s)``, ``values`` = event features ``(B,N,D)``;
    returns ``H (B,N,d_s)`` (a ``d_s``-dim feature per point) and the attention ``A (B,d_s,D)``, which sums
    to 1 over its class axis (dim 1) for every feature channel.
    """

    def forward(self, query: Tensor, keys: Tensor, values: Tensor) -> tuple[Tensor, Tensor]:
        scores = torch.bmm(keys.transpose(1, 2), query)  # (B, d_s, D)
        return self._attend(scores, keys.shape[-1], values)

    def forward_factored(
        self, keys_hidden: Tensor, weight: Tensor, bias: Tensor, keys: Tensor, values: Tensor
    ) -> tuple[Tensor, Tensor]:
        """:meth:`forward` with ``query = hidden @ weight.T + bias`` never formed: ``Sᵀ Q = (Sᵀ hidden) Wᵀ
        + (Sᵀ 1) bᵀ`` (exact algebra; the ``N × D × D`` product of the query's last layer is skipped).

        ``keys_hidden = Sᵀ hidden (B, d_s, D_h)`` (:meth:`~ev2hands.model.layers.MLPHead.fused_keyed_hidden`),
        ``weight (D, D_h)``, ``bias (D,)``, ``keys (B, N, d_s)``, ``values (B, N, D)``.
        """
        scores = torch.matmul(keys_hidden.float(), weight.t().float())
        scores = scores + keys.float().sum(1)[:, :, None] * bias.float()
        return self._attend(scores, keys.shape[-1], values)

    @staticmethod
    def _attend(scores: Tensor, d_s: int, values: Tensor) -> tuple[Tensor, Tensor]:
        attn = torch.softmax(scores.float() / (d_s**0.5), dim=1).to(values.dtype)
        return torch.bmm(values, attn.transpose(1, 2)), attn


class HandRegressor(nn.Module):
    """Mini-PointNet++ (SA-MSG → group-all SA) on one hand's point features, then an MLP → raw outputs."""

    def __init__(self, in_channels: int, spec: NetSpec, raw_dim: int, context_dim: int = 0):
        super().__init__()
        s = spec.reg_sa
        self.sa = SetAbstraction(s.npoint, s.radii, s.nsamples, in_channels, s.mlps)
        self.sa_all = GlobalSetAbstraction(self.sa.out_channels, spec.reg_global)
        self.context_dim = int(context_dim)
        self.head = MLPHead(
            self.sa_all.out_channels + self.context_dim, [spec.reg_hidden], raw_dim, dropout=spec.reg_dropout
        )

    def forward(
        self,
        xyz: Tensor,
        feats: Tensor,
        new_xyz: Tensor,
        groups: list[Tensor],
        fused: bool = False,
        context: Tensor | None = None,
    ) -> Tensor:
        """``context (B, context_dim)``: a global feature appended to the head input (``global_context``)."""
        h = self.sa_all(new_xyz, self.sa(xyz, feats, new_xyz, groups, fused=fused), fused=fused)
        if context is not None:
            h = torch.cat([h, context.to(h.dtype)], dim=-1)
        return self.head(h, fused=fused)


def _spec_with_overrides(size: str, overrides: dict[str, Any]) -> NetSpec:
    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
    spec = SIZES[size]
    sa = {
        k: overrides.pop(k)
        for k in ("sa1_npoint", "sa2_npoint", "reg_npoint")
        if overrides.get(k) is not None
    }
    if "sa1_npoint" in sa:
        spec = replace(spec, sa1=replace(spec.sa1, npoint=int(sa["sa1_npoint"])))
    if "sa2_npoint" in sa:
        spec = replace(spec, sa2=replace(spec.sa2, npoint=int(sa["sa2_npoint"])))
    if "reg_npoint" in sa:
        spec = replace(spec, reg_sa=replace(spec.reg_sa, npoint=int(sa["reg_npoint"])))
    for key in ("seg_hidden", "query_dim", "reg_hidden"):
        if overrides.get(key) is not None:
            spec = replace(spec, **{key: int(overrides.pop(key))})
    for key in ("seg_dropout", "query_dropout", "reg_dropout"):
        if overrides.get(key) is not None:
            spec = replace(spec, **{key: float(overrides.pop(key))})
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides:
        raise ValueError(f"unknown Ev2HandsNet width override(s): {sorted(overrides)}")
    return spec


class Ev2HandsNet(HandRegressionNet):
    """Ev2Hands: event points ``(B, N, C)`` → segmentation and both hands' MANO parameters and meshes.

    Channels 0..2 of the input are ``(x', y', t') ∈ [-1, 1]`` (the geometry for sampling and grouping); all
    ``C`` channels are point features (EC: ``x', y', t', P, N``, ``in_channels=5``; raw events:
    ``x', y', t', p``, ``in_channels=4``). ``forward`` returns ``seg_logits (B,N,num_classes)``,
    ``global_orient (B,2,3)``, ``hand_pose (B,2,P)``, ``betas (B,2,10)``, ``transl (B,2,3)`` [m],
    ``presence_logit (B,2)`` (if ``presence``), ``joints (B,2,21,3)``, ``vertices (B,2,778,3)`` [m], hands
    [left, right]; with ``rotation="rot6d"`` also ``rot6d (B,2,6)``. ``attention`` (:data:`ATTENTIONS`): the
    regressors read ``H`` (``"feature_wise"``, the paper), ``[F ‖ H]`` (``"feature_wise_concat"``) or ``F``
    (``"none"``). ``seg_key_grad=False`` detaches the segmentation logits where the attention uses them as
    keys (the regression gradients then no longer reach the segmentation head; the paper: ``True``).
    ``global_context=True`` appends the backbone's global feature (the group-all SA output) to each
    regressor head's input (the paper: ``False``).

    Width overrides (``None`` = the preset): ``sa1_npoint``, ``sa2_npoint``, ``reg_npoint``, ``seg_hidden``,
    ``query_dim``, ``reg_hidden``, ``seg_dropout``, ``query_dropout``, ``reg_dropout``.
    """

    def __init__(
        self,
        in_channels: int = 5,
        size: str = "paper",
        attention: str = "feature_wise",
        rotation: str = "axis_angle",
        num_pca_comps: int = 6,
        num_classes: int = 4,
        presence: bool = True,
        hand_model_path: str | None = None,
        seg_key_grad: bool = True,
        global_context: bool = False,
        sa1_npoint: int | None = None,
        sa2_npoint: int | None = None,
        reg_npoint: int | None = None,
        seg_hidden: int | None = None,
        query_dim: int | None = None,
        reg_hidden: int | None = None,
        seg_dropout: float | None = None,
        query_dropout: float | None = None,
        reg_dropout: float | None = None,
    ) -> None:
        super().__init__(rotation, num_pca_comps, presence, hand_model_path)
        if not isinstance(in_channels, int) or in_channels < 3:
            raise ValueError(f"in_channels must be an int >= 3 (x', y', t' first), got {in_channels!r}")
        if attention not in ATTENTIONS:
            raise ValueError(f"attention must be one of {list(ATTENTIONS)}, got {attention!r}")
        if not isinstance(num_classes, int) or num_classes < 1:
            raise ValueError(f"num_classes must be a positive int, got {num_classes!r}")
        spec = _spec_with_overrides(
            size,
            dict(
                sa1_npoint=sa1_npoint,
                sa2_npoint=sa2_npoint,
                reg_npoint=reg_npoint,
                seg_hidden=seg_hidden,
                query_dim=query_dim,
                reg_hidden=reg_hidden,
                seg_dropout=seg_dropout,
                query_dropout=query_dropout,
                reg_dropout=reg_dropout,
            ),
        )
        self.spec = spec
        self.in_channels = in_channels
        self.size = size
        self.attention_kind = attention
        self.num_classes = num_classes
        self.seg_key_grad = bool(seg_key_grad)
        self.global_context = bool(global_context)
        self._fuse = True

        s1, s2 = spec.sa1, spec.sa2
        self.sa1 = SetAbstraction(s1.npoint, s1.radii, s1.nsamples, in_channels, s1.mlps)
        self.sa2 = SetAbstraction(s2.npoint, s2.radii, s2.nsamples, self.sa1.out_channels, s2.mlps)
        self.sa3 = GlobalSetAbstraction(self.sa2.out_channels, spec.sa3)
        self.fp3 = FeaturePropagation(self.sa2.out_channels, self.sa3.out_channels, spec.fp3)
        self.fp2 = FeaturePropagation(self.sa1.out_channels, self.fp3.out_channels, spec.fp2)
        self.fp1 = FeaturePropagation(0, self.fp2.out_channels, spec.fp1)
        feat = self.fp1.out_channels
        self.feature_dim = feat
        self.seg_head = MLPHead(feat, [spec.seg_hidden], num_classes, dropout=spec.seg_dropout)
        if attention in ("feature_wise", "feature_wise_concat"):
            # Per-point (k=1) query MLPs: the official k=3 conv runs along the random point order.
            self.query = nn.ModuleList(
                MLPHead(feat, [spec.query_dim], feat, dropout=spec.query_dropout, final_bn=True)
                for _ in range(2)
            )
            self.attention = FeatureWiseAttention()
            reg_in = num_classes + (feat if attention == "feature_wise_concat" else 0)
        else:
            self.query = None
            self.attention = None
            reg_in = feat
        context_dim = self.sa3.out_channels if self.global_context else 0
        self.regressors = nn.ModuleList(
            HandRegressor(reg_in, spec, self.raw_dim, context_dim=context_dim) for _ in range(2)
        )
        for reg in self.regressors:
            self.init_last_layer(reg.head.last)

    # ------------------------------------------------------------------------------------------------------
    @property
    def min_points(self) -> int:
        """Fewest input points a cloud may have (the largest number of centroids sampled from it)."""
        return max(self.spec.sa1.npoint, self.spec.reg_sa.npoint)

    def fuse_for_inference(self, enabled: bool = True) -> Ev2HandsNet:
        """Use (default) or not the fused inference path (folded BN, blocked grouped MLPs) in eval mode
        with gradients off. Both paths compute the same function (±1e-4). Returns ``self``."""
        self._fuse = bool(enabled)
        return self

    def _check_points(self, points: Tensor) -> None:
        if not isinstance(points, Tensor) or points.ndim != 3 or not points.is_floating_point():
            raise ValueError(
                f"points must be a float tensor of shape (B, N, {self.in_channels}), got "
                f"{getattr(points, 'shape', type(points).__name__)} {getattr(points, 'dtype', '')}"
            )
        if points.shape[-1] != self.in_channels:
            raise ValueError(
                f"points have {points.shape[-1]} channels, this network expects in_channels="
                f"{self.in_channels} (EC: 5 = x',y',t',P,N; raw: 4 = x',y',t',p)"
            )
        if points.shape[1] < self.min_points:
            raise ValueError(
                f"points have N={points.shape[1]} points, this network needs at least {self.min_points}"
            )

    def forward(self, points: Tensor) -> dict[str, Tensor]:
        """``points (B, N, in_channels)`` → output dict (see the class docstring)."""
        self._check_points(points)
        fused = self._fuse and not self.training and not torch.is_grad_enabled()
        points = points.contiguous()
        xyz = points[..., :3].contiguous()
        spec = self.spec
        reg_s = spec.reg_sa
        # One FPS on the input serves SA1 and both regressors (FPS from index 0 is prefix-consistent), and one
        # blocked distance pass answers all their ball queries.
        idx0 = farthest_point_sample(xyz, self.min_points)
        c0 = index_points(xyz, idx0)
        reg_specs = [(reg_s.npoint, r, k) for r, k in zip(reg_s.radii, reg_s.nsamples)]
        groups0 = ball_query_multi(xyz, c0, self.sa1.specs() + reg_specs)
        g1, g_reg = groups0[: len(spec.sa1.radii)], groups0[len(spec.sa1.radii) :]
        l1_xyz = c0[:, : spec.sa1.npoint]
        l1 = self.sa1(xyz, points, l1_xyz, g1, fused=fused)
        l2_xyz = index_points(l1_xyz, farthest_point_sample(l1_xyz, spec.sa2.npoint))
        l2 = self.sa2(l1_xyz, l1, l2_xyz, ball_query_multi(l1_xyz, l2_xyz, self.sa2.specs()), fused=fused)
        l3 = self.sa3(l2_xyz, l2, fused=fused)[:, None, :]  # (B, 1, C)
        l2 = self.fp3(l2_xyz, l2_xyz[:, :1], l2, l3, fused=fused)
        l1 = self.fp2(l1_xyz, l2_xyz, l1, l2, fused=fused)
        feats = self.fp1(xyz, l1_xyz, None, l1, fused=fused)  # (B, N, F)
        seg_logits = self.seg_head(feats, fused=fused)
        reg_xyz = c0[:, : reg_s.npoint]
        keys = seg_logits if self.seg_key_grad else seg_logits.detach()
        context = l3[:, 0] if self.global_context else None
        raws = []
        for hand in range(2):
            if self.query is not None and self.attention is not None and fused:
                keyed, w_q, b_q = self.query[hand].fused_keyed_hidden(feats, keys)
                hand_feats, _ = self.attention.forward_factored(keyed, w_q, b_q, keys, feats)
            elif self.query is not None and self.attention is not None:
                hand_feats, _ = self.attention(self.query[hand](feats, fused=fused), keys, feats)
            else:
                hand_feats = feats
            if self.attention_kind == "feature_wise_concat":
                hand_feats = torch.cat([feats, hand_feats.to(feats.dtype)], dim=-1)  # [F ‖ H]
            raws.append(self.regressors[hand](xyz, hand_feats, reg_xyz, g_reg, fused=fused, context=context))
        out = self.decode(torch.stack(raws, 1))
        out["seg_logits"] = seg_logits
        return out
