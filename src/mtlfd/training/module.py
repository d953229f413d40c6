"""``MTLfDModule``: the LightningModule that trains the MT-LfD network with eq. 3.

It is built from plain mappings only (``model``, ``loss``, ``optim``, ``data_spec``), which are what
``save_hyperparameters`` stores, so a checkpoint is read by ``torch.load(weights_only=True)`` and
rebuilt by :meth:`MTLfDModule.load_from_checkpoint` without Hydra or any pickled code.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
import torch

from mtlfd.models import build_network
from mtlfd.plain import to_plain
from mtlfd.training.losses import LossWeights, build_weights, l2_parameters, mtlfd_loss
from mtlfd.training.metrics import Figure3Metrics

#: Learning-rate schedules (``optim.scheduler.type``); all step per optimizer step.
SCHEDULES = ("none", "step", "cosine")
#: The speed head added to the model config when ``aux.speed > 0`` and ``model.heads.speed`` is unset.
SPEED_HEAD: dict[str, Any] = {"type": "mlp", "hidden": [256], "dropout": 0.0}


def check_optim_config(optim: Mapping[str, Any]) -> None:
    """Raises ValueError (one sentence) for a non-positive lr or an unknown schedule."""
    if not float(optim.get("lr", 3e-4)) > 0:
        raise ValueError(f"optim.lr must be > 0, got {optim.get('lr')}")
    kind = (optim.get("scheduler") or {}).get("type", "none")
    if kind not in SCHEDULES:
        raise ValueError(f"unknown optim.scheduler.type '{kind}'; valid names: {', '.join(SCHEDULES)}")


def resolve_heads(model: Mapping[str, Any], weights: LossWeights) -> dict[str, Any]:
    """The model config with its speed head switched by the loss weight: ``aux.speed > 0`` adds
    :data:`SPEED_HEAD` (unless ``model.heads.speed`` shapes it), so one override turns CILRS's speed
    prediction on and the checkpoint's saved config rebuilds the same network.

    Raises:
        ValueError: ``model.heads.speed`` is set while ``aux.speed`` is 0 (the head would never train).
    """
    plain = to_plain(model)
    heads = plain.get("heads")
    has_speed = bool(heads and heads.get("speed"))
    if has_speed and weights.speed == 0:
        raise ValueError(
            "model.heads.speed is set but aux.speed=0; the speed head is switched on by aux.speed > 0 "
            "(e.g. aux.speed=0.05), model.heads.speed only shapes it"
        )
    if weights.speed > 0 and not has_speed:
        from mtlfd.models.mtlfd import DEFAULT_HEADS

        plain["heads"] = {**(heads or DEFAULT_HEADS), "speed": dict(SPEED_HEAD)}
    return plain


class MTLfDModule(pl.LightningModule):
    """Trains :class:`mtlfd.models.MTLfDNet` on demonstration batches.

    Args:
        model: config of :func:`mtlfd.models.build_network` (``history``, ``encoder``, ``fusion``, ...);
            the speed head is added per :func:`resolve_heads`; ``channels_last`` converts the weights
            to NHWC and ``compile`` wraps the network's forward in ``torch.compile`` (training speed only).
        loss: loss-weight preset, ``{"type": "full" | "none" | ..., alpha?, beta?, gamma?, presence?,
            speed?, l2?}`` (:mod:`mtlfd.training.losses`).
        optim: ``lr`` (default 3e-4, the paper's), ``betas``, ``weight_decay``, ``scheduler``
            (``{"type": "none" | "step" | "cosine", step_size, gamma, min_lr_ratio}``, in optimizer steps).
        data_spec: what the data looked like (history, height, width, camera config) — kept for policies.
    """

    def __init__(
        self,
        model: Mapping[str, Any],
        loss: Mapping[str, Any],
        optim: Mapping[str, Any] | None = None,
        data_spec: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        weights = build_weights(to_plain(loss))
        plain = {
            "model": resolve_heads(model, weights),
            "loss": to_plain(loss),
            "optim": to_plain(optim or {}),
            "data_spec": to_plain(data_spec or {}),
        }
        check_optim_config(plain["optim"])
        self.save_hyperparameters(plain)
        self.weights = weights
        self.net = build_network(plain["model"])
        if plain["model"].get("channels_last"):
            self.net = self.net.to(memory_format=torch.channels_last)
        if plain["model"].get("compile"):
            # compiled in place: the parameters and state_dict keys stay those of the plain network, so
            # checkpoints load into Policy and exports without torch.compile
            self.net.compile()
        self._l2_params = l2_parameters(self.net, weights.l2)
        self.val_metrics = Figure3Metrics()

    def forward(self, frames: torch.Tensor, speed: torch.Tensor, command: torch.Tensor) -> dict[str, Any]:
        """See :meth:`mtlfd.models.MTLfDNet.forward`."""
        return self.net(frames, speed, command)

    def _step(self, batch: Mapping[str, torch.Tensor]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        outputs = self.net(batch["frames"], batch["speed"], batch["command"])
        return outputs, mtlfd_loss(outputs, batch, self.weights, self._l2_params)

    def _logs_this_step(self) -> bool:
        """Whether the Trainer writes step metrics after this step (every ``log_every_n_steps``).

        Step-level values logged on other steps are discarded by Lightning anyway, and ``self.log``
        costs ~1 ms of Python per call, so skipping them keeps the step as cheap as a hand loop.
        """
        trainer = self._trainer
        if trainer is None:
            return True
        return (self.global_step + 1) % max(1, trainer.log_every_n_steps) == 0 or bool(trainer.fast_dev_run)

    def training_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        """Eq. 3 on one batch; logs the total and each unweighted term under ``train/`` on logging steps
        (``control``, ``affordances``, ``primitives``, ``l2``, and ``presence`` / ``speed`` with those
        heads), so ``train/loss`` can be read term by term."""
        _, terms = self._step(batch)
        if self._logs_this_step():
            size = batch["controls"].shape[0]
            self.log("train/loss", terms["loss"], prog_bar=True, batch_size=size)
            self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "loss"}, batch_size=size)
        return terms["loss"]

    def validation_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> None:
        """Accumulates the Figure 3 metrics; logs the validation loss."""
        outputs, terms = self._step(batch)
        self.val_metrics.update(outputs, batch)
        self.log("val/loss", terms["loss"], batch_size=batch["controls"].shape[0], sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        """Logs the :class:`Figure3Metrics` under ``val/``: ``control_mse`` (+ per control),
        ``affordance_mae`` (+ per affordance, raw units), ``presence_accuracy`` (+ per affordance),
        ``primitive_accuracy`` (exact match, + per label, mean per label, macro-F1, chance levels) and
        ``speed_mae`` (m/s) with a speed head."""
        # compute() already reduced across ranks, so every rank holds the same values: the sync is a no-op
        # average that keeps Lightning's DDP bookkeeping (and its warning) satisfied
        self.log_dict({f"val/{k}": v for k, v in self.val_metrics.compute().items()}, sync_dist=True)
        self.val_metrics.reset()

    def configure_optimizers(self) -> dict[str, Any]:
        """Adam (lr 3e-4 by default) with the configured per-step decay."""
        optim = self.hparams["optim"]
        optimizer = torch.optim.Adam(
            self.parameters(),
            lr=float(optim.get("lr", 3e-4)),
            betas=tuple(optim.get("betas", (0.9, 0.999))),
            weight_decay=float(optim.get("weight_decay", 0.0)),
        )
        sched = optim.get("scheduler") or {"type": "none"}
        if sched["type"] == "none":
            return {"optimizer": optimizer}
        if sched["type"] == "step":
            scheduler = torch.optim.lr_scheduler.StepLR(
                optimizer, step_size=int(sched.get("step_size", 10_000)), gamma=float(sched.get("gamma", 0.5))
            )
        else:
            total = max(1, int(self.trainer.estimated_stepping_batches))
            floor = float(sched.get("min_lr_ratio", 0.01)) * float(optim.get("lr", 3e-4))
            scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=total, eta_min=floor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
