"""Shared helpers of the model tests (small clouds keep them fast)."""

from __future__ import annotations

import pytest
import torch


def make_points(batch: int, num: int, channels: int = 5, seed: int = 0) -> torch.Tensor:
    """An EC-like cloud ``(B, N, C)``: x', y', t' in [-1, 1], then small integer counts (or ±1 polarity)."""
    gen = torch.Generator().manual_seed(seed)
    xyz = torch.rand(batch, num, 3, generator=gen) * 2 - 1
    if channels == 4:
        extra = torch.randint(0, 2, (batch, num, 1), generator=gen).float() * 2 - 1
    else:
        extra = torch.randint(0, 3, (batch, num, channels - 3), generator=gen).float()
    return torch.cat([xyz, extra], dim=-1)


def randomize_for_comparison(net: torch.nn.Module, seed: int = 0) -> None:
    """Non-trivial BN statistics and a normal last layer, so output comparisons are meaningful."""
    gen = torch.Generator().manual_seed(seed)
    for module in net.modules():
        if isinstance(module, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            n = module.num_features
            module.running_mean.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)
            module.running_var.copy_(torch.rand(n, generator=gen) * 1.5 + 0.5)
            module.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
            module.bias.data.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)
    heads = [reg.head.last for reg in getattr(net, "regressors", [])] or list(getattr(net, "heads", []))
    for last in heads:
        torch.nn.init.normal_(last.weight, std=0.3 / last.in_features**0.5, generator=gen)


@pytest.fixture(autouse=True)
def _two_threads() -> None:
    torch.set_num_threads(2)
