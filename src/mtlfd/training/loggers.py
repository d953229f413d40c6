"""Loggers: a CSV logger that survives a kill and a resume, and a wandb logger that is offline by default.

Lightning's stock ``CSVLogger`` deletes an existing ``metrics.csv`` when it reopens a run folder and
flushes only every 100 steps, so a run killed and resumed in place would lose its curve. The logger
here appends instead, flushes whenever a checkpoint is written, and can be truncated back to the
rows a checkpoint had seen (see :class:`mtlfd.training.callbacks.ResumableMetrics`).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from lightning.fabric.loggers.logger import rank_zero_experiment
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.utilities.rank_zero import rank_zero_only


class _AppendingWriter(ExperimentWriter):
    """An experiment writer that keeps an existing metrics file and its header."""

    def _check_log_dir_exists(self) -> None:
        path = Path(self.metrics_file_path)
        if path.is_file():
            with path.open(newline="") as file:
                self.metrics_keys = sorted(next(csv.reader(file), []))


class ResumableCSVLogger(CSVLogger):
    """``CSVLogger`` that appends to ``<save_dir>/<name>/<version>/metrics.csv`` across resumes."""

    @property
    @rank_zero_experiment
    def experiment(self) -> _AppendingWriter:
        """The writer (created on first use, keeping what an earlier run wrote)."""
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment

    @property
    def metrics_file(self) -> Path:
        """Where the rows go."""
        return Path(self.log_dir) / ExperimentWriter.NAME_METRICS_FILE

    def after_save_checkpoint(self, checkpoint_callback: Any) -> None:
        """Flushes, so every row a checkpoint has seen is on disk before a possible kill."""
        self.save()

    def rows_on_disk(self) -> int:
        """Flushes and counts the data rows in the metrics file."""
        self.save()
        if not self.metrics_file.is_file():
            return 0
        with self.metrics_file.open(newline="") as file:
            return max(0, sum(1 for _ in csv.reader(file)) - 1)

    @rank_zero_only
    def truncate(self, rows: int) -> None:
        """Keeps the first ``rows`` data rows (drops what a killed run logged after its checkpoint)."""
        if not self.metrics_file.is_file():
            return
        with self.metrics_file.open(newline="") as file:
            lines = list(csv.reader(file))
        with self.metrics_file.open("w", newline="") as file:
            csv.writer(file).writerows(lines[: rows + 1])


def _wandb_logged_in() -> bool:
    """True when an API key is set in the environment or in ``~/.netrc`` (what ``wandb login`` writes)."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    netrc = Path(os.environ.get("NETRC", Path.home() / ".netrc"))
    return netrc.is_file() and "api.wandb.ai" in netrc.read_text(errors="ignore")


def wandb_mode() -> str:
    """``WANDB_MODE`` if set, else ``online`` when logged in, else ``offline`` (no network, no prompt)."""
    return os.environ.get("WANDB_MODE") or ("online" if _wandb_logged_in() else "offline")


def wandb_logger(save_dir: str, project: str = "mtlfd", **kwargs: Any) -> Any:
    """A Lightning ``WandbLogger`` in :func:`wandb_mode`, writing under ``$WANDB_DIR/wandb`` when that is
    set (the user's choice, as wandb itself documents it) and under ``save_dir/wandb`` otherwise."""
    from lightning.pytorch.loggers import WandbLogger

    mode = wandb_mode()
    os.environ.setdefault("WANDB_MODE", mode)
    logger = WandbLogger(save_dir=save_dir, project=project, offline=mode == "offline", **kwargs)
    if os.environ.get("WANDB_DIR"):
        # only wandb's files move: trainer.log_dir (attention clips, ...) stays the run folder
        logger._wandb_init["dir"] = os.environ["WANDB_DIR"]
    return logger
