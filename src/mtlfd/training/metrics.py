"""Validation metrics of the paper's Figure 3, accumulated exactly over an epoch (and across DDP ranks).

Every metric is a per-column ``sum / count`` pair, so masked entries (affordances with nothing there)
and uneven last batches are weighted correctly, which a mean of batch means would not do.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torchmetrics import Metric

from mtlfd import names


class ColumnMean(Metric):
    """Per-column mean of values with per-column counts; a column with no count reads NaN."""

    full_state_update = False

    def __init__(self, columns: int) -> None:
        super().__init__()
        self.add_state("total", default=torch.zeros(columns, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(columns, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, total: torch.Tensor, count: torch.Tensor) -> None:
        """Adds column sums ``total`` (C,) over ``count`` (C,) samples."""
        self.total += total.double()
        self.count += count.double()

    def compute(self) -> torch.Tensor:
        """(C,) means, NaN where nothing was counted."""
        return torch.where(self.count > 0, self.total / self.count.clamp(min=1), torch.nan)


class Figure3Metrics(nn.Module):
    """Control MSE (per control), affordance MAE (per affordance, raw units, masked), presence accuracy
    (per affordance), primitive accuracy (exact match, per label, macro-F1, and the chance levels of the
    validation labels) and speed MAE over a validation epoch.

    Chance levels are what the best *constant* prediction scores on these labels (the label prior):
    ``primitive_chance_exact`` the frequency of the most common label vector, and
    ``primitive_chance_label_accuracy`` the mean over labels of ``max(p, 1 - p)``. A network whose
    primitive accuracy sits at these lines has learned nothing about the primitives.
    """

    def __init__(self) -> None:
        super().__init__()
        n_prim = len(names.PRIMITIVES)
        self.control = ColumnMean(len(names.CONTROLS))
        self.affordance = ColumnMean(len(names.AFFORDANCES))
        self.presence = ColumnMean(len(names.AFFORDANCES))
        self.mask_rate = ColumnMean(len(names.AFFORDANCES))  # how often each affordance's object is there
        self.primitive = ColumnMean(n_prim + 1)  # last column: exact match
        self.primitive_rates = ColumnMean(3 * n_prim)  # per sample: true positives, predicted, positives
        self.label_vectors = ColumnMean(2**n_prim)  # frequency of each label vector (as 8-bit codes)
        self.speed = ColumnMean(1)
        self.register_buffer("scales", torch.tensor(names.affordance_scales()), persistent=False)
        self.register_buffer("bits", 2 ** torch.arange(n_prim), persistent=False)

    def update(self, outputs: Mapping[str, Any], batch: Mapping[str, torch.Tensor]) -> None:
        """Accumulates one batch (model outputs as in ``MTLfDNet.forward``, targets as in the batch table)."""
        n = batch["controls"].new_full((), batch["controls"].shape[0])
        sq = (outputs["controls"].float() - batch["controls"]) ** 2
        self.control.update(sq.sum(0), n.expand(sq.shape[1]))
        mask = batch["affordance_mask"].float()
        err = (outputs["affordances"].float() * self.scales - batch["affordances"]).abs() * mask
        self.affordance.update(err.sum(0), mask.sum(0))
        correct = ((outputs["primitive_logits"] > 0).float() == batch["primitives"]).float()
        exact = correct.min(dim=1).values
        self.primitive.update(
            torch.cat([correct.sum(0), exact.sum().view(1)]), n.expand(correct.shape[1] + 1)
        )
        predicted, target = (outputs["primitive_logits"] > 0).float(), batch["primitives"].float()
        counts = torch.cat([(predicted * target).sum(0), predicted.sum(0), target.sum(0)])
        self.primitive_rates.update(counts, n.expand(counts.shape[0]))
        codes = (target.round().long() * self.bits).sum(1)
        histogram = torch.bincount(codes, minlength=2 ** target.shape[1]).double()
        self.label_vectors.update(histogram, n.expand(histogram.shape[0]))
        if "presence_logits" in outputs:
            hit = ((outputs["presence_logits"] > 0) == batch["affordance_mask"].bool()).float()
            self.presence.update(hit.sum(0), n.expand(hit.shape[1]))
            self.mask_rate.update(mask.sum(0), n.expand(mask.shape[1]))
        if "speed" in outputs:
            err = (outputs["speed"].float() * names.SPEED_CAP_MS - batch["speed"].float()).abs()
            self.speed.update(err.sum().view(1), n.view(1))

    def compute(self) -> dict[str, torch.Tensor]:
        """The epoch's metrics by name: ``control_mse``, ``control_mse_<c>``, ``affordance_mae``,
        ``affordance_mae_<a>``, ``primitive_accuracy`` (exact match), ``primitive_accuracy_<p>``,
        ``primitive_label_accuracy`` (mean per label), ``primitive_f1`` (macro over labels; a label
        never predicted nor present scores 1), ``primitive_chance_exact``,
        ``primitive_chance_label_accuracy``; with those heads also ``presence_accuracy``,
        ``presence_accuracy_<a>``, ``presence_chance_accuracy`` (always guessing each affordance's more
        common state) and ``speed_mae`` (m/s)."""
        control, aff, prim = self.control.compute(), self.affordance.compute(), self.primitive.compute()
        out = {"control_mse": control.mean(), "affordance_mae": aff.nanmean(), "primitive_accuracy": prim[-1]}
        out.update({f"control_mse_{c}": control[i] for i, c in enumerate(names.CONTROLS)})
        out.update({f"affordance_mae_{a}": aff[i] for i, a in enumerate(names.AFFORDANCES)})
        out.update({f"primitive_accuracy_{p}": prim[i] for i, p in enumerate(names.PRIMITIVES)})
        out["primitive_label_accuracy"] = prim[:-1].mean()
        # compute() (not the raw states) so that DDP ranks are reduced first; rates share one count
        tp, pred, pos = self.primitive_rates.compute().view(3, -1)
        denominator = pred + pos
        f1 = torch.where(denominator > 0, 2 * tp / denominator.clamp(min=1e-12), torch.ones_like(tp))
        out["primitive_f1"] = f1.mean()
        out["primitive_chance_exact"] = self.label_vectors.compute().max()
        out["primitive_chance_label_accuracy"] = torch.maximum(pos, 1 - pos).mean()
        if self.presence.count.sum() > 0:
            presence = self.presence.compute()
            out["presence_accuracy"] = presence.mean()
            rate = self.mask_rate.compute()
            out["presence_chance_accuracy"] = torch.maximum(rate, 1 - rate).mean()
            out.update({f"presence_accuracy_{a}": presence[i] for i, a in enumerate(names.AFFORDANCES)})
        if self.speed.count.sum() > 0:
            out["speed_mae"] = self.speed.compute().reshape(-1)[0]
        return {k: v.float() for k, v in out.items()}

    def reset(self) -> None:
        """Clears the accumulators for the next epoch."""
        for metric in (
            self.control,
            self.affordance,
            self.presence,
            self.mask_rate,
            self.primitive,
            self.primitive_rates,
            self.label_vectors,
            self.speed,
        ):
            metric.reset()
