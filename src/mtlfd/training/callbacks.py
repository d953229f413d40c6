"""Training callbacks owned by mtlfd (Lightning's own ones are used through Hydra ``_target_``)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
import torch

from mtlfd.training.loggers import ResumableCSVLogger

log = logging.getLogger(__name__)

#: The README's CPU-sized run, suggested when a long run starts on a CPU.
CPU_RECIPE = (
    "python train.py encoder=small_cnn sim=tiny data=tiny sim.sensors.rgb.width=128 "
    "sim.sensors.rgb.height=72 trainer.max_steps=600 trainer.val_check_interval=100"
)


def format_duration(seconds: float) -> str:
    """``42 s``, ``17 min``, ``5.3 h`` or ``2.1 days``: a duration a person reads at a glance."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


class RunTimeEstimate(pl.Callback):
    """Says, a few steps into training, how long a step takes here and how long the whole run will take.

    After ``warmup`` optimizer steps (first-step costs: allocation, cuDNN autotuning, compilation) it
    times the next ``steps`` and logs ``s/step``, samples/s, and the time the remaining steps of
    ``trainer.max_steps`` will take on this machine (validation not included). When the run is on a
    CPU and would take longer than ``cpu_warn_hours``, it also names the CPU-sized recipe, since the
    paper's model is sized for GPUs.

    Args:
        warmup: steps not timed.
        steps: steps timed.
        cpu_warn_hours: on a CPU, a run estimated longer than this gets the recipe pointer.
        cpu_recipe: the command suggested instead.
    """

    def __init__(
        self, warmup: int = 1, steps: int = 3, cpu_warn_hours: float = 1.0, cpu_recipe: str = CPU_RECIPE
    ) -> None:
        if warmup < 0 or steps < 1:
            raise ValueError(f"RunTimeEstimate needs warmup >= 0 and steps >= 1, got {warmup}, {steps}")
        self.warmup, self.steps = warmup, steps
        self.cpu_warn_hours, self.cpu_recipe = cpu_warn_hours, cpu_recipe
        self._start: float | None = None
        self._first_step: int | None = None
        self.estimate: dict[str, Any] | None = None

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if self.estimate is not None or trainer.sanity_checking:
            return
        if self._first_step is None:  # the step count before this (possibly resumed) run's first step
            self._first_step = trainer.global_step - 1
        done = trainer.global_step - self._first_step  # optimizer steps this run has taken
        if done == self.warmup:
            self._start = time.perf_counter()
        elif done == self.warmup + self.steps and self._start is not None:
            self._report(trainer, (time.perf_counter() - self._start) / self.steps, batch)

    def _report(self, trainer: pl.Trainer, step_s: float, batch: Any) -> None:
        device = trainer.strategy.root_device.type
        size = batch["controls"].shape[0] if isinstance(batch, dict) and "controls" in batch else None
        remaining = max(0, trainer.max_steps - trainer.global_step) if trainer.max_steps > 0 else None
        self.estimate = {"step_s": step_s, "device": device, "remaining_steps": remaining}
        parts = [f"measured {step_s:.3g} s/step on {device}"]
        if size:
            parts[0] += f" ({size * trainer.world_size / step_s:.1f} samples/s)"
        if remaining is not None:
            self.estimate["remaining_s"] = remaining * step_s
            parts.append(
                f"the remaining {remaining} steps take ~{format_duration(remaining * step_s)} "
                "on this machine (validation not included)"
            )
        message = "; ".join(parts)
        if not trainer.is_global_zero:
            return
        long_on_cpu = device == "cpu" and self.estimate.get("remaining_s", 0.0) > self.cpu_warn_hours * 3600
        if long_on_cpu:
            log.warning(
                "%s. This model is sized for a GPU (trainer=gpu); on a CPU the CPU-sized recipe is: %s",
                message,
                self.cpu_recipe,
            )
        else:
            log.info("%s", message)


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
