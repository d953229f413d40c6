"""Image encoders (``ENCODERS``): stacked frames (B, 3*history, H, W) -> features (B, out_dim).

Every encoder is built as ``ENCODERS.build({"type": name, ...}, in_channels=3 * history)`` and exposes
``in_channels`` and ``out_dim``, so the fusion block can size itself without running a forward pass.

Optionally, an encoder also exposes its spatial feature map, which spatial fusions
(``fusion=spatial_attention``) attend over:

* ``spatial_dim`` (int): channels C of the map;
* ``forward_spatial(x)``: (B, in_channels, H, W) -> (B, C, h, w), the map before global pooling, such
  that ``forward(x) == forward_spatial(x).mean((2, 3))``.

Encoders without them (plugins written before) keep working with every non-spatial fusion.

A wrong ``in_channels`` (not 3 per frame) is rejected in one sentence by :mod:`.stem`, which also
widens a torchvision network's first convolution to the stacked frames.
"""

from mtlfd.models.encoders import mobile, resnet, small_cnn, stem, views

__all__ = ["mobile", "resnet", "small_cnn", "stem", "views"]
