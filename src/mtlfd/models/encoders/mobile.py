"""torchvision's CPU-efficient families as stacked-frame encoders, from random initialisation.

``mobilenet_v3_small``, ``mobilenet_v3_large``, ``regnet_y_400mf`` and ``efficientnet_b0`` trade
FLOPs for accuracy better than a ResNet on a CPU (issue 26 ranks them by accuracy per CPU-second).
Each is the torchvision network up to its global pooling, with the first convolution widened to
``in_channels`` (3 per stacked frame). No weights are ever loaded or downloaded.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import torch
import torchvision
from torch import nn

from mtlfd.models.encoders.stem import check_in_channels, replace_stem
from mtlfd.registries import ENCODERS

#: Registry key -> torchvision constructor. Every one of them is ``children up to "avgpool"`` + a
#: classifier, which is what lets one class wrap them all.
FAMILIES: dict[str, Callable[..., nn.Module]] = {
    "mobilenet_v3_small": torchvision.models.mobilenet_v3_small,
    "mobilenet_v3_large": torchvision.models.mobilenet_v3_large,
    "regnet_y_400mf": torchvision.models.regnet_y_400mf,
    "efficientnet_b0": torchvision.models.efficientnet_b0,
}


class TorchvisionEncoder(nn.Module):
    """A torchvision network's convolutional trunk (everything before its ``avgpool``) over stacked frames.

    ``forward_spatial`` returns the trunk's map (stride 32) for spatial fusions.

    Args:
        arch: a key of :data:`FAMILIES`.
        in_channels: input channels, 3 per stacked RGB frame (18 for the paper's 6 frames).

    Raises:
        ValueError: an unknown ``arch`` (listing the valid ones) or a wrong ``in_channels``.
    """

    def __init__(self, arch: str, in_channels: int) -> None:
        super().__init__()
        if arch not in FAMILIES:
            raise ValueError(f"unknown torchvision encoder family {arch!r}; valid: {', '.join(FAMILIES)}")
        check_in_channels(arch, in_channels)
        children = list(FAMILIES[arch](weights=None).named_children())
        pool = [name for name, _ in children].index("avgpool")
        self.trunk = nn.Sequential(OrderedDict(children[:pool]))
        replace_stem(self.trunk, in_channels)
        # the trunk ends in a 1x1 convolution (+ norm, activation) whose width is the feature size
        last = [m for m in self.trunk.modules() if isinstance(m, nn.Conv2d)][-1]
        self.arch = arch
        self.in_channels = in_channels
        self.out_dim: int = last.out_channels
        self.spatial_dim: int = last.out_channels

    def forward_spatial(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, spatial_dim, ~H/32, ~W/32): the trunk's map, before pooling."""
        return self.trunk(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, out_dim) globally average-pooled features."""
        return self.trunk(x).mean((2, 3))


def _factory(arch: str) -> Callable[[int], TorchvisionEncoder]:
    """The registry entry for one family (a named function, so configs list ``in_channels`` only)."""

    def build(in_channels: int) -> TorchvisionEncoder:
        return TorchvisionEncoder(arch, in_channels)

    build.__name__ = build.__qualname__ = arch
    build.__doc__ = f"torchvision {arch} trunk over stacked frames, random init."
    return build


for _arch in FAMILIES:
    ENCODERS.register(_arch, _factory(_arch))
