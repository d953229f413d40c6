"""``MTLfDModule``: the LightningModule that trains the MT-LfD network with eq. 3.

It is built from plain mappings only (``model``, ``loss``, ``optimizer``, ``scheduler``,
``data_spec``), which are what ``save_hyperparameters`` stores, so a checkpoint is read by
``torch.load(weights_only=True)`` and rebuilt by :meth:`MTLfDModule.load_from_checkpoint` without
Hydra or any pickled code.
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
from mtlfd.training.teacher_forcing import TeacherForcing

#: The optimizer when none is given: the paper's Adam (``conf/optimizer/adam.yaml``).
DEFAULT_OPTIMIZER: dict[str, Any] = {"_target_": "torch.optim.Adam", "lr": 3e-4}
#: The speed head added to the model config when ``aux.speed > 0`` and ``model.heads.speed`` is unset.
SPEED_HEAD: dict[str, Any] = {"type": "mlp", "hidden": [256], "dropout": 0.0}


def _target_class(cfg: Mapping[str, Any], key: str, base: type) -> type:
    """The class ``cfg['_target_']`` names, checked to be a ``base`` (else one sentence naming ``key``)."""
    from hydra.utils import get_class

    target = cfg.get("_target_")
    try:
        cls = get_class(str(target))
    except Exception:  # hydra wraps the import error; the sentence below says what matters
        cls = None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"{key}._target_ '{target}' is not a {base.__module__}.{base.__name__} class")
    return cls


def check_optim_config(optimizer: Mapping[str, Any], scheduler: Mapping[str, Any] | None) -> None:
    """Raises ValueError (one sentence) for an optimizer or scheduler ``_target_`` that is not one, or
    a learning rate that is not > 0."""
    _target_class(optimizer, "optimizer", torch.optim.Optimizer)
    if not float(optimizer.get("lr", 1e-3)) > 0:
        raise ValueError(f"optimizer.lr must be > 0, got {optimizer.get('lr')}")
    if scheduler:
        _target_class(scheduler, "scheduler", torch.optim.lr_scheduler.LRScheduler)


def resolve_heads(model: Mapping[str, Any], weights: LossWeights) -> dict[str, Any]:
    """The model config with its speed head switched by the loss weight: ``aux.speed > 0`` adds
    :data:`SPEED_HEAD` (unless ``model.heads.speed`` shapes it), so one override turns CILRS's speed
    prediction on and the checkpoint's saved config rebuilds the same network.

    Raises:
        ValueError: ``model.heads.speed`` is set while ``aux.speed`` is 0 (the head would never train),
            or the control path reads predictions (``model.control_input`` ``predictions`` / ``both``,
            or ``model.teacher_forcing`` > 0) that no auxiliary loss trains (``aux=none``).
    """
    plain = to_plain(model)
    reads_predictions = plain.get("control_input", "features") != "features" or plain.get(
        "teacher_forcing", 0
    )
    if reads_predictions and weights.alpha == 0 and weights.beta == 0:
        raise ValueError(
            f"model.control_input={plain.get('control_input', 'features')} (teacher_forcing="
            f"{plain.get('teacher_forcing', 0)}) makes the controls read the auxiliary predictions, but "
            "the aux preset trains none of them (alpha = beta = 0); use aux=full or control_input=features"
        )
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
        optimizer: a ``torch.optim`` class as ``{"_target_": ..., **kwargs}`` (``conf/optimizer/``;
            default :data:`DEFAULT_OPTIMIZER`).
        scheduler: a ``torch.optim.lr_scheduler`` class as ``{"_target_": ..., **kwargs}``
            (``conf/scheduler/``), stepped every optimizer step; ``None`` or ``{}``: a constant lr.
        data_spec: what the data looked like (history, height, width, camera config) — kept for policies.
    """

    def __init__(
        self,
        model: Mapping[str, Any],
        loss: Mapping[str, Any],
        optimizer: Mapping[str, Any] | None = None,
        scheduler: Mapping[str, Any] | None = None,
        data_spec: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        weights = build_weights(to_plain(loss))
        plain = {
            "model": resolve_heads(model, weights),
            "loss": to_plain(loss),
            "optimizer": to_plain(optimizer or DEFAULT_OPTIMIZER),
            "scheduler": to_plain(scheduler or {}),
            "data_spec": to_plain(data_spec or {}),
        }
        check_optim_config(plain["optimizer"], plain["scheduler"])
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
        teacher_p = float(plain["model"].get("teacher_forcing", 0.0))
        self.teacher = TeacherForcing(teacher_p) if teacher_p > 0 else None

    def forward(self, frames: torch.Tensor, speed: torch.Tensor, command: torch.Tensor) -> dict[str, Any]:
        """See :meth:`mtlfd.models.MTLfDNet.forward`."""
        return self.net(frames, speed, command)

    def _step(
        self, batch: Mapping[str, torch.Tensor], teacher: bool = False
    ) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        """Forward + eq. 3; with ``teacher`` (training) part of the control path reads noisy labels."""
        if teacher and self.teacher is not None:
            override, rows = self.teacher.draw(batch)
            outputs = self.net(batch["frames"], batch["speed"], batch["command"], override, rows)
            self.teacher.update(outputs, batch)
        else:
            outputs = self.net(batch["frames"], batch["speed"], batch["command"])
        return outputs, mtlfd_loss(outputs, batch, self.weights, self._l2_params, self.net.label_columns)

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
        _, terms = self._step(batch, teacher=True)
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
        """The configured optimizer (Adam, lr 3e-4 by default) and scheduler, stepped per optimizer step."""
        from hydra.utils import instantiate

        optimizer = instantiate(self.hparams["optimizer"], params=self.parameters(), _convert_="all")
        if not self.hparams["scheduler"]:
            return {"optimizer": optimizer}
        scheduler = instantiate(self.hparams["scheduler"], optimizer=optimizer, _convert_="all")
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
