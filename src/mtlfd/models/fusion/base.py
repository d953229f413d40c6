"""The fusion contract shared by every ``FUSIONS`` entry, and the measurement embeddings they share."""

from __future__ import annotations

import torch
from torch import nn


class Fusion(nn.Module):
    """Base class of a fusion block; subclasses set ``obs_dim`` and ``control_dim`` in ``__init__``.

    Built by ``FUSIONS.build(cfg, feature_dim=F, num_commands=4, num_affordances=13, num_primitives=8)``.

    Two stages:

    * :meth:`observe` — image feature (B, F), speed (B, 1) in units of ``names.SPEED_CAP_MS`` and
      command (B,) int -> observation feature (B, obs_dim), which feeds the auxiliary heads.
    * :meth:`auxiliary` — observation feature, the affordance query (B, num_affordances) and primitive
      logits (B, 8) -> control feature (B, control_dim), which feeds the control head. The affordance
      query is the 13 normalised predicted values, or, when the network has presence heads, 26 values:
      ``[values * presence, presence]`` (presence probabilities in [0, 1]); ``num_affordances`` is its width.

    Each returns ``(feature, weights)``; ``weights`` maps a query name (``speed``, ``command``,
    ``affordances``, ``primitives``) to its attention weights, summing to 1 per sample: (B, K) over K
    feature slots (``attention``) or (B, h, w) over the encoder's spatial grid (``spatial_attention``).
    It is empty for blocks that do not attend (``concat``).

    A block that sets ``uses_spatial = True`` is also built with ``spatial_dim`` (the encoder's map
    channels) and its two stages get the keyword ``spatial``: the encoder map (B, spatial_dim, h, w).
    """

    obs_dim: int
    control_dim: int
    #: True: built with ``spatial_dim``; ``observe`` / ``auxiliary`` also receive ``spatial=`` the map.
    uses_spatial: bool = False

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Image feature + measurements -> observation feature, attention weights."""
        raise NotImplementedError

    def auxiliary(
        self, obs: torch.Tensor, affordances: torch.Tensor, primitive_logits: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Observation feature + auxiliary predictions -> control feature, attention weights."""
        raise NotImplementedError


class MeasurementEmbedding(nn.Module):
    """Embeds the low-dimensional measurements: speed by a 2-layer MLP, the command by a lookup table.

    Args:
        num_commands: size of the command vocabulary (``len(names.COMMANDS)``).
        dim: embedding width of each.
    """

    def __init__(self, num_commands: int, dim: int) -> None:
        super().__init__()
        self.speed = nn.Sequential(nn.Linear(1, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.command = nn.Embedding(num_commands, dim)
        self.dim = dim

    def forward(self, speed: torch.Tensor, command: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 1) scaled speed, (B,) command -> two (B, dim) embeddings."""
        return self.speed(speed), self.command(command)
