"""The MT-LfD objective (paper eq. 3, plus two terms of ours) and its weight presets (``AUX_PRESETS``).

``L = MSE(controls) + alpha * MSE(affordances) + beta * BCE(primitives) + gamma * ||theta||^2
+ presence * BCE(presence, affordance_mask) + speed * MSE(speed)``

Affordances are compared in normalised units (raw / ``names.affordance_scales()``) so metres and m/s
weigh alike, and only where the dataset's validity mask says something is there: "no vehicle ahead"
carries no distance to regress. The presence heads learn that mask itself (BCE), so the control path
can tell an absent object from a present one. The speed term is CILRS's speed prediction from the
image feature (in units of ``names.SPEED_CAP_MS``), off (0) in every preset: ``aux.speed=0.05`` turns
it on and builds the head. Presets (the ``aux=`` config group) name the paper's ablations: ``full``
(alpha=0.1, beta=0.2, gamma=1e-5, presence=0.1), ``none`` (alpha=beta=presence=0, "no auxiliary
guidance"), ``affordances`` and ``primitives`` (one auxiliary task each).

The L2 term (``l2``): ``all`` squares every trainable parameter (eq. 3 read literally, what the
presets use); ``weights`` skips biases and normalisation scales / shifts (every parameter with fewer
than 2 dimensions), the reading common in weight-decay practice.

The control term (``control``, :data:`CONTROL_LOSSES`): ``mse`` is eq. 3's MSE over steer, throttle
and brake. ``bce_pedals`` keeps the steer's squared error and puts a soft-target binary cross-entropy
on the throttle and brake, halved so that its gradient equals the MSE's at an output of 1/2. The
pedals come out of a sigmoid, and through a sigmoid the MSE's gradient is 2(p - y)p(1 - p): it vanishes
where the head is sure, so a hard brake the head misses at p = 0.02 pulls 1/50 as hard as under the
cross-entropy, whose gradient is p - y. Both are minimised by the conditional mean; they differ in
how well the rare hard brakes (0.18 % of the expert's frames) get fitted (measured with exact labels:
``experiments/traffic_levers``, the pedal-loss probe). ``train/control`` stays the MSE either way.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from mtlfd import names
from mtlfd.registries import AUX_PRESETS

#: The paper's weights (sec. 5).
PAPER_ALPHA, PAPER_BETA, PAPER_GAMMA = 0.1, 0.2, 1e-5
#: Presence BCE weight of the presets that supervise affordances (alpha's value: the same task).
PRESENCE = 0.1
#: Which parameters the L2 term squares (``LossWeights.l2``).
L2_MODES: tuple[str, ...] = ("all", "weights")
#: The control term's form (``LossWeights.control``; see the module docstring).
CONTROL_LOSSES: tuple[str, ...] = ("mse", "bce_pedals")
#: Below / above these a pedal's logit is not recovered from its sigmoid output (fp32 limits).
_P_MIN, _P_MAX = 1e-30, 1.0 - 1e-7


@dataclass(frozen=True)
class LossWeights:
    """Weights of the auxiliary terms of eq. 3 and ours; all must be >= 0.

    Attributes:
        alpha: affordance regression weight.
        beta: primitive classification weight.
        gamma: L2 weight.
        presence: presence BCE weight (used when the network has presence heads).
        speed: speed-prediction MSE weight; > 0 builds the speed head (see ``mtlfd.models.mtlfd``).
        l2: which parameters the L2 term squares, one of :data:`L2_MODES`.
        control: the control term's form, one of :data:`CONTROL_LOSSES`.
    """

    alpha: float = PAPER_ALPHA
    beta: float = PAPER_BETA
    gamma: float = PAPER_GAMMA
    presence: float = 0.0
    speed: float = 0.0
    l2: str = "all"
    control: str = "mse"

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if key not in ("l2", "control") and not value >= 0:  # also rejects NaN
                raise ValueError(f"loss weight {key}={value} must be >= 0")
        if self.l2 not in L2_MODES:
            raise ValueError(f"aux.l2={self.l2!r} is not one of {', '.join(L2_MODES)}")
        if self.control not in CONTROL_LOSSES:
            raise ValueError(f"aux.control={self.control!r} is not one of {', '.join(CONTROL_LOSSES)}")


@AUX_PRESETS.register("full")
def full(
    alpha: float = PAPER_ALPHA,
    beta: float = PAPER_BETA,
    gamma: float = PAPER_GAMMA,
    presence: float = PRESENCE,
    speed: float = 0.0,
    l2: str = "all",
    control: str = "mse",
) -> LossWeights:
    """Both auxiliary tasks, the paper's MT-LfD weights, and the presence heads."""
    return LossWeights(alpha, beta, gamma, presence, speed, l2, control)


