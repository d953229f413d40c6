"""The MT-LfD network (paper sec. 3.3), composed from ``ENCODERS``, ``FUSIONS`` and ``HEADS`` entries.

``frames -> encoder -> projection -> fusion.observe(speed, command) -> affordance + primitive heads
-> fusion.auxiliary(affordances, primitives) -> control head``. The auxiliary predictions are not
detached: the control loss trains them too, as in the paper's joint back-propagation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from mtlfd import names
from mtlfd.registries import ENCODERS, FUSIONS, HEADS

#: Heads used when a model config names none: one hidden layer of 256 each.
DEFAULT_HEADS: dict[str, dict[str, Any]] = {
    "affordances": {"type": "mlp", "hidden": [256]},
    "primitives": {"type": "mlp", "hidden": [256]},
    "controls": {"type": "control", "hidden": [256]},
}
#: ImageNet statistics, so a locally loaded torchvision stem sees the inputs it was trained on.
_MEAN, _STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


class MTLfDNet(nn.Module):
    """Stacked frames + speed + command -> controls, affordances, primitive logits, attention weights.

    Args:
        encoder: an ``ENCODERS`` module with ``in_channels`` (= 3 * history) and ``out_dim``.
        fusion: a :class:`~mtlfd.models.fusion.base.Fusion` built for ``feature_dim``.
        heads: ``affordances``, ``primitives`` and ``controls`` head modules.
        feature_dim: width the encoder output is projected to before fusion.
        channels_last: feed the encoder channels-last tensors (faster convolutions on GPUs).
    """

    def __init__(
        self,
        encoder: nn.Module,
        fusion: nn.Module,
        heads: Mapping[str, nn.Module],
        feature_dim: int,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.project = nn.Sequential(nn.Linear(encoder.out_dim, feature_dim), nn.ReLU(inplace=True))
        self.fusion = fusion
        self.affordance_head = heads["affordances"]
        self.primitive_head = heads["primitives"]
        self.control_head = heads["controls"]
        self.channels_last = channels_last
        frames = encoder.in_channels // 3
        self.register_buffer("mean", torch.tensor(_MEAN).repeat(frames).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).repeat(frames).view(1, -1, 1, 1), persistent=False)

    @property
    def history(self) -> int:
        """Frames per input window (history + current)."""
        return self.encoder.in_channels // 3

    def forward(self, frames: torch.Tensor, speed: torch.Tensor, command: torch.Tensor) -> dict[str, Any]:
        """Runs the network on one batch.

        Args:
            frames: (B, T, 3, H, W) float in [0, 1], oldest first; T must equal :attr:`history`.
            speed: (B,) m/s.
            command: (B,) int64 indices into ``names.COMMANDS``.

        Returns:
            ``controls`` (B, 3) (steer in [-1, 1], throttle and brake in [0, 1]), ``affordances`` (B, 13)
            normalised by ``names.affordance_scales()``, ``primitive_logits`` (B, 8), ``attention``: a
            dict of (B, K) weights (``speed``, ``command``, ``affordances``, ``primitives``; empty for
            fusions without attention).
        """
        if frames.dim() != 5 or frames.shape[1] != self.history:
            raise ValueError(f"expected frames (B, {self.history}, 3, H, W), got {tuple(frames.shape)}")
        x = (frames.flatten(1, 2) - self.mean) / self.std
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        feature = self.project(self.encoder(x))
        scaled_speed = (speed.float() / names.SPEED_CAP_MS).unsqueeze(1)
        obs, obs_attention = self.fusion.observe(feature, scaled_speed, command.long())
        affordances = self.affordance_head(obs)
        primitive_logits = self.primitive_head(obs)
        control_in, aux_attention = self.fusion.auxiliary(obs, affordances, primitive_logits)
        return {
            "controls": self.control_head(control_in),
            "affordances": affordances,
            "primitive_logits": primitive_logits,
            "attention": {**obs_attention, **aux_attention},
        }


def check_model_config(cfg: Mapping[str, Any]) -> None:
    """Checks a model config without building anything (so bad input fails before any work).

    Raises:
        RegistryError: an unknown encoder, fusion or head name (listing the valid ones).
        ValueError: a history below 1, or an encoder ``in_channels`` that is not 3 * history.
    """
    history = int(cfg["history"])
    if history < 1:
        raise ValueError(f"model history must be >= 1 frame, got {history}")
    ENCODERS.get(cfg["encoder"]["type"])
    FUSIONS.get(cfg["fusion"]["type"])
    for head in (cfg.get("heads") or DEFAULT_HEADS).values():
        HEADS.get(head["type"])
    declared = cfg["encoder"].get("in_channels")
    if declared is not None and int(declared) != 3 * history:
        raise ValueError(
            f"encoder in_channels={declared} does not match history={history} RGB frames "
            f"(needs {3 * history}); set encoder.in_channels=null or data.history={int(declared) // 3}"
        )


def build_network(cfg: Mapping[str, Any]) -> MTLfDNet:
    """Builds the network from a plain model config.

    Args:
        cfg: ``history`` (frames per window), ``encoder`` and ``fusion`` (``{"type": name, ...}``),
            optional ``heads`` (``affordances``/``primitives``/``controls`` -> ``{"type": ...}``,
            default :data:`DEFAULT_HEADS`), ``feature_dim`` (default 512), ``channels_last``.

    Returns:
        An :class:`MTLfDNet`; its output contract is :meth:`MTLfDNet.forward`.
    """
    check_model_config(cfg)
    history = int(cfg["history"])
    encoder_cfg = {k: v for k, v in cfg["encoder"].items() if k != "in_channels"}
    encoder = ENCODERS.build(encoder_cfg, in_channels=3 * history)
    feature_dim = int(cfg.get("feature_dim", 512))
    fusion = FUSIONS.build(
        cfg["fusion"],
        feature_dim=feature_dim,
        num_commands=len(names.COMMANDS),
        num_affordances=len(names.AFFORDANCES),
        num_primitives=len(names.PRIMITIVES),
    )
    heads_cfg = cfg.get("heads") or DEFAULT_HEADS
    heads = {
        "affordances": HEADS.build(
            heads_cfg["affordances"], in_dim=fusion.obs_dim, out_dim=len(names.AFFORDANCES)
        ),
        "primitives": HEADS.build(
            heads_cfg["primitives"], in_dim=fusion.obs_dim, out_dim=len(names.PRIMITIVES)
        ),
        "controls": HEADS.build(
            heads_cfg["controls"], in_dim=fusion.control_dim, out_dim=len(names.CONTROLS)
        ),
    }
    return MTLfDNet(encoder, fusion, heads, feature_dim, bool(cfg.get("channels_last", False)))
