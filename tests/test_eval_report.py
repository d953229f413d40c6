"""The ablation report on a multirun folder laid out as Hydra + Lightning's CSV logger write it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from mtlfd.eval.report import ReportError, find_column, load_jobs, split_variant, sweep_keys, write_report

VARIANTS = {("attention", "full"): 0.5, ("concat", "none"): 1.0}  # variant -> MSE scale


def _write_job(job_dir: Path, fusion: str, aux: str, seed: int, scale: float) -> None:
    (job_dir / ".hydra").mkdir(parents=True)
    overrides = f"- fusion={fusion}\n- aux={aux}\n- seed={seed}\n- data.path=/data/demos\n"
    (job_dir / ".hydra" / "overrides.yaml").write_text(overrides)
    csv_dir = job_dir / "csv" / "version_0"
    csv_dir.mkdir(parents=True)
    columns = ["epoch", "step", "train/loss", "val/control_mse", "val/control_mse_steer", "val/primitive_acc"]
    with (csv_dir / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        for i, step in enumerate(range(9, 100, 10)):
            # Lightning writes train and val metrics on separate rows, leaving the others empty
            writer.writerow({"epoch": i, "step": step, "train/loss": 1.0})
            mse = scale * (1.0 / (i + 1)) + 0.01 * seed
            writer.writerow(
                {
                    "epoch": i,
                    "step": step,
                    "val/control_mse": mse,
                    "val/control_mse_steer": 9.0,
                    "val/primitive_acc": 0.1 * i,
                }
            )


@pytest.fixture
def multirun(tmp_path: Path) -> Path:
    root = tmp_path / "multirun" / "2026-12-14" / "03-00-00"
    job = 0
    for (fusion, aux), scale in VARIANTS.items():
        for seed in range(3):
            _write_job(root / str(job), fusion, aux, seed, scale)
            job += 1
    return root


def test_variants_group_seeds(multirun: Path) -> None:
    jobs = load_jobs(multirun)
    assert len(jobs) == 6
    assert {j.variant for j in jobs} == {"aux=full,fusion=attention", "aux=none,fusion=concat"}
    steps, values = jobs[0].curves["control_mse"]
    assert steps.tolist() == list(range(9, 100, 10))  # train-only rows dropped, per-control column ignored
    assert values[0] == pytest.approx(0.5)


def test_report_writes_plots_and_table(multirun: Path, tmp_path: Path) -> None:
    closed = {
        "aggregate": [
            {
                k: {"mean": 0.9, "ci95": 0.0}
                for k in ("success", "route_completion", "driving_score", "infractions_per_km")
            }
        ]
    }
    (multirun / "0" / "closed_loop.json").write_text(json.dumps(closed))
    out = write_report(multirun, tmp_path / "report")
    assert {p.name for p in out["plots"]} == {"control_mse.png", "primitive_acc.png"}
    assert all(p.stat().st_size > 10_000 for p in out["plots"])  # a real figure, not an empty canvas
    table = out["markdown"].read_text()
    attention = next(r for r in out["rows"] if r["variant"] == "aux=full,fusion=attention")
    assert np.mean(attention["final_control_mse"]) == pytest.approx(0.05 + 0.01)
    assert "aux=full,fusion=attention | 3 | 0.0600 ± " in table
    assert "closed-loop driving_score" in table and "0.900" in table


def test_empty_or_missing_folder_is_one_sentence(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="does not exist"):
        load_jobs(tmp_path / "nope")
    (tmp_path / "empty" / "0" / ".hydra").mkdir(parents=True)
    with pytest.raises(ReportError, match="no training job"):
        write_report(tmp_path / "empty", tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing written before the error


def test_swept_keys_from_multirun_yaml_name_the_variants(multirun: Path) -> None:
    (multirun / "multirun.yaml").write_text(
        "hydra:\n  sweeper:\n    params:\n      fusion: attention,concat\n      seed: 0,1,2\n"
        "  overrides:\n    task: ['aux=full,none', data.path=/data/demos]\n"
    )
    assert sweep_keys(multirun) == {"fusion", "aux", "seed"}
    assert {j.variant for j in load_jobs(multirun)} == {
        "aux=full,fusion=attention",
        "aux=none,fusion=concat",
    }


def test_a_single_job_is_labelled_by_its_research_choices(tmp_path: Path) -> None:
    root = tmp_path / "one"
    _write_job(root / "0", "attention", "full", 0, 1.0)
    assert [j.variant for j in load_jobs(root)] == ["aux=full,fusion=attention"]  # not data.path


def test_helpers() -> None:
    keep = lambda item: item.startswith("fusion")  # noqa: E731
    assert split_variant(["fusion=concat", "seed=2", "data=tiny"], keep) == ("fusion=concat", "2")
    assert split_variant([], keep) == ("default", "0")
    cols = ["val_control_mse_brake", "val_control_mse", "val_primitive_exact_match"]
    assert find_column(cols, [r"^val.*control.*mse(?!.*(brake))"]) == "val_control_mse"
