"""The MT-LfD objective (paper eq. 3) and its weight presets (``AUX_PRESETS``).

``L = MSE(controls) + alpha * MSE(affordances) + beta * BCE(primitives) + gamma * ||theta||^2``

Affordances are compared in normalised units (raw / ``names.affordance_scales()``) so metres and m/s
weigh alike, and only where the dataset's validity mask says something is there: "no vehicle ahead"
carries no distance to regress. Presets (the ``aux=`` config group) name the paper's ablations:
``full`` (alpha=0.1, beta=0.2, gamma=1e-5), ``none`` (alpha=beta=0, "no auxiliary guidance"),
``affordances`` and ``primitives`` (one auxiliary task each).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F

from mtlfd import names
from mtlfd.registries import AUX_PRESETS

#: The paper's weights (sec. 5).
PAPER_ALPHA, PAPER_BETA, PAPER_GAMMA = 0.1, 0.2, 1e-5


@dataclass(frozen=True)
class LossWeights:
    """Weights of the auxiliary terms of eq. 3; all must be >= 0.

    Attributes:
        alpha: affordance regression weight.
        beta: primitive classification weight.
        gamma: L2 weight on all trainable parameters.
    """

    alpha: float = PAPER_ALPHA
    beta: float = PAPER_BETA
    gamma: float = PAPER_GAMMA

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if not value >= 0:  # also rejects NaN
                raise ValueError(f"loss weight {key}={value} must be >= 0")


@AUX_PRESETS.register("full")
def full(alpha: float = PAPER_ALPHA, beta: float = PAPER_BETA, gamma: float = PAPER_GAMMA) -> LossWeights:
    """Both auxiliary tasks, the paper's MT-LfD weights."""
    return LossWeights(alpha, beta, gamma)


@AUX_PRESETS.register("none")
def none(gamma: float = PAPER_GAMMA) -> LossWeights:
    """No auxiliary guidance (alpha = beta = 0): the paper's single-task baseline."""
    return LossWeights(0.0, 0.0, gamma)


@AUX_PRESETS.register("affordances")
def affordances(alpha: float = PAPER_ALPHA, gamma: float = PAPER_GAMMA) -> LossWeights:
    """Affordance supervision only (beta = 0)."""
    return LossWeights(alpha, 0.0, gamma)


@AUX_PRESETS.register("primitives")
def primitives(beta: float = PAPER_BETA, gamma: float = PAPER_GAMMA) -> LossWeights:
    """Primitive supervision only (alpha = 0)."""
    return LossWeights(0.0, beta, gamma)


def build_weights(cfg: Mapping[str, Any] | str) -> LossWeights:
    """``{"type": preset, **overrides}`` (or a preset name) -> :class:`LossWeights`.

    Raises:
        RegistryError: an unknown preset (listing the valid ones).
        ValueError: a negative weight.
        TypeError: a weight the preset fixes (e.g. ``alpha`` for ``none``).
    """
    return AUX_PRESETS.build(cfg)


def _scales(device: torch.device) -> torch.Tensor:
    return torch.tensor(names.affordance_scales(), device=device)


def masked_affordance_mse(pred: torch.Tensor, raw_target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """MSE between normalised predictions and raw targets scaled down, over valid entries only (0 if none)."""
    err = (pred.float() - raw_target / _scales(pred.device)) ** 2
    valid = mask.to(err.dtype)
    return (err * valid).sum() / valid.sum().clamp(min=1.0)


def l2_penalty(params: Iterable[torch.Tensor]) -> torch.Tensor:
    """Sum of squared parameter values (the gamma term of eq. 3)."""
    norms = [p.float().pow(2).sum() for p in params if p.requires_grad]
    return torch.stack(norms).sum()


def mtlfd_loss(
    outputs: Mapping[str, Any],
    batch: Mapping[str, torch.Tensor],
    weights: LossWeights,
    params: Iterable[torch.Tensor] = (),
) -> dict[str, torch.Tensor]:
    """Eq. 3 on one batch.

    Args:
        outputs: :meth:`mtlfd.models.MTLfDNet.forward` output.
        batch: a training batch (``controls``, raw ``affordances``, ``affordance_mask``, ``primitives``).
        weights: alpha, beta, gamma.
        params: the parameters of the L2 term (skipped when gamma is 0).

    Returns:
        ``loss`` (the total to minimise) and its unweighted terms ``control``, ``affordances``,
        ``primitives``, ``l2``. Terms with weight 0 are still reported (detached) for the curves.
    """
    control = F.mse_loss(outputs["controls"].float(), batch["controls"])
    aff = masked_affordance_mse(outputs["affordances"], batch["affordances"], batch["affordance_mask"])
    prim = F.binary_cross_entropy_with_logits(outputs["primitive_logits"].float(), batch["primitives"])
    l2 = l2_penalty(params) if weights.gamma > 0 else control.new_zeros(())
    total = control
    if weights.alpha > 0:
        total = total + weights.alpha * aff
    if weights.beta > 0:
        total = total + weights.beta * prim
    if weights.gamma > 0:
        total = total + weights.gamma * l2
    return {
        "loss": total,
        "control": control.detach(),
        "affordances": aff.detach(),
        "primitives": prim.detach(),
        "l2": l2.detach(),
    }
