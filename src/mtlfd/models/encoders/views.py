"""Frames of side-by-side views (``sim.sensors.rgb.type=focus_camera``), each view through one encoder.

A focus camera's frame is the wide view beside a narrow focus view (InterFuser's "focus view"). A
plain encoder would pool both into one average, where the focus view's larger lead car is half the
signal; ``split_views`` cuts the frame back into its views, runs the same encoder on each (one set of
weights, the views stacked along the batch) and concatenates their pooled features, so the fusion
block sees which view a feature came from.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from mtlfd.registries import ENCODERS


@ENCODERS.register("split_views")
class SplitViews(nn.Module):
    """Encodes each of ``views`` equal side-by-side views with one encoder; features concatenated.

    Args:
        in_channels: input channels, 3 per stacked RGB frame.
        encoder: the per-view encoder's ``ENCODERS`` config, ``{"type": name, ...}``.
        views: views side by side in a frame (2 for a ``focus_camera``: wide, then focus).

    Raises:
        ValueError: fewer than 2 views, or a wrong ``in_channels`` (the inner encoder's sentence).
        RegistryError: an unknown inner encoder.
    """

    def __init__(self, in_channels: int, encoder: Mapping[str, Any] | None = None, views: int = 2) -> None:
        super().__init__()
        if int(views) < 2:
            raise ValueError(f"split_views needs at least 2 views side by side, got views={views}")
        inner = {k: v for k, v in dict(encoder or {"type": "small_cnn"}).items() if k != "in_channels"}
        self.encoder = ENCODERS.build(inner, in_channels=in_channels)
        self.views = int(views)
        self.in_channels = in_channels
        self.out_dim: int = self.views * int(self.encoder.out_dim)
        if hasattr(self.encoder, "spatial_dim"):
            self.spatial_dim: int = self.views * int(self.encoder.spatial_dim)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, views * w) -> (B * views, C, H, w), the views of each sample in a row.

        Raises:
            ValueError: a frame width that does not split into ``views`` equal views.
        """
        batch, channels, height, width = x.shape
        if width % self.views:
            raise ValueError(
                f"split_views cannot cut {width}-px wide frames into {self.views} equal views; "
                "train it on a focus_camera dataset (sim.sensors.rgb.type=focus_camera)"
            )
        parts = x.unflatten(3, (self.views, width // self.views)).permute(0, 3, 1, 2, 4)
        return parts.reshape(batch * self.views, channels, height, width // self.views)

    def forward_spatial(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, views * w) -> (B, spatial_dim, h, w): the views' maps stacked along the
        channels (view by view), so a grid cell holds what every view sees there and the map's mean is
        :meth:`forward`. Needs an inner encoder with ``forward_spatial``."""
        maps = self.encoder.forward_spatial(self._split(x))
        return maps.reshape(x.shape[0], self.views * maps.shape[1], *maps.shape[2:])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, views * w) -> (B, views * inner out_dim), view by view from the left.

        Raises:
            ValueError: a frame width that does not split into ``views`` equal views.
        """
        features = self.encoder(self._split(x))
        return features.reshape(x.shape[0], self.views * features.shape[1])
