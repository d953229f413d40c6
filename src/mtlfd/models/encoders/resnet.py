"""torchvision ResNets whose stem takes ``in_channels`` (3 per stacked frame) instead of RGB.

The paper (sec. 3.3) extracts features from the stack of 5 history frames + the current frame with a
ResNet-50. Pretrained weights are only ever read from a local file (never downloaded): the RGB stem
kernel is *inflated* across frames, i.e. repeated once per frame and divided by the number of frames,
so a static scene produces the same stem activations as the single-frame network did.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torchvision
from torch import nn

from mtlfd.models.encoders.stem import check_in_channels, replace_stem
from mtlfd.registries import ENCODERS

_ARCHS = {18: torchvision.models.resnet18, 34: torchvision.models.resnet34, 50: torchvision.models.resnet50}


def inflate_stem(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """Repeats an RGB stem kernel (out, 3, k, k) across ``in_channels // 3`` frames, scaled by 1/frames.

    Raises:
        ValueError: if ``in_channels`` is not a multiple of the kernel's channel count.
    """
    rgb = weight.shape[1]
    if in_channels % rgb:
        raise ValueError(f"cannot inflate a {rgb}-channel stem to {in_channels} channels (not a multiple)")
    frames = in_channels // rgb
    return weight.repeat(1, frames, 1, 1) / frames


class ResNetEncoder(nn.Module):
    """A torchvision ResNet trunk (no classifier) over stacked frames.

    Args:
        depth: 18, 34 or 50.
        in_channels: input channels, 3 per stacked RGB frame (18 for the paper's 6 frames).
        weights_path: optional local torchvision ``state_dict`` (``.pth``) of the same depth; a 3-channel
            stem is inflated across frames, an ``in_channels`` stem is loaded as is.

    Raises:
        ValueError: an unknown depth or an ``in_channels`` that is not 3 per stacked frame.
    """

    def __init__(self, depth: int, in_channels: int, weights_path: str | None = None) -> None:
        super().__init__()
        if depth not in _ARCHS:
            raise ValueError(f"resnet depth must be one of {sorted(_ARCHS)}, got {depth}")
        check_in_channels(f"resnet{depth}", in_channels)
        net = _ARCHS[depth](weights=None)
        self.depth = depth
        replace_stem(net, in_channels)  # conv1: 7x7, stride 2, 64 channels
        self.out_dim: int = net.fc.in_features
        self.spatial_dim: int = self.out_dim  # layer4 channels: 512 (18, 34) or 2048 (50)
        net.fc = nn.Identity()
        self.in_channels = in_channels
        self.net = net
        if weights_path:
            self.load_torchvision_weights(weights_path)

    def load_torchvision_weights(self, path: str | Path) -> None:
        """Loads a local torchvision ResNet ``state_dict`` (classifier dropped, stem inflated).

        Raises:
            FileNotFoundError: when ``path`` does not exist (nothing is downloaded).
            ValueError: when the file does not fit this encoder: missing or unexpected entries, or
                entries of another shape (e.g. another depth's weights), naming the file and examples.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"encoder weights_path {path} does not exist (weights are never downloaded)"
            )
        state = torch.load(path, map_location="cpu", weights_only=True)
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        if state["conv1.weight"].shape[1] != self.in_channels:
            state["conv1.weight"] = inflate_stem(state["conv1.weight"], self.in_channels)
        own = self.net.state_dict()
        missing = sorted(set(own) - set(state))
        unexpected = sorted(set(state) - set(own))
        reshaped = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
        if missing or unexpected or reshaped:
            problems = [
                f"{len(keys)} {what} (e.g. '{keys[0]}')"
                for keys, what in (
                    (missing, "missing"),
                    (unexpected, "unexpected"),
                    (reshaped, "of another shape"),
                )
                if keys
            ]
            raise ValueError(
                f"encoder weights_path {path} does not fit a ResNet-{self.depth} encoder: "
                f"{', '.join(problems)} entries; is it a torchvision resnet{self.depth} state_dict?"
            )
        self.net.load_state_dict(state)

    def forward_spatial(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, spatial_dim, H/32, W/32): layer4's map, before pooling."""
        net = self.net
        x = net.maxpool(net.relu(net.bn1(net.conv1(x))))
        return net.layer4(net.layer3(net.layer2(net.layer1(x))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, out_dim) globally pooled features."""
        return self.forward_spatial(x).mean((2, 3))


@ENCODERS.register("resnet18")
def resnet18(in_channels: int, weights_path: str | None = None) -> ResNetEncoder:
    """ResNet-18 trunk, ``out_dim`` 512."""
    return ResNetEncoder(18, in_channels, weights_path)


@ENCODERS.register("resnet34")
def resnet34(in_channels: int, weights_path: str | None = None) -> ResNetEncoder:
    """ResNet-34 trunk, ``out_dim`` 512."""
    return ResNetEncoder(34, in_channels, weights_path)


@ENCODERS.register("resnet50")
def resnet50(in_channels: int, weights_path: str | None = None) -> ResNetEncoder:
    """ResNet-50 trunk (the paper's encoder), ``out_dim`` 2048."""
    return ResNetEncoder(50, in_channels, weights_path)
