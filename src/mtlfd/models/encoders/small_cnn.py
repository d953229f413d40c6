"""A 5-layer CNN encoder for CPU work (tests, quickstart, the ablation grid on a laptop).

``small_cnn_s4`` is the same network with a stride-4 stem: its first layer does the downsampling of
two, so the costliest full-resolution layer runs on 4x fewer pixels, and the last layer keeps stride 1
so the final map (stride 32, e.g. 3x4 at 128x72) is the one ``small_cnn`` gives the spatial fusions.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtlfd.models.encoders.stem import check_in_channels
from mtlfd.registries import ENCODERS

#: The whole network's downsampling, whatever the stem's stride.
TOTAL_STRIDE = 32
#: Stem strides that divide :data:`TOTAL_STRIDE` with the four later layers at stride 2 or 1.
STEM_STRIDES = (2, 4, 8)


@ENCODERS.register("small_cnn")
class SmallCNN(nn.Module):
    """Five conv + BatchNorm + ReLU blocks, then global average pooling.

    The stem is a ``(stem_stride + 1)``-pixel kernel at ``stem_stride`` (3x3 at stride 2 by default, so
    neighbouring windows overlap by one pixel); each later 3x3 layer halves the map until the total
    stride reaches 32, then keeps it. ``forward_spatial`` returns the last block's map before pooling.

    Args:
        in_channels: input channels, 3 per stacked RGB frame.
        channels: output channels of the five conv layers; the last one is ``out_dim``.
        stem_stride: the first layer's stride, one of :data:`STEM_STRIDES`.

    Raises:
        ValueError: a wrong ``in_channels``, not 5 channel widths, or an unknown ``stem_stride``.
    """

    def __init__(
        self, in_channels: int, channels: Sequence[int] = (32, 64, 96, 128, 192), stem_stride: int = 2
    ) -> None:
        super().__init__()
        check_in_channels("small_cnn", in_channels)
        if len(channels) != 5:
            raise ValueError(f"small_cnn takes exactly 5 channel widths, got {list(channels)}")
        if stem_stride not in STEM_STRIDES:
            raise ValueError(f"small_cnn stem_stride must be one of {list(STEM_STRIDES)}, got {stem_stride}")
        layers: list[nn.Module] = []
        prev, stride, total = in_channels, stem_stride, 1
        for i, width in enumerate(channels):
            kernel = stride + 1 if i == 0 else 3
            layers.append(nn.Conv2d(prev, width, kernel, stride=stride, padding=kernel // 2, bias=False))
            layers += [nn.BatchNorm2d(width), nn.ReLU(inplace=True)]
            total *= stride
            stride = 2 if total < TOTAL_STRIDE else 1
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


@ENCODERS.register("small_cnn_s4")
def small_cnn_s4(in_channels: int, channels: Sequence[int] = (32, 64, 96, 128, 192)) -> SmallCNN:
    """``small_cnn`` with a 5x5 stride-4 stem (~2.5x fewer FLOPs, the same stride-32 map)."""
    return SmallCNN(in_channels, channels, stem_stride=4)
