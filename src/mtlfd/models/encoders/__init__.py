"""Image encoders (``ENCODERS``): stacked frames (B, 3*history, H, W) -> features (B, out_dim).

Every encoder is built as ``ENCODERS.build({"type": name, ...}, in_channels=3 * history)`` and exposes
``in_channels`` and ``out_dim``, so the fusion block can size itself without running a forward pass.
"""

from mtlfd.models.encoders import resnet, small_cnn

__all__ = ["resnet", "small_cnn"]
