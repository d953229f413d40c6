"""``python train.py`` end to end on a small dataset from the real simulator: metrics, checkpoints, grid."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from fixtures_data import real_dataset_path

from mtlfd import names
from mtlfd.paths import REPO_ROOT
from mtlfd.training.module import MTLfDModule

#: The paper's Figure 3 curves (+ the per-control / per-label / per-affordance breakdowns).
FIGURE3 = (
    ["val/control_mse", "val/primitive_accuracy", "val/affordance_mae"]
    + [f"val/control_mse_{c}" for c in names.CONTROLS]
    + [f"val/primitive_accuracy_{p}" for p in names.PRIMITIVES]
    + [f"val/affordance_mae_{a}" for a in names.AFFORDANCES]
)


@pytest.fixture(scope="session")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return real_dataset_path(tmp_path_factory)


def _small(dataset: Path, steps: int) -> list[str]:
    return [
        "encoder=small_cnn", "encoder.channels=[8,16,16,32,32]", "model.feature_dim=64",
        f"data.path={dataset}", "data.generate=null", "data.batch_size=4", "data.val_fraction=0.2",
        f"trainer.max_steps={steps}", "trainer.val_check_interval=3", "trainer.log_every_n_steps=1",
        "trainer.enable_progress_bar=false", "trainer.accelerator=cpu",
    ]  # fmt: skip


def _train_py(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO_ROOT / "train.py"), *args], capture_output=True, text=True, timeout=timeout
    )


def _val_rows(metrics_csv: Path) -> list[dict[str, str]]:
    with metrics_csv.open(newline="") as file:
        return [r for r in csv.DictReader(file) if r.get("val/control_mse")]


def test_train_py_end_to_end(real_dataset: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run = _train_py(*_small(real_dataset, 6), "fusion=attention", "aux=full", f"hydra.run.dir={run_dir}")
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["global_step"] == 6
    rows = _val_rows(run_dir / "metrics.csv")
    assert len(rows) == 2
    assert all(rows[-1][key] != "" for key in FIGURE3 if "affordance_mae_" not in key)
    ckpt = torch.load(summary["best_checkpoint"], weights_only=True)
    assert ckpt["hyper_parameters"]["data_spec"]["history"] == 6
    spec = ckpt["hyper_parameters"]["data_spec"]
    module = MTLfDModule.load_from_checkpoint(summary["last_checkpoint"], map_location="cpu").eval()
    frames = torch.rand(1, 6, 3, spec["height"], spec["width"])
    out = module(frames, torch.tensor([5.0]), torch.tensor([0]))
    assert out["controls"].shape == (1, 3) and set(out["attention"]) == {
        "speed",
        "command",
        "affordances",
        "primitives",
    }


@pytest.mark.slow
def test_ablation_grid_twelve_jobs(real_dataset: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "grid"
    run = _train_py(
        "-m", *_small(real_dataset, 6), "fusion=attention,concat", "aux=full,none", "seed=0,1,2",
        f"hydra.sweep.dir={sweep}", timeout=1200,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert len(jobs) == 12
    variants = set()
    for job in jobs:
        overrides = (job / ".hydra" / "overrides.yaml").read_text()
        variants.add(
            tuple(
                line
                for line in overrides.splitlines()
                if line.split("=")[0].lstrip("- ") in ("fusion", "aux", "seed")
            )
        )
        rows = _val_rows(job / "metrics.csv")
        assert rows and all(rows[-1][k] != "" for k in ("val/control_mse", "val/primitive_accuracy"))
    assert len(variants) == 12
