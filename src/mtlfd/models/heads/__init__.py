"""Prediction heads (``HEADS``): ``(in_dim, out_dim, **cfg) -> nn.Module``, (B, in_dim) -> (B, out_dim)."""

from mtlfd.models.heads import mlp

__all__ = ["mlp"]
