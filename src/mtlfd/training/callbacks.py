"""Training callbacks owned by mtlfd (Lightning's own ones are used through Hydra ``_target_``)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.loggers import WandbLogger

from mtlfd.overlay import frame_info_from_output, render_frame, write_clip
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
            "(lower optimizer.lr, or check the data with mtlfd-dataset verify)"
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


class AttentionClipCallback(pl.Callback):
    """Saves (and logs to wandb) a short overlay clip of the validation sequence at validation time.

    The validation loader is not shuffled and holds contiguous held-out sequences, so its first
    ``frames`` windows are consecutive frames: the clip shows the network's affordances, primitives,
    controls and attention on a real stretch of driving, next to the expert's labels.

    Args:
        frames: windows per clip (the first ones of the validation loader).
        every_n_epochs: write a clip every this many validation epochs.
        fps: clip frame rate, Hz (the dataset's recording rate reads in real time).
        dirpath: where clips go; default ``<trainer.log_dir or default_root_dir>/attention_clips``.
        suffix: ``.gif`` or ``.mp4``.
    """

    def __init__(
        self,
        frames: int = 24,
        every_n_epochs: int = 1,
        fps: float = 6.0,
        dirpath: str | None = None,
        suffix: str = ".gif",
    ) -> None:
        if frames < 1 or every_n_epochs < 1 or suffix not in (".gif", ".mp4"):
            raise ValueError(
                f"AttentionClipCallback needs frames >= 1, every_n_epochs >= 1 and suffix .gif/.mp4, "
                f"got frames={frames}, every_n_epochs={every_n_epochs}, suffix={suffix!r}"
            )
        self.frames, self.every_n_epochs, self.fps = frames, every_n_epochs, fps
        self.dirpath, self.suffix = dirpath, suffix
        self._rendered: list[np.ndarray] = []
        self.last_clip: Path | None = None

    def _active(self, trainer: pl.Trainer) -> bool:
        return (
            trainer.is_global_zero
            and not trainer.sanity_checking
            and trainer.current_epoch % self.every_n_epochs == 0
            and len(self._rendered) < self.frames
        )

    def on_validation_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._rendered = []

    @torch.no_grad()
    def on_validation_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Mapping[str, torch.Tensor],
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        """Renders the batch's first windows until the clip has ``frames`` frames."""
        if not self._active(trainer):
            return
        n = min(self.frames - len(self._rendered), batch["frames"].shape[0])
        output = pl_module(batch["frames"][:n], batch["speed"][:n], batch["command"][:n])
        current = (batch["frames"][:n, -1].permute(0, 2, 3, 1).float().clamp(0, 1) * 255).byte().cpu().numpy()
        for i in range(n):
            info = frame_info_from_output(
                current[i],
                int(batch["command"][i]),
                float(batch["speed"][i]),
                output,
                index=i,
                expert_controls=batch["controls"][i].float().cpu().numpy(),
                true_affordances=batch["affordances"][i].float().cpu().numpy(),
                affordance_mask=batch["affordance_mask"][i].cpu().numpy(),
            )
            self._rendered.append(render_frame(info))

    def on_validation_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        """Writes the clip and hands it (and its first frame as an image) to every wandb logger."""
        if not self._rendered or trainer.sanity_checking or not trainer.is_global_zero:
            return
        root = Path(self.dirpath or trainer.log_dir or trainer.default_root_dir)
        folder = root if self.dirpath else root / "attention_clips"
        name = f"epoch{trainer.current_epoch:03d}_step{trainer.global_step:06d}{self.suffix}"
        self.last_clip = write_clip(self._rendered, folder / name, self.fps)
        first, self._rendered = self._rendered[0], []
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                # the clip, and its first frame as a still (wandb's media panel shows stills per step)
                logger.log_video("val/attention_clip", [str(self.last_clip)], step=trainer.global_step)
                logger.log_image("val/attention_frame", [first], step=trainer.global_step)
