"""Example mtlfd plugin: a ``gated`` fusion block (``python train.py fusion=gated``).

A plugin is a package whose import registers components; this one adds one ``FUSIONS`` entry and
ships ``conf/fusion/gated.yaml`` (the option file name equals the registry key), which mtlfd's
plugin loader stores in Hydra's ConfigStore. Nothing under ``src/`` or ``conf/`` is edited.
The walk-through is docs/plugins.md.
"""

from __future__ import annotations

import torch
from torch import nn

from mtlfd.models.fusion.base import Fusion, MeasurementEmbedding
from mtlfd.registries import FUSIONS


@FUSIONS.register("gated")
class GatedFusion(Fusion):
    """Multiplicative (FiLM-style) gates instead of slot attention.

    ``obs = f * 2 sigmoid(W [speed_e, command_e])`` and
    ``control_in = obs * 2 sigmoid(V [affordances, primitive probabilities])``: every feature value
    gets its own gate (1 = unchanged), where ``attention`` re-weights whole slots.

    Args:
        feature_dim: F, width of the projected image feature (obs_dim = control_dim = F).
        num_commands, num_affordances, num_primitives: sizes of the conditioning inputs.
        embed_dim: width of the speed and command embeddings.
    """

    def __init__(
        self,
        feature_dim: int,
        num_commands: int,
        num_affordances: int,
        num_primitives: int,
        embed_dim: int = 64,
    ) -> None:
        super().__init__()
        self.embed = MeasurementEmbedding(num_commands, embed_dim)
        self.obs_gate = nn.Linear(2 * embed_dim, feature_dim)
        self.aux_gate = nn.Linear(num_affordances + num_primitives, feature_dim)
        self.obs_dim = self.control_dim = feature_dim

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Gates the image feature by the measurements; no slot attention weights."""
        speed_e, command_e = self.embed(speed, command)
        return feature * 2 * torch.sigmoid(self.obs_gate(torch.cat([speed_e, command_e], 1))), {}

    def auxiliary(
        self, obs: torch.Tensor, affordances: torch.Tensor, primitive_logits: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Gates the observation feature by the auxiliary predictions; no slot attention weights."""
        query = torch.cat([affordances, torch.sigmoid(primitive_logits)], 1)
        return obs * 2 * torch.sigmoid(self.aux_gate(query)), {}
