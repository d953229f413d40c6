"""The ablation report on a multirun folder laid out as Hydra + Lightning's CSV logger write it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import imageio.v3 as iio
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
    assert "aux=full,fusion=attention | 3 | – | 0.0600 ± " in table  # no .hydra/config.yaml: no count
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


def _write_curves(job_dir: Path, overrides: dict[str, object], columns: dict[str, list[float]]) -> None:
    """A job folder whose metrics.csv logs ``columns`` (name -> values) at steps 10, 20, ..."""
    (job_dir / ".hydra").mkdir(parents=True)
    (job_dir / ".hydra" / "overrides.yaml").write_text("".join(f"- {k}={v}\n" for k, v in overrides.items()))
    csv_dir = job_dir / "csv" / "version_0"
    csv_dir.mkdir(parents=True)
    n = len(next(iter(columns.values())))
    with (csv_dir / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["step", *columns])
        writer.writeheader()
        for i in range(n):
            writer.writerow({"step": 10 * (i + 1), **{k: v[i] for k, v in columns.items()}})


def test_convergence_numbers_on_known_curves(tmp_path: Path) -> None:
    from mtlfd.eval.report import area_under_curve, convergence, steps_to_reach

    root = tmp_path / "grid"
    fast, slow = [1.0, 0.5, 0.2, 0.1, 0.1], [1.0, 0.8, 0.6, 0.4, 0.3]
    _write_curves(root / "0", {"fusion": "attention", "seed": 0}, {"val/control_mse": fast})
    _write_curves(root / "1", {"fusion": "concat", "seed": 0}, {"val/control_mse": slow})
    conv = convergence(load_jobs(root))
    assert conv["target"] == pytest.approx(0.11) and conv["range"] == (10.0, 50.0)
    by_job = {Path(k).name: v for k, v in conv["jobs"].items()}
    assert by_job["0"]["steps_to_target"] == 40.0  # first step at or below 1.1 x the grid's best
    assert by_job["1"]["steps_to_target"] == math.inf  # never gets there
    assert by_job["0"]["auc_control_mse"] == pytest.approx(13.5 / 40)  # trapezoids over 10..50
    assert by_job["1"]["auc_control_mse"] == pytest.approx(24.5 / 40)
    steps = np.array([0.0, 10.0])
    assert area_under_curve(steps, np.array([0.0, 1.0]), 0.0, 5.0) == pytest.approx(0.25)
    assert steps_to_reach(steps, np.array([2.0, 1.0]), 1.5) == 10.0
    out = write_report(root, tmp_path / "report")
    assert "never (0/1 reached)" in out["markdown"].read_text()
    assert json.loads(out["json"].read_text())["rows"][1]["steps_to_target"] == [None]  # strict JSON


def _paired_grid(root: Path) -> None:
    finals = {
        ("attention", "full"): [0.5, 0.6, 0.7],
        ("concat", "full"): [0.6, 0.8, 1.0],  # full - no-attention: -0.1, -0.2, -0.3
        ("attention", "none"): [0.6, 0.71, 0.82],  # full - no-aux: -0.1, -0.11, -0.12
        ("concat", "none"): [0.7, 0.8, 0.9],
    }
    job = 0
    for (fusion, aux), values in finals.items():
        for seed, value in enumerate(values):
            columns = {"val/control_mse": [value] * 3, "val/primitive_accuracy": [0.5, 0.6, 0.7]}
            _write_curves(root / str(job), {"fusion": fusion, "aux": aux, "seed": seed}, columns)
            job += 1


def test_paired_differences_call_the_ordering_or_undecided(tmp_path: Path) -> None:
    from mtlfd.eval.metrics import t_quantile_975
    from mtlfd.eval.report import paired_rows

    root = tmp_path / "grid"
    _paired_grid(root)
    rows = {(r["contrast"], r["metric"]): r for r in paired_rows(load_jobs(root))}
    no_attention = rows[("full − no-attention", "final_control_mse")]
    assert no_attention["mean"] == pytest.approx(-0.2)
    half = t_quantile_975(2) * 0.1 / math.sqrt(3)  # sd of (-0.1, -0.2, -0.3) is 0.1
    assert (no_attention["low"], no_attention["high"]) == pytest.approx((-0.2 - half, -0.2 + half))
    assert (no_attention["negative"], no_attention["positive"]) == (3, 0)
    assert no_attention["call"] == "undecided"  # the interval [-0.45, 0.05] holds 0
    no_aux = rows[("full − no-aux", "final_control_mse")]
    assert no_aux["mean"] == pytest.approx(-0.11) and no_aux["call"] == "a better"
    assert rows[("full − no-aux", "final_primitive_acc")]["call"] == "undecided"  # identical curves
    assert ("fusion: attention − concat at aux=none", "final_control_mse") in rows
    table = write_report(root, tmp_path / "report")["markdown"].read_text()
    assert "| full − no-aux | final_control_mse | 3 | -0.1100 [" in table and "| 3 / 0 | a better |" in table


def test_rates_get_intervals_inside_unit_interval(tmp_path: Path) -> None:
    from mtlfd.eval.metrics import wilson_interval
    from mtlfd.eval.report import chance_level

    root = tmp_path / "grid"
    chance = {"val/primitive_chance_exact": [0.4] * 3, "val/primitive_chance_label_accuracy": [0.8] * 3}
    for seed, (success, accuracy) in enumerate([(1.0, 0.9), (1.0, 1.0), (0.0, 1.0)]):
        columns = {
            "val/control_mse": [0.3, 0.2, 0.1],
            "val/primitive_accuracy": [0.5, 0.6, accuracy],
            "val/primitive_label_accuracy": [0.9, 0.95, 0.99],
            "val/primitive_f1": [0.2, 0.3, 0.4],
            **chance,
        }
        _write_curves(root / str(seed), {"fusion": "attention", "seed": seed}, columns)
        episode = {"success": success, "driving_score": success, "route_completion": 1.0}
        aggregate = {
            k: {"mean": success, "ci95": math.nan} for k in ("success", "route_completion", "driving_score")
        }
        aggregate["infractions_per_km"] = {"mean": 2.0, "ci95": math.nan}
        (root / str(seed) / "closed_loop.json").write_text(
            json.dumps({"aggregate": [aggregate], "episodes": [episode]})
        )
    jobs = load_jobs(root)
    assert chance_level(jobs, "chance_exact") == pytest.approx(0.4)
    out = write_report(root, tmp_path / "report")
    table = out["markdown"].read_text()
    low, high = wilson_interval(2, 3)
    assert f"0.667 [{low:.3f}, {high:.3f}]" in table  # success over the 3 pooled episodes, not 0.667 ± 1.434
    assert "1.434" not in table
    assert "| 0.967 [0.823, 1.000] |" in table  # t over seeds would reach 1.110: clipped to [0, 1]
    figure = iio.imread(next(p for p in out["plots"] if p.name == "primitive_acc.png"))
    assert (
        figure.shape[1] == 2304
    )  # 3 x 6.4 in x 120 dpi: three panels: exact match, per-label accuracy, macro-F1


def test_interventions_table_is_paired_by_seed(tmp_path: Path) -> None:
    from mtlfd.eval.report import intervention_rows

    root = tmp_path / "grid"
    for seed in range(3):
        _write_curves(root / str(seed), {"fusion": "attention", "seed": seed}, {"val/control_mse": [0.1]})
        mse = {"none": 0.10 + 0.01 * seed, "gt": 0.08 + 0.01 * seed, "shuffle": 0.12 + 0.02 * seed}
        (root / str(seed) / "interventions.json").write_text(json.dumps(mse))
    rows = {r["mode"]: r for r in intervention_rows(load_jobs(root))}
    assert rows["gt"]["mean"] == pytest.approx(-0.02) and rows["gt"]["negative"] == 3
    assert rows["shuffle"]["mean"] == pytest.approx(0.03) and rows["shuffle"]["positive"] == 3
    assert rows["gt"]["none_control_mse"] == pytest.approx(0.11)
    table = write_report(root, tmp_path / "report")["markdown"].read_text()
    assert "## Interventions" in table and "| default | gt | 3 | 0.1100 | -0.02000" in table


def _closed_loop(success: float, version: int | None = None) -> str:
    """A ``closed_loop.json`` whose overall row has ``success`` (the other scores alike), scored on
    benchmark ``version`` (None: written before results carried one)."""
    scores = {key: {"mean": success} for key in ("success", "route_completion", "driving_score")}
    results = {"aggregate": [{**scores, "infractions_per_km": {"mean": 0.0}}], "episodes": []}
    return json.dumps(results if version is None else {"benchmark_version": version, **results})


def test_closed_loop_interventions_are_paired_by_seed(tmp_path: Path) -> None:
    from mtlfd.eval.report import intervention_rows

    root = tmp_path / "grid"
    for seed in range(3):
        job = root / str(seed)
        _write_curves(job, {"fusion": "attention", "seed": seed}, {"val/control_mse": [0.1]})
        (job / "closed_loop.json").write_text(_closed_loop(0.5 + 0.1 * seed))
        (job / "closed_loop_gt.json").write_text(_closed_loop(0.7 + 0.1 * seed))  # +0.2 on every seed
        if seed < 2:
            (job / "closed_loop_shuffle.json").write_text(_closed_loop(0.2))  # two seeds only
    rows = {r["mode"]: r for r in intervention_rows(load_jobs(root))}
    assert "mean" not in rows["gt"]  # no offline numbers: closed loop only
    assert rows["gt"]["closed"]["mean"] == pytest.approx(0.2) and rows["gt"]["closed"]["positive"] == 3
    assert rows["gt"]["closed"]["none_success"] == pytest.approx(0.6)
    assert rows["shuffle"]["closed"]["n"] == 2 and rows["shuffle"]["closed"]["mean"] == pytest.approx(-0.35)
    table = write_report(root, tmp_path / "report")["markdown"].read_text()
    assert "| default | gt | 3 | – | – | – | 0.600 | +0.200 [+0.200, +0.200] | 0 / 3 |" in table


def test_closed_loop_results_of_different_benchmark_versions_are_refused(tmp_path: Path) -> None:
    root = tmp_path / "grid"
    for seed in range(2):
        job = root / str(seed)
        _write_curves(job, {"fusion": "attention", "seed": seed}, {"val/control_mse": [0.1]})
        (job / "closed_loop.json").write_text(_closed_loop(0.5, version=2))
    out = write_report(root, tmp_path / "report")
    assert "Closed-loop scores: benchmark v2" in out["markdown"].read_text()
    assert json.loads(out["json"].read_text())["benchmark_version"] == 2
    (root / "1" / "closed_loop_gt.json").write_text(_closed_loop(0.7))  # no version field: v1
    with pytest.raises(ReportError) as error:
        write_report(root, tmp_path / "report2")
    old = root / "1" / "closed_loop_gt.json"
    assert str(error.value).startswith(
        f"cannot compare closed-loop results of different benchmark versions (v1: {old}; v2: "
    )
    assert not (tmp_path / "report2").exists()  # refused before writing anything
