"""LNES baseline (EventHands-style): a 2-channel LNES image → a ResNet-18-style CNN → both hands.

Written here (torchvision is not a dependency). ResNet-18 layout: 7×7/2 stem conv → BN → ReLU → 3×3/2 max
pool → 4 stages of 2 basic blocks (widths ``w, 2w, 4w, 8w``; stride 2 from the second stage, 1×1
projection shortcuts where the shape changes) → global average pool → one linear head per hand (no weight
sharing, small-initialised, on top of :class:`~ev2hands.model.hand_head.HandRegressionNet`'s output
prior). ``size="paper"``: ``w = 64`` (11.2 M backbone parameters, as ResNet-18); ``size="small"``:
``w = 16`` for CPU runs. Any image size works (global pooling). No segmentation output.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ev2hands.model.hand_head import HandRegressionNet

__all__ = ["LNES_SIZES", "LNESNet"]

LNES_SIZES = {"paper": 64, "small": 16}


class BasicBlock(nn.Module):
    """ResNet basic block: two 3×3 conv-BN, identity or 1×1 projection shortcut, ReLU."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out)
            )
        nn.init.zeros_(self.bn2.weight)  # each residual branch starts at zero (identity blocks)

    def forward(self, x: Tensor) -> Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(y)) + self.shortcut(x))


class LNESNet(HandRegressionNet):
    """LNES image ``(B, in_channels, H, W)`` → the hand outputs of ``Ev2HandsNet`` without ``seg_logits``.

    ``width`` overrides the preset's base width ``w``.
    """

    def __init__(
        self,
        in_channels: int = 2,
        size: str = "paper",
        rotation: str = "axis_angle",
        num_pca_comps: int = 6,
        presence: bool = True,
        hand_model_path: str | None = None,
        width: int | None = None,
    ) -> None:
        super().__init__(rotation, num_pca_comps, presence, hand_model_path)
        if size not in LNES_SIZES:
            raise ValueError(f"size must be one of {sorted(LNES_SIZES)}, got {size!r}")
        if not isinstance(in_channels, int) or in_channels < 1:
            raise ValueError(f"in_channels must be a positive int, got {in_channels!r}")
        w = LNES_SIZES[size] if width is None else int(width)
        if w < 1:
            raise ValueError(f"width must be a positive int, got {width!r}")
        self.in_channels = in_channels
        self.size = size
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, w, 7, 2, 3, bias=False),
            nn.BatchNorm2d(w),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        stages = []
        c_in = w
        for i, c_out in enumerate((w, 2 * w, 4 * w, 8 * w)):
            stride = 1 if i == 0 else 2
            stages.append(nn.Sequential(BasicBlock(c_in, c_out, stride), BasicBlock(c_out, c_out, 1)))
            c_in = c_out
        self.stages = nn.Sequential(*stages)
        self.heads = nn.ModuleList(nn.Linear(c_in, self.raw_dim) for _ in range(2))
        for head in self.heads:
            self.init_last_layer(head)
        self.feature_dim = c_in

    def forward(self, image: Tensor) -> dict[str, Tensor]:
        """``image (B, in_channels, H, W)`` LNES (channel 0 ON, 1 OFF) → output dict."""
        if not isinstance(image, Tensor) or image.ndim != 4 or not image.is_floating_point():
            raise ValueError(
                f"image must be a float tensor of shape (B, {self.in_channels}, H, W), got "
                f"{getattr(image, 'shape', type(image).__name__)}"
            )
        if image.shape[1] != self.in_channels:
            raise ValueError(f"image has {image.shape[1]} channels, this network expects {self.in_channels}")
        h = self.stages(self.stem(image)).mean(dim=(2, 3))
        raw = torch.stack([head(h) for head in self.heads], dim=1)
        return self.decode(raw)
