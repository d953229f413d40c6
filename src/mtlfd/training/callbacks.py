"""Training callbacks owned by mtlfd (Lightning's own ones are used through Hydra ``_target_``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
import torch

from mtlfd.training.loggers import ResumableCSVLogger


class ResumableMetrics(pl.Callback):
    """Makes a killed-and-resumed run's metrics file equal an uninterrupted run's.

    Each checkpoint stores how many rows every :class:`ResumableCSVLogger` had written; on resume the
    files are cut back to that count before training continues, so rows logged between the last
    checkpoint and the kill are dropped (they are logged again) and nothing earlier is lost.
    """

    def __init__(self) -> None:
        self._trainer: pl.Trainer | None = None
        self._restored: list[int] | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        self._trainer = trainer

    @staticmethod
    def _csv_loggers(trainer: pl.Trainer) -> list[ResumableCSVLogger]:
        return [lg for lg in trainer.loggers if isinstance(lg, ResumableCSVLogger)]

    def state_dict(self) -> dict[str, Any]:
        """``{"rows": [data rows of each CSV logger]}`` at checkpoint time (only rank 0 writes files)."""
        if self._trainer is None or not self._trainer.is_global_zero:
            return {"rows": []}
        return {"rows": [lg.rows_on_disk() for lg in self._csv_loggers(self._trainer)]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._restored = list(state_dict.get("rows", []))

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._restored or not trainer.is_global_zero:
            return
        for logger, rows in zip(self._csv_loggers(trainer), self._restored, strict=False):
            logger.truncate(rows)
        self._restored = None


class NonFiniteError(RuntimeError):
    """Training met a NaN or infinite loss, gradient or weight; the message names the batch's frames."""


def batch_frames(batch: Any, limit: int = 6) -> str:
    """``"ep_000003 frame 17, ep_000003 frame 18, ... (+26 more)"``: where a batch's windows end.

    Uses the ``episode_index`` / ``frame_index`` entries that ``WindowDataset`` serves; a batch
    without them (a synthetic one) is described as such.
    """
    if not isinstance(batch, Mapping) or "episode_index" not in batch or "frame_index" not in batch:
        return "a batch without episode / frame ids"
    pairs = list(zip(batch["episode_index"].tolist(), batch["frame_index"].tolist(), strict=True))
    shown = ", ".join(f"ep_{e:06d} frame {f}" for e, f in pairs[:limit])
    return shown + (f" (+{len(pairs) - limit} more)" if len(pairs) > limit else "")


class StopOnNonFinite(pl.Callback):
    """Stops training at the first non-finite loss or gradient, and never checkpoints a NaN state.

    * the training loss is checked before ``backward`` (single process: the error names the batch);
    * the gradients are checked before every optimizer step, so a NaN never reaches the weights
      (with DDP the gradients are all-reduced, so every rank stops together here). Under fp16 mixed
      precision the gradient scaler skips overflowing steps itself, so only the loss is checked;
    * the validation loss is checked before the checkpoint callbacks run (they run after this one);
    * every parameter is checked when a checkpoint is about to be written.

    Each check raises :class:`NonFiniteError`, which ``mtlfd-train`` prints as one sentence naming
    the step and the batch's episodes and frames (``ep_000003 frame 17``).
    """

    def __init__(self) -> None:
        self._batch: Any = None
        self._loss_error: str | None = None

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any,
                             batch_idx: int) -> None:  # fmt: skip
        self._batch = batch

    def _stop(self, trainer: pl.Trainer, what: str) -> None:
        raise NonFiniteError(
            f"training stopped at step {trainer.global_step}: {what} on the batch of "
            f"{batch_frames(self._batch)}; no checkpoint was written from this state "
            "(lower optim.lr, or check the data with mtlfd-dataset verify)"
        )

    def on_before_backward(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, loss: torch.Tensor
    ) -> None:
        if bool(torch.isfinite(loss.detach()).all()):
            return
        what = f"the loss is {loss.detach().float().sum().item()}"
        if trainer.world_size == 1:
            self._stop(trainer, what)
        self._loss_error = what  # with DDP, stop on every rank together at the gradient check

    def on_before_optimizer_step(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, optimizer: Any
    ) -> None:
        if getattr(trainer.precision_plugin, "scaler", None) is not None:
            return  # fp16 loss scaling: inf gradients are expected and the step is skipped
        named = [(n, p.grad) for n, p in pl_module.named_parameters() if p.grad is not None]
        if not named:
            return
        norms = torch._foreach_norm([g for _, g in named])
        if bool(torch.isfinite(torch.stack(norms)).all()):
            return
        bad = [n for (n, _), norm in zip(named, norms, strict=True) if not math.isfinite(float(norm))]
        shown = ", ".join(bad[:3]) + (f" (+{len(bad) - 3} more)" if len(bad) > 3 else "")
        self._stop(trainer, self._loss_error or f"the gradient of {shown} is not finite")

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        loss = trainer.callback_metrics.get("val/loss")
        if loss is not None and not math.isfinite(float(loss)):
            self._batch = None
            raise NonFiniteError(
                f"training stopped at step {trainer.global_step}: the validation loss is {float(loss)}; "
                "no checkpoint was written from this state (check the data with mtlfd-dataset verify)"
            )

    def on_save_checkpoint(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                           checkpoint: dict[str, Any]) -> None:  # fmt: skip
        bad = [n for n, p in pl_module.named_parameters() if not bool(torch.isfinite(p.detach()).all())]
        if bad:
            self._stop(trainer, f"the weights {', '.join(bad[:3])} are not finite")
