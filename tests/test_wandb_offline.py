"""wandb offline, end to end: a real tiny training run with ``logger=wandb`` and ``mtlfd-report wandb=true``.

Both write an offline run folder (``<WANDB_DIR>/wandb/offline-run-*``) that ``wandb sync`` would upload;
the tests read what landed there. wandb 0.31 writes no ``files/wandb-summary.json`` offline, so they read
the history records of ``run-*.wandb`` (LevelDB log framing around ``Record`` protobufs, the format
``wandb sync`` reads) and look for the media files (``files/media/images``, ``videos``, ``table``).
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fixtures_data import real_dataset_path
from hydra import compose, initialize_config_dir

from mtlfd.paths import config_dir
from mtlfd.training.train import train


@pytest.fixture(scope="session")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return real_dataset_path(tmp_path_factory)


def _offline_run(wandb_dir: Path) -> Path:
    """The single offline run folder under ``wandb_dir``."""
    runs = sorted(wandb_dir.rglob("offline-run-*"))
    assert len(runs) == 1, f"expected one offline run under {wandb_dir}, found {runs}"
    return runs[0]


_BLOCK, _HEADER = 32768, 7  # LevelDB log blocks; per-record header: crc32 (4), length (2), type (1)


def _records(path: Path) -> Iterator[Any]:
    """The ``Record`` protobufs of a ``.wandb`` file (FULL = 1, FIRST/MIDDLE/LAST = 2/3/4 chunks)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B", f"{path} is not a wandb record file"
    pos, chunk = 7, b""
    while pos + _HEADER <= len(data):
        left = _BLOCK - pos % _BLOCK
        _crc, length, kind = struct.unpack("<IHB", data[pos : pos + _HEADER])
        if left < _HEADER or (length == 0 and kind == 0):  # block trailer padding
            pos += left
            continue
        if pos + _HEADER + length > len(data):  # a record still being written
            return
        chunk += data[pos + _HEADER : pos + _HEADER + length]
        pos += _HEADER + length
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(chunk)
            chunk = b""
            yield record


def _history(run: Path, timeout_s: float = 60.0) -> dict[str, list[Any]]:
    """Every logged key (nested keys joined with ``/``) and its values in logging order.

    ``wandb.finish()`` returns before wandb-core has flushed the file, so this rereads it until the
    run's ``exit`` record (written after every history record) is there.
    """
    (record_file,) = run.glob("run-*.wandb")
    deadline = time.monotonic() + timeout_s
    while True:
        records = list(_records(record_file))
        if any(r.WhichOneof("record_type") == "exit" for r in records) or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    history: dict[str, list[Any]] = {}
    for record in records:
        if record.WhichOneof("record_type") == "history":
            for item in record.history.item:
                key = item.key or "/".join(item.nested_key)
                history.setdefault(key, []).append(json.loads(item.value_json))
    return history


@pytest.mark.slow  # wandb's service process + a 20-step CPU run: ~40 s
def test_training_with_wandb_logger_writes_offline_run(
    real_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    wandb_dir = tmp_path / "wandb_root"
    wandb_dir.mkdir()
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(wandb_dir))
    overrides = [
        "logger=wandb", "callbacks=[default,attention_clip]", "callbacks.attention_clip.frames=4",
        "encoder=small_cnn", "encoder.channels=[8,8,8,8,8]", "model.feature_dim=16", "data.history=2",
        f"data.path={real_dataset}", "data.generate=null", "data.batch_size=4", "data.val_fraction=0.2",
        "data.augment=null", "trainer.max_steps=20", "trainer.val_check_interval=10",
        "trainer.log_every_n_steps=1", "trainer.enable_progress_bar=false", "trainer.accelerator=cpu",
        f"paths.output_dir={tmp_path / 'run'}",
    ]  # fmt: skip
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    train(cfg)
    import wandb

    wandb.finish()  # Lightning leaves the run open; finishing writes the summary and closes the .wandb file
    run = _offline_run(wandb_dir)
    history = _history(run)
    for key in ("train/loss", "val/control_mse", "val/primitive_accuracy", "trainer/global_step"):
        assert key in history, f"{key} not logged; the run has {sorted(history)}"
    assert len(history["train/loss"]) >= 19 and len(history["val/control_mse"]) == 2  # every step, 2 vals
    assert history["val/attention_clip/_type"] == ["videos"] * 2
    assert history["val/attention_frame/_type"] == ["images/separated"] * 2
    assert list((tmp_path / "run" / "attention_clips").glob("*.gif")), "clips left the run folder"
    media = run / "files" / "media"
    assert list((media / "videos").rglob("*.gif")), "the attention clip did not reach the run folder"
    assert list((media / "images").rglob("*.png")), "the attention still did not reach the run folder"


@pytest.mark.slow  # wandb's service process: ~20 s
def test_report_wandb_logs_table_and_plots(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from test_eval_report import VARIANTS, _write_job

    from mtlfd.eval.report import write_report

    root = tmp_path / "multirun" / "2026-12-14" / "03-00-00"
    for job, ((fusion, aux), scale) in enumerate((v, s) for v, s in VARIANTS.items() for _ in range(2)):
        _write_job(root / str(job), fusion, aux, job % 2, scale)
    wandb_dir = tmp_path / "wandb_root"
    wandb_dir.mkdir()
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(wandb_dir))
    out = write_report(root, tmp_path / "report", wandb=True)
    run = _offline_run(wandb_dir)
    history = _history(run)
    assert history["report/table/_type"] == ["table-file"]
    assert history["report/table/nrows"] == [len(out["rows"])] and len(out["rows"]) == len(VARIANTS)
    for plot in out["plots"]:
        assert history[f"report/{plot.stem}/_type"] == ["image-file"], plot.stem
    media = run / "files" / "media"
    assert list((media / "table").rglob("*.table.json"))
    assert len(list((media / "images").rglob("*.png"))) == len(out["plots"])
