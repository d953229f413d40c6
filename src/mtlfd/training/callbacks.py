"""Training callbacks owned by mtlfd (Lightning's own ones are used through Hydra ``_target_``)."""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl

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
