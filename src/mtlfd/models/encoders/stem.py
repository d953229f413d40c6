"""The stem that takes stacked frames: every encoder's first convolution reads 3 channels per frame.

Shared by every encoder family, so a wrong ``in_channels`` gets the same one-sentence error everywhere
and a torchvision network becomes a stacked-frame encoder the same way whatever its family.
"""

from __future__ import annotations

from numbers import Integral

from torch import nn


def check_in_channels(encoder: str, in_channels: int) -> None:
    """Rejects an ``in_channels`` that is not 3 per stacked RGB frame, before anything is built.

    Raises:
        ValueError: ``in_channels`` is not a positive multiple of 3.
    """
    if (
        isinstance(in_channels, bool)
        or not isinstance(in_channels, Integral)
        or in_channels < 3
        or in_channels % 3
    ):
        raise ValueError(
            f"encoder {encoder} takes 3 channels per stacked RGB frame (18 for 6 frames), "
            f"but got in_channels={in_channels!r}"
        )


def replace_stem(net: nn.Module, in_channels: int) -> nn.Conv2d:
    """Replaces the first ``nn.Conv2d`` of ``net`` by a freshly initialised one reading ``in_channels``.

    Kernel, stride, padding, dilation, groups and bias are kept, so the network's shapes after the stem
    do not change. The new kernel uses PyTorch's default initialisation (as the ResNet encoder's stem).

    Returns:
        The new stem convolution.

    Raises:
        ValueError: ``net`` has no ``nn.Conv2d`` or its first one is grouped (depthwise stems are not
            widened here).
    """
    name, old = next(((n, m) for n, m in net.named_modules() if isinstance(m, nn.Conv2d)), (None, None))
    if old is None:
        raise ValueError(f"{type(net).__name__} has no nn.Conv2d stem to widen to {in_channels} channels")
    if old.groups != 1:
        raise ValueError(f"{type(net).__name__}'s first convolution {name} is grouped; cannot widen it")
    new = nn.Conv2d(
        in_channels,
        old.out_channels,
        old.kernel_size,
        stride=old.stride,
        padding=old.padding,
        dilation=old.dilation,
        bias=old.bias is not None,
    )
    parent, _, attr = name.rpartition(".")
    setattr(net.get_submodule(parent), attr, new)
    return new
