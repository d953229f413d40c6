"""experiment=figure3_cpu / figure3 (issue 9): they compose, validate, sweep the right grid, and run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from fixtures_data import real_dataset_path
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mtlfd.eval.intervention import run_interventions
from mtlfd.eval.report import write_report
from mtlfd.paths import REPO_ROOT, config_dir
from mtlfd.training.train import load_components, validate_config

load_components()
GRID = {"fusion": "attention,concat,spatial_attention", "aux": "full,none", "seed": "0,1,2"}


@pytest.mark.parametrize(("experiment", "encoder"), [("figure3_cpu", "small_cnn"), ("figure3", "resnet50")])
def test_figure3_experiments_compose_and_validate(experiment: str, encoder: str) -> None:
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[f"experiment={experiment}", "paths.output_dir=/tmp/mtlfd-compose"],
            return_hydra_config=True,
        )
    assert dict(cfg.hydra.sweeper.params) == GRID
    plain = validate_config(OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]), with_data=False)
    assert plain["model"]["encoder"]["type"] == encoder
    for fusion in GRID["fusion"].split(","):  # every variant of the grid validates (spatial needs a map)
        for aux in GRID["aux"].split(","):
            with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
                job = compose(
                    "train",
                    overrides=[
                        f"experiment={experiment}",
                        f"fusion={fusion}",
                        f"aux={aux}",
                        "paths.output_dir=/tmp/x",
                    ],
                )
            validate_config(job, with_data=False)


@pytest.mark.slow
def test_figure3_cpu_grid_runs_20_steps_and_reports(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """The grid at 20 steps on one seed (6 jobs) on a small real dataset, the interventions on every
    job, then ``mtlfd-report`` on it."""
    dataset = real_dataset_path(tmp_path_factory)
    sweep = tmp_path / "grid"
    args = [
        "-m", "experiment=figure3_cpu", "hydra.sweeper.params.seed=0", f"hydra.sweep.dir={sweep}",
        f"data.path={dataset}", "data.generate=null", "data.val_fraction=0.2", "trainer.max_steps=20",
        "trainer.val_check_interval=10", "trainer.log_every_n_steps=5", "model.feature_dim=64",
    ]  # fmt: skip
    run = subprocess.run(
        [sys.executable, str(REPO_ROOT / "train.py"), *args], capture_output=True, text=True, timeout=1500
    )
    assert run.returncode == 0, run.stderr[-3000:]
    scored = run_interventions(sweep, max_batches=2)
    assert len(scored) == 6 and all(set(m) == {"none", "gt", "shuffle", "zero"} for m in scored.values())
    out = write_report(sweep, tmp_path / "report")
    assert len(out["rows"]) == 6
    params = {r["variant"]: r["parameters"] for r in out["rows"]}  # rebuilt from each job's config
    assert all(isinstance(n, int) and n > 0 for n in params.values())
    assert len({params[f"aux=full,fusion={f}"] for f in GRID["fusion"].split(",")}) == 3
    contrasts = {r["contrast"] for r in out["paired"]}
    assert {"full − no-attention", "full − no-aux"} <= contrasts
    assert "## Interventions" in out["markdown"].read_text()
