"""MLP heads: the affordance regressor, the primitive classifier and the bounded control head."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtlfd.registries import HEADS


def _mlp(in_dim: int, out_dim: int, hidden: Sequence[int], dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    prev = in_dim
    for width in hidden:
        layers += [nn.Linear(prev, width), nn.ReLU(inplace=True)]
        if dropout:
            layers.append(nn.Dropout(dropout))
        prev = width
    layers.append(nn.Linear(prev, out_dim))
    return nn.Sequential(*layers)


@HEADS.register("mlp")
class MLPHead(nn.Module):
    """Fully connected layers with ReLU, unbounded outputs (regression values or logits).

    Args:
        in_dim: input width.
        out_dim: output width (one per affordance, 8 primitive logits).
        hidden: hidden layer widths.
        dropout: dropout after each hidden layer.
    """

    def __init__(
        self, in_dim: int, out_dim: int, hidden: Sequence[int] = (256,), dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.net = _mlp(in_dim, out_dim, hidden, dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_dim) -> (B, out_dim)."""
        return self.net(x)


@HEADS.register("control")
class ControlHead(nn.Module):
    """MLP whose three outputs are bounded like the controls: steer by tanh in [-1, 1], throttle and
    brake by sigmoid in [0, 1] (order ``names.CONTROLS``).

    Args:
        in_dim: input width.
        out_dim: must be 3.
        hidden: hidden layer widths.
        dropout: dropout after each hidden layer.
    """

    def __init__(
        self, in_dim: int, out_dim: int = 3, hidden: Sequence[int] = (256,), dropout: float = 0.0
    ) -> None:
        super().__init__()
        if out_dim != 3:
            raise ValueError(f"the control head predicts steer, throttle, brake (3 outputs), not {out_dim}")
        self.net = _mlp(in_dim, out_dim, hidden, dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_dim) -> (B, 3) = (tanh steer, sigmoid throttle, sigmoid brake)."""
        raw = self.net(x)
        return torch.cat([torch.tanh(raw[:, :1]), torch.sigmoid(raw[:, 1:])], dim=1)
