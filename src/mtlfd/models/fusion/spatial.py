"""Spatial soft attention (``fusion=spatial_attention``): the queries attend over the encoder's grid.

The paper (sec. 3.3) has speed and command "attend" over the image. ``attention`` reads that over 16
slices of a globally pooled vector; this block reads it over *where* in the image: the encoder's map
before pooling (ResNet layer4, small_cnn's last block), projected by a 1x1 conv to ``dim`` channels,
is a grid of h x w cells. A query ``q`` scores every cell ``t_n`` at position ``c_n`` with Bahdanau's
additive attention, ``e_n = v^T tanh(W_t t_n + P(c_n) + W_q q)`` (``P`` a small MLP of the cell's
normalised coordinates, so cells are told apart at any image size), ``a = softmax(e)`` over the
cells, and reads the context ``sum_n a_n t_n``. Each query's context joins the pooled feature:

* observe: ``obs = [pooled feature, context(speed), context(command)]``;
* auxiliary: ``control_in = [obs, context(affordance query), context(primitive probabilities)]``.

The weights are returned as (B, h, w) maps, which the overlay video draws over the camera image.
"""

from __future__ import annotations

import torch
from torch import nn

from mtlfd.models.fusion.base import Fusion, MeasurementEmbedding
from mtlfd.registries import FUSIONS


def grid_coordinates(h: int, w: int, like: torch.Tensor) -> torch.Tensor:
    """(1, 2, h, w) cell-centre coordinates (x, y) in [-1, 1], on ``like``'s device and dtype."""
    ys = torch.linspace(-1.0, 1.0, h, device=like.device, dtype=like.dtype) if h > 1 else like.new_zeros(1)
    xs = torch.linspace(-1.0, 1.0, w, device=like.device, dtype=like.dtype) if w > 1 else like.new_zeros(1)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([grid_x, grid_y]).unsqueeze(0)


class GridAttention(nn.Module):
    """Additive attention of one query over the h x w cells of a (B, dim, h, w) map.

    Args:
        dim: channels of the attended map.
        query_dim: the query's width.
        hidden: width of the additive scoring layer.
    """

    def __init__(self, dim: int, query_dim: int, hidden: int) -> None:
        super().__init__()
        self.key = nn.Conv2d(dim, hidden, 1)
        self.position = nn.Sequential(
            nn.Conv2d(2, hidden, 1), nn.Tanh(), nn.Conv2d(hidden, hidden, 1, bias=False)
        )
        self.query = nn.Linear(query_dim, hidden, bias=False)
        self.score = nn.Conv2d(hidden, 1, 1, bias=False)

    def forward(self, grid: torch.Tensor, query: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, dim, h, w) map, (B, Q) query -> (B, dim) context, (B, h, w) weights summing to 1."""
        b, _, h, w = grid.shape
        position = self.position(grid_coordinates(h, w, grid))
        energy = torch.tanh(self.key(grid) + position + self.query(query)[:, :, None, None])
        weights = torch.softmax(self.score(energy).flatten(1), dim=1)
        context = torch.einsum("bdn,bn->bd", grid.flatten(2), weights)
        return context, weights.view(b, h, w)


@FUSIONS.register("spatial_attention")
class SpatialAttentionFusion(Fusion):
    """Speed and command, then affordances and primitives, attend over the encoder's spatial grid.

    Args:
        feature_dim: F, width of the projected pooled image feature.
        num_commands, num_affordances, num_primitives: sizes of the queries.
        spatial_dim: channels of the encoder map (``encoder.spatial_dim``).
        dim: channels the map is projected to by a 1x1 conv (each context's width).
        hidden: width of the additive scoring layers.
        embed_dim: width of the speed and command embeddings.
    """

    uses_spatial = True

    def __init__(
        self,
        feature_dim: int,
        num_commands: int,
        num_affordances: int,
        num_primitives: int,
        spatial_dim: int,
        dim: int = 128,
        hidden: int = 128,
        embed_dim: int = 64,
    ) -> None:
        super().__init__()
        self.project = nn.Sequential(nn.Conv2d(spatial_dim, dim, 1), nn.ReLU(inplace=True))
        self.embed = MeasurementEmbedding(num_commands, embed_dim)
        self.by_speed = GridAttention(dim, embed_dim, hidden)
        self.by_command = GridAttention(dim, embed_dim, hidden)
        self.by_affordances = GridAttention(dim, num_affordances, hidden)
        self.by_primitives = GridAttention(dim, num_primitives, hidden)
        self.obs_dim = feature_dim + 2 * dim
        self.control_dim = self.obs_dim + 2 * dim

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor, *, spatial: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[pooled feature, speed's context, command's context]; (B, h, w) weights of both queries."""
        grid = self.project(spatial)
        speed_q, command_q = self.embed(speed, command)
        by_speed, w_speed = self.by_speed(grid, speed_q)
        by_command, w_command = self.by_command(grid, command_q)
        return torch.cat([feature, by_speed, by_command], dim=1), {"speed": w_speed, "command": w_command}

    def auxiliary(
        self,
        obs: torch.Tensor,
        affordances: torch.Tensor,
        primitive_logits: torch.Tensor,
        *,
        spatial: torch.Tensor,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[obs, affordance query's context, primitive probabilities' context]; (B, h, w) weights."""
        grid = self.project(spatial)
        by_aff, w_aff = self.by_affordances(grid, affordances)
        by_prim, w_prim = self.by_primitives(grid, torch.sigmoid(primitive_logits))
        return torch.cat([obs, by_aff, by_prim], dim=1), {"affordances": w_aff, "primitives": w_prim}