@AUX_PRESETS.register("none")
def none(
    gamma: float = PAPER_GAMMA, speed: float = 0.0, l2: str = "all", control: str = "mse"
) -> LossWeights:
    """No auxiliary guidance (alpha = beta = presence = 0): the paper's single-task baseline."""
    return LossWeights(0.0, 0.0, gamma, 0.0, speed, l2, control)


@AUX_PRESETS.register("affordances")
def affordances(
    alpha: float = PAPER_ALPHA,
    gamma: float = PAPER_GAMMA,
    presence: float = PRESENCE,
    speed: float = 0.0,
    l2: str = "all",
    control: str = "mse",
) -> LossWeights:
    """Affordance (and presence) supervision only (beta = 0)."""
    return LossWeights(alpha, 0.0, gamma, presence, speed, l2, control)


@AUX_PRESETS.register("primitives")
def primitives(
    beta: float = PAPER_BETA, gamma: float = PAPER_GAMMA, speed: float = 0.0, l2: str = "all",
    control: str = "mse",
) -> LossWeights:  # fmt: skip
    """Primitive supervision only (alpha = presence = 0)."""
    return LossWeights(0.0, beta, gamma, 0.0, speed, l2, control)


def build_weights(cfg: Mapping[str, Any] | str) -> LossWeights:
    """``{"type": preset, **overrides}`` (or a preset name) -> :class:`LossWeights`.

    Raises:
        RegistryError: an unknown preset (listing the valid ones).
        ValueError: a negative weight.
        ValueError: a weight the preset fixes (e.g. ``alpha`` for ``none``), naming the preset's options.
    """
    return AUX_PRESETS.build(cfg)


def _scales(device: torch.device) -> torch.Tensor:
    return torch.tensor(names.affordance_scales(), device=device)


