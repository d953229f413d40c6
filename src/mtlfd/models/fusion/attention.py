"""The paper's soft-attention fusion (sec. 3.3): input attention and auxiliary-task attention.

The image feature vector (F values) is split into K equal *slots*. A query (the speed, the command,
the predicted affordances or the predicted primitives) scores every slot with Bahdanau's additive
attention, ``e_k = v^T tanh(W_f f_k + p_k + W_q q)`` (``p_k`` a learned slot embedding, so slots are
told apart), ``a = softmax(e)``, and re-weights the slots: ``f'_k = K * a_k * f_k``. The factor K keeps
the feature's scale (uniform attention is the identity), and re-weighting rather than summing keeps
all F values, so a low-dimensional query can move a high-dimensional feature — the paper's reason for
attention over concatenation. Two queries attend separately and their results are concatenated
("union").
"""

from __future__ import annotations

import torch
from torch import nn

from mtlfd.models.fusion.base import Fusion, MeasurementEmbedding
from mtlfd.registries import FUSIONS


class SlotAttention(nn.Module):
    """Additive (Bahdanau) attention of one query over K slots of a feature vector.

    Args:
        feature_dim: F, the attended vector's width; must be divisible by ``slots``.
        query_dim: the query's width.
        slots: K.
        hidden: width of the additive scoring layer.
    """

    def __init__(self, feature_dim: int, query_dim: int, slots: int, hidden: int) -> None:
        super().__init__()
        if feature_dim % slots:
            raise ValueError(f"attention feature width {feature_dim} is not divisible by slots={slots}")
        self.slots = slots
        self.key = nn.Linear(feature_dim // slots, hidden)
        self.slot_embedding = nn.Parameter(torch.zeros(slots, hidden))
        self.query = nn.Linear(query_dim, hidden, bias=False)
        self.score = nn.Linear(hidden, 1, bias=False)
        nn.init.normal_(self.slot_embedding, std=0.02)

    def forward(self, feature: torch.Tensor, query: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, F) feature, (B, Q) query -> (B, F) re-weighted feature, (B, K) weights summing to 1."""
        slots = feature.unflatten(1, (self.slots, -1))
        energy = torch.tanh(self.key(slots) + self.slot_embedding + self.query(query).unsqueeze(1))
        weights = torch.softmax(self.score(energy).squeeze(-1), dim=-1)
        attended = slots * (weights * self.slots).unsqueeze(-1)
        return attended.flatten(1), weights


@FUSIONS.register("attention")
class AttentionFusion(Fusion):
    """Input attention (speed, command) then auxiliary-task attention (affordances, primitives).

    Args:
        feature_dim: F, width of the projected image feature.
        num_commands, num_affordances, num_primitives: sizes of the queries.
        slots: K feature slots per attention (F and 2F must be divisible by it).
        hidden: width of the additive scoring layers.
        embed_dim: width of the speed and command embeddings.
    """

    def __init__(
        self,
        feature_dim: int,
        num_commands: int,
        num_affordances: int,
        num_primitives: int,
        slots: int = 16,
        hidden: int = 128,
        embed_dim: int = 64,
    ) -> None:
        super().__init__()
        self.embed = MeasurementEmbedding(num_commands, embed_dim)
        self.by_speed = SlotAttention(feature_dim, embed_dim, slots, hidden)
        self.by_command = SlotAttention(feature_dim, embed_dim, slots, hidden)
        self.obs_dim = 2 * feature_dim
        self.by_affordances = SlotAttention(self.obs_dim, num_affordances, slots, hidden)
        self.by_primitives = SlotAttention(self.obs_dim, num_primitives, slots, hidden)
        self.control_dim = 2 * self.obs_dim

    def observe(
        self, feature: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Speed and command each attend over the image feature; the union is the observation feature."""
        speed_q, command_q = self.embed(speed, command)
        by_speed, w_speed = self.by_speed(feature, speed_q)
        by_command, w_command = self.by_command(feature, command_q)
        return torch.cat([by_speed, by_command], dim=1), {"speed": w_speed, "command": w_command}

    def auxiliary(
        self, obs: torch.Tensor, affordances: torch.Tensor, primitive_logits: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Predicted affordances and primitive probabilities each attend over the observation feature."""
        by_aff, w_aff = self.by_affordances(obs, affordances)
        by_prim, w_prim = self.by_primitives(obs, torch.sigmoid(primitive_logits))
        return torch.cat([by_aff, by_prim], dim=1), {"affordances": w_aff, "primitives": w_prim}
