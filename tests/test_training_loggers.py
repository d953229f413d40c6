"""Loggers: wandb is offline unless logged in or asked; the CSV logger appends and truncates exactly."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from mtlfd.training.loggers import ResumableCSVLogger, wandb_logger, wandb_mode


def test_wandb_mode(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))
    assert wandb_mode() == "offline"
    (tmp_path / "netrc").write_text("machine api.wandb.ai\n  login user\n  password x\n")
    assert wandb_mode() == "online"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert wandb_mode() == "disabled"


@pytest.mark.slow  # wandb starts its service process: ~25 s
def test_wandb_logger_runs_offline(tmp_path: Path) -> None:
    logger = wandb_logger(save_dir=str(tmp_path), project="mtlfd-test", name="t")
    logger.log_metrics({"val/control_mse": 0.5}, step=1)
    logger.experiment.finish()
    assert list((tmp_path / "wandb").glob("offline-run-*"))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def test_csv_logger_reopens_appends_and_truncates(tmp_path: Path) -> None:
    first = ResumableCSVLogger(str(tmp_path), name="", version="")
    for step in range(3):
        first.log_metrics({"train/loss": float(step)}, step=step)
    first.save()
    assert first.rows_on_disk() == 3
    second = ResumableCSVLogger(str(tmp_path), name="", version="")  # stock CSVLogger would delete the file
    second.truncate(2)
    second.log_metrics({"train/loss": 20.0, "val/control_mse": 1.0}, step=2)
    second.save()
    rows = _rows(second.metrics_file)
    assert [r["step"] for r in rows] == ["0", "1", "2"]
    assert (
        rows[-1]["train/loss"] == "20.0"
        and rows[-1]["val/control_mse"] == "1.0"
        and rows[0]["val/control_mse"] == ""
    )
