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
    """Control MSE (per control), affordance MAE (per affordance, raw units, masked), primitive accuracy
    (exact match and per label) over a validation epoch."""

    def __init__(self) -> None:
        super().__init__()
        self.control = ColumnMean(len(names.CONTROLS))
        self.affordance = ColumnMean(len(names.AFFORDANCES))
        self.primitive = ColumnMean(len(names.PRIMITIVES) + 1)  # last column: exact match
        self.register_buffer("scales", torch.tensor(names.affordance_scales()), persistent=False)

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

    def compute(self) -> dict[str, torch.Tensor]:
        """The epoch's metrics by name (``control_mse``, ``control_mse_<c>``, ``affordance_mae``,
        ``affordance_mae_<a>``, ``primitive_accuracy`` (exact match), ``primitive_accuracy_<p>``)."""
        control, aff, prim = self.control.compute(), self.affordance.compute(), self.primitive.compute()
        out = {"control_mse": control.mean(), "affordance_mae": aff.nanmean(), "primitive_accuracy": prim[-1]}
        out.update({f"control_mse_{c}": control[i] for i, c in enumerate(names.CONTROLS)})
        out.update({f"affordance_mae_{a}": aff[i] for i, a in enumerate(names.AFFORDANCES)})
        out.update({f"primitive_accuracy_{p}": prim[i] for i, p in enumerate(names.PRIMITIVES)})
        return {k: v.float() for k, v in out.items()}

    def reset(self) -> None:
        """Clears the accumulators for the next epoch."""
        for metric in (self.control, self.affordance, self.primitive):
            metric.reset()
