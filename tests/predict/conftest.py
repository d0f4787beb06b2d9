"""Fixtures for the tracker tests: a tiny stand-in network with the ev2hands.model output contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from ev2hands.events.stream import EventStream


class FakeNet(nn.Module):
    """Output dict of ``ev2hands.model`` computed from simple statistics of the input points.

    ``transl[:, h] = (mean x', mean y', 0.5 + hand*0.1)`` so poses follow where the events are; presence is
    ``presence_logit`` for both hands; joints = transl + a fixed offset per joint; per-point seg = left for
    x' < 0 else right.
    """

    def __init__(self, in_channels: int = 5, presence_logit: float = 3.0, num_pca: int = 6) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.presence = presence_logit
        self.num_pca = num_pca
        self.dummy = nn.Parameter(torch.zeros(1))
        self.offsets = torch.linspace(0, 0.1, 21)[:, None] * torch.tensor([1.0, 0.5, 0.0])

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        B = points.shape[0]
        if points.ndim == 4:  # LNES (B, 2, H, W)
            m = points.flatten(2).mean(-1)
            stats = torch.stack([m[:, 0], m[:, 1]], -1)
        else:
            stats = points[..., :2].mean(1)
        transl = torch.stack(
            [torch.cat([stats, torch.full((B, 1), 0.5 + 0.1 * h)], -1) for h in range(2)], 1
        )  # (B,2,3)
        joints = transl[:, :, None, :] + self.offsets
        out = {
            "global_orient": torch.zeros(B, 2, 3) + stats[:, None, :1],
            "hand_pose": torch.zeros(B, 2, self.num_pca),
            "betas": torch.zeros(B, 2, 10),
            "transl": transl,
            "presence_logit": torch.full((B, 2), self.presence),
            "joints": joints,
            "vertices": transl[:, :, None, :].expand(B, 2, 778, 3).clone(),
        }
        if points.ndim == 3:
            x = points[..., 0]
            seg = torch.zeros(*x.shape, 4)
            seg[..., 1] = (x < 0).float() * 5
            seg[..., 2] = (x >= 0).float() * 5
            out["seg_logits"] = seg
        return out


@pytest.fixture
def fake_net() -> FakeNet:
    return FakeNet()


def make_stream(
    duration_us: int = 50_000,
    rate_per_ms: int = 3000,
    width: int = 346,
    height: int = 260,
    seed: int = 0,
    gaps: list[tuple[int, int]] | None = None,
    t0: int = 1_000,
) -> EventStream:
    """Uniform random events with a moving blob; ``gaps`` (start, end) µs hold no events."""
    rng = np.random.default_rng(seed)
    n = duration_us * rate_per_ms // 1000
    t = np.sort(rng.integers(t0, t0 + duration_us, n)).astype(np.int64)
    for a, b in gaps or []:
        t = t[(t < a) | (t >= b)]
    n = len(t)
    cx = width * (0.3 + 0.4 * (t - t0) / duration_us)
    x = np.clip(cx + rng.normal(0, 10, n), 0, width - 1).astype(np.uint16)
    y = np.clip(height / 2 + rng.normal(0, 10, n), 0, height - 1).astype(np.uint16)
    p = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8)
    return EventStream.from_arrays(x, y, t, p, width=width, height=height)
