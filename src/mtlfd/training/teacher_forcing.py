"""Teacher forcing of the control path: noisy labels instead of the network's own predictions.

With ``model.control_input`` set to ``predictions`` or ``both`` the control head reads the predicted
affordances, presence and primitives. Trained only on its own predictions it sees only their errors;
trained only on labels it never sees an error at all and trusts a wrong prediction at test time. So,
with probability ``model.teacher_forcing`` per sample, the control path gets the labels plus
Gaussian noise the size of the predictions' current errors (a running RMS per output, in the units
the control path reads: normalised affordance values, presence and primitive probabilities). The
auxiliary heads' own losses are unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from mtlfd import names

#: The running RMS errors' decay per training step.
MOMENTUM: float = 0.99


def ground_truth_override(batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A batch's labels as an ``aux_override`` of :meth:`mtlfd.models.MTLfDNet.forward`: normalised
    affordance values (0 where absent), presence = the validity mask, primitive probabilities."""
    scales = torch.tensor(names.affordance_scales(), device=batch["affordances"].device)
    presence = batch["affordance_mask"].float()
    return {
        "affordances": batch["affordances"].float() / scales * presence,
        "presence": presence,
        "primitives": batch["primitives"].float(),
    }


class TeacherForcing(nn.Module):
    """Draws the teacher-forced rows of a batch and their noisy labels; tracks the prediction error.

    Args:
        probability: the share of samples whose control path gets labels, in [0, 1].
        momentum: decay of the running mean squared errors.
    """

    def __init__(self, probability: float, momentum: float = MOMENTUM) -> None:
        super().__init__()
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"model.teacher_forcing is a probability in [0, 1], got {probability}")
        self.probability = probability
        self.momentum = momentum
        n_aff, n_prim = len(names.AFFORDANCES), len(names.PRIMITIVES)
        self.widths = {"affordances": n_aff, "presence": n_aff, "primitives": n_prim}
        for key, width in self.widths.items():
            self.register_buffer(f"mse_{key}", torch.zeros(width), persistent=False)
            # per column: how much weight the running mean holds (1 - momentum^updates), for an unbiased mean
            self.register_buffer(f"weight_{key}", torch.zeros(width), persistent=False)

    def rms(self) -> dict[str, torch.Tensor]:
        """The running RMS error of each prediction, per output column; before any update, 1 for the
        normalised affordances and 0.5 for the probabilities (an untrained head's error)."""
        out = {}
        for key in self.widths:
            weight = getattr(self, f"weight_{key}")
            mean = getattr(self, f"mse_{key}") / weight.clamp(min=1e-12)
            start = torch.full_like(mean, 1.0 if key == "affordances" else 0.25)
            out[key] = torch.where(weight > 0, mean, start).sqrt()
        return out

    def draw(self, batch: Mapping[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The noisy labels (an ``aux_override``) and the (B,) bool rows they replace predictions in."""
        truth = ground_truth_override(batch)
        rows = torch.rand(truth["presence"].shape[0], device=truth["presence"].device) < self.probability
        noisy = {key: value + torch.randn_like(value) * self.rms()[key] for key, value in truth.items()}
        noisy["presence"] = noisy["presence"].clamp(0.0, 1.0)
        noisy["primitives"] = noisy["primitives"].clamp(0.0, 1.0)
        noisy["affordances"] = noisy["affordances"] * truth["presence"]
        return noisy, rows

    @torch.no_grad()
    def update(self, outputs: Mapping[str, Any], batch: Mapping[str, torch.Tensor]) -> None:
        """Moves the running errors towards this batch's (affordances on valid entries only)."""
        truth = ground_truth_override(batch)
        valid = truth["presence"]
        seen = valid.sum(0)
        squared = (outputs["affordances"].float() - truth["affordances"]) ** 2 * valid
        errors = {
            "affordances": (squared.sum(0) / seen.clamp(min=1.0), seen > 0),
            "primitives": (
                ((torch.sigmoid(outputs["primitive_logits"].float()) - truth["primitives"]) ** 2).mean(0),
                None,
            ),
        }
        if "presence_logits" in outputs:
            errors["presence"] = (
                ((torch.sigmoid(outputs["presence_logits"].float()) - valid) ** 2).mean(0),
                None,
            )
        for key, (error, columns) in errors.items():
            mse, weight = getattr(self, f"mse_{key}"), getattr(self, f"weight_{key}")
            seen = torch.ones_like(weight, dtype=torch.bool) if columns is None else columns.to(weight.device)
            # an affordance whose object is in no sample of the batch keeps its running error
            mse.copy_(
                torch.where(seen, self.momentum * mse + (1.0 - self.momentum) * error.to(mse.device), mse)
            )
            weight.copy_(torch.where(seen, self.momentum * weight + (1.0 - self.momentum), weight))
