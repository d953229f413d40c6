"""The paper's "baseline with no attention": plain concatenation at both fusion points."""

from __future__ import annotations

import torch

from mtlfd.models.fusion.base import Fusion, MeasurementEmbedding
from mtlfd.registries import FUSIONS


@FUSIONS.register("concat")
class ConcatFusion(Fusion):
    """Concatenates [image feature, speed embedding, command embedding], then [that, affordances, primitives].

    Args:
        feature_dim: F, width of the projected image feature.
        num_commands, num_affordances, num_primitives: sizes of the inputs.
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
        self.obs_dim = feature_dim + 2 * embed_dim
        self.control_dim = self.obs_dim + num_affordances + num_primitives

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[feature, speed embedding, command embedding]; no attention weights."""
        speed_e, command_e = self.embed(speed, command)
        return torch.cat([feature, speed_e, command_e], dim=1), {}

    def auxiliary(
        self, obs: torch.Tensor, affordances: torch.Tensor, primitive_logits: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[observation feature, affordances, primitive probabilities]; no attention weights."""
        return torch.cat([obs, affordances, torch.sigmoid(primitive_logits)], dim=1), {}
