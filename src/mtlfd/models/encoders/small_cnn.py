"""A 5-layer CNN encoder for CPU work (tests, quickstart, the ablation grid on a laptop)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtlfd.registries import ENCODERS


@ENCODERS.register("small_cnn")
class SmallCNN(nn.Module):
    """Five stride-2 3x3 conv + BatchNorm + ReLU blocks, then global average pooling.

    ``forward_spatial`` returns the last block's map before pooling (for spatial fusions).

    Args:
        in_channels: input channels, 3 per stacked RGB frame.
        channels: output channels of the five conv layers; the last one is ``out_dim``.
    """

    def __init__(self, in_channels: int, channels: Sequence[int] = (32, 64, 96, 128, 192)) -> None:
        super().__init__()
        if len(channels) != 5:
            raise ValueError(f"small_cnn takes exactly 5 channel widths, got {list(channels)}")
        layers: list[nn.Module] = []
        prev = in_channels
        for width in channels:
            layers += [nn.Conv2d(prev, width, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(width)]
            layers.append(nn.ReLU(inplace=True))
            prev = width
        self.features = nn.Sequential(*layers)
        self.in_channels = in_channels
        self.out_dim: int = prev
        self.spatial_dim: int = prev

    def forward_spatial(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, spatial_dim, ~H/32, ~W/32): the last conv block's map."""
        return self.features(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, out_dim), the map globally average-pooled."""
        return self.features(x).mean((2, 3))
