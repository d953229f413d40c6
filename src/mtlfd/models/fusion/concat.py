"""The paper's "baseline with no attention": plain concatenation at both fusion points.

``concat_wide`` is the same block made as wide as ``attention``: each concatenation is followed by a
linear layer + ReLU to attention's widths (obs 2F, control 4F), so the heads see inputs of the same
size and "attention helps" cannot be a capacity effect (parameter counts: docs/training.md).
"""

from __future__ import annotations

import torch
from torch import nn

from mtlfd.models.fusion.base import Fusion, MeasurementEmbedding
from mtlfd.registries import FUSIONS


@FUSIONS.register("concat")
class ConcatFusion(Fusion):
    """Concatenates [image feature, speed embedding, command embedding], then [that, affordances, primitives].

    Args:
        feature_dim: F, width of the projected image feature.
        num_commands, num_affordances, num_primitives: sizes of the inputs.
        embed_dim: width of the speed and command embeddings.
        match_attention: follow each concatenation by Linear + ReLU to ``attention``'s widths
            (obs 2F, control 4F) instead of passing it on as is.
    """

    def __init__(
        self,
        feature_dim: int,
        num_commands: int,
        num_affordances: int,
        num_primitives: int,
        embed_dim: int = 64,
        match_attention: bool = False,
    ) -> None:
        super().__init__()
        self.embed = MeasurementEmbedding(num_commands, embed_dim)
        obs_in = feature_dim + 2 * embed_dim
        self.obs_dim = 2 * feature_dim if match_attention else obs_in
        control_in = self.obs_dim + num_affordances + num_primitives
        self.control_dim = 2 * self.obs_dim if match_attention else control_in
        self.widen_obs: nn.Module = _widen(obs_in, self.obs_dim) if match_attention else nn.Identity()
        self.widen_control: nn.Module = (
            _widen(control_in, self.control_dim) if match_attention else nn.Identity()
        )

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[feature, speed embedding, command embedding]; no attention weights."""
        speed_e, command_e = self.embed(speed, command)
        return self.widen_obs(torch.cat([feature, speed_e, command_e], dim=1)), {}

    def auxiliary(
        self, obs: torch.Tensor, affordances: torch.Tensor, primitive_logits: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """[observation feature, affordances, primitive probabilities]; no attention weights."""
        query = torch.cat([obs, affordances, torch.sigmoid(primitive_logits)], dim=1)
        return self.widen_control(query), {}


def _widen(in_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, out_dim), nn.ReLU(inplace=True))


@FUSIONS.register("concat_wide")
def concat_wide(
    feature_dim: int, num_commands: int, num_affordances: int, num_primitives: int, embed_dim: int = 64
) -> ConcatFusion:
    """``concat`` widened to ``attention``'s obs / control widths (the capacity-matched baseline)."""
    return ConcatFusion(
        feature_dim, num_commands, num_affordances, num_primitives, embed_dim, match_attention=True
    )