def masked_affordance_mse(pred: torch.Tensor, raw_target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """MSE between normalised predictions and raw targets scaled down, over valid entries only (0 if none);
    ``mask`` is (B, A), or broadcastable to it."""
    err = (pred.float() - raw_target / _scales(pred.device)) ** 2
    valid = mask.to(err.dtype)
    return (err * valid).sum() / valid.sum().clamp(min=1.0)


def l2_parameters(module: nn.Module, mode: str = "all") -> list[torch.Tensor]:
    """The trainable parameters the L2 term squares: ``all``, or ``weights`` (those with >= 2
    dimensions, i.e. without biases and normalisation scales / shifts).

    Raises:
        ValueError: a mode not in :data:`L2_MODES`.
    """
    if mode not in L2_MODES:
        raise ValueError(f"aux.l2={mode!r} is not one of {', '.join(L2_MODES)}")
    return [p for p in module.parameters() if p.requires_grad and (mode == "all" or p.dim() >= 2)]


class _SquaredSum(torch.autograd.Function):
    """``sum_i sum(p_i.float() ** 2)`` as one autograd node whose backward is one foreach multiply.

    Per-tensor ``pow(2).sum()`` records two nodes per parameter (~120 for the small CNN) whose backward
    costs more than the term is worth; this node gives the same value and the same gradient
    ``(2 g) p``, bit for bit (doubling is exact, so ``g (2 p) == (2 g) p``), in half the time.
    """

    @staticmethod
    def forward(ctx: Any, *params: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(*params)
        floats = [p.float() for p in params]
        return torch.stack([t.sum() for t in torch._foreach_mul(floats, floats)]).sum()

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, ...]:
        params = ctx.saved_tensors
        grads = torch._foreach_mul([p.float() for p in params], 2 * grad)
        return tuple(g.to(p.dtype) for g, p in zip(grads, params, strict=True))


def control_objective(controls: torch.Tensor, target: torch.Tensor, form: str = "mse") -> torch.Tensor:
    """The control term that is minimised, of ``form`` in :data:`CONTROL_LOSSES` (module docstring).

    Args:
        controls: (B, 3) the control head's bounded outputs (steer, throttle, brake).
        target: (B, 3) the expert's controls.
        form: ``mse`` or ``bce_pedals``.
    """
    pred = controls.float()
    if form == "mse":
        return F.mse_loss(pred, target)
    # the pedals' logits, recovered from their sigmoid outputs (exact in fp32 down to p ~ 1e-38)
    logits = torch.logit(pred[:, 1:].clamp(_P_MIN, _P_MAX))
    bce = F.binary_cross_entropy_with_logits(logits, target[:, 1:], reduction="none")
    return torch.cat([(pred[:, :1] - target[:, :1]) ** 2, 0.5 * bce], dim=1).mean()


def l2_penalty(params: Iterable[torch.Tensor]) -> torch.Tensor:
    """Sum of squared parameter values (the gamma term of eq. 3), in fp32."""
    return _SquaredSum.apply(*[p for p in params if p.requires_grad])


def mtlfd_loss(
    outputs: Mapping[str, Any],
    batch: Mapping[str, torch.Tensor],
    weights: LossWeights,
    params: Iterable[torch.Tensor] = (),
    columns: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Eq. 3 on one batch.

    Args:
        outputs: :meth:`mtlfd.models.MTLfDNet.forward` output.
        batch: a training batch (``controls``, raw ``affordances``, ``affordance_mask``, ``primitives``,
            ``speed`` in m/s).
        weights: the term weights.
        params: the parameters of the L2 term (skipped when gamma is 0), e.g. :func:`l2_parameters`.
        columns: (A,) bool, the affordances supervised (``model.labels``); ``None``: all of them.

    Returns:
        ``loss`` (the total to minimise) and its unweighted terms ``control``, ``affordances``,
        ``primitives``, ``l2``, plus ``presence`` / ``speed`` when the network has those heads.
        Terms with weight 0 are still reported (detached) for the curves.
    """
    control = control_objective(outputs["controls"], batch["controls"])  # the MSE, reported either way
    columns = torch.ones(batch["affordances"].shape[1], dtype=torch.bool) if columns is None else columns
    columns = columns.to(batch["affordances"].device)
    valid = batch["affordance_mask"] & columns
    terms = {
        "affordances": (
            weights.alpha,
            masked_affordance_mse(outputs["affordances"], batch["affordances"], valid),
        ),
        "primitives": (
            weights.beta,
            F.binary_cross_entropy_with_logits(outputs["primitive_logits"].float(), batch["primitives"]),
        ),
        "l2": (weights.gamma, l2_penalty(params) if weights.gamma > 0 else control.new_zeros(())),
    }
    if "presence_logits" in outputs:
        target = batch["affordance_mask"][:, columns].float()
        bce = F.binary_cross_entropy_with_logits(outputs["presence_logits"][:, columns].float(), target)
        terms["presence"] = (weights.presence, bce)
    if "speed" in outputs:
        mse = F.mse_loss(outputs["speed"].float(), batch["speed"].float() / names.SPEED_CAP_MS)
        terms["speed"] = (weights.speed, mse)
    total = control
    if weights.control != "mse":
        total = control_objective(outputs["controls"], batch["controls"], weights.control)
    for weight, term in terms.values():
        if weight > 0:
            total = total + weight * term
    return {"loss": total, "control": control.detach(), **{k: t.detach() for k, (_, t) in terms.items()}}
