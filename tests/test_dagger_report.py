"""The DAgger iteration table carries the benchmark version and never mixes two."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from mtlfd.dagger.report import write_table


def _row(iteration: int, version: int | None) -> dict[str, object]:
    row: dict[str, object] = {
        "iteration": iteration, "beta": 0.0, "episodes_added": 4, "frames_added": 300, "frames_total": 900,
        "policy_fraction": 0.5, "takeovers": 1, "steps": 50, "val_control_mse": 0.02, "success": 0.5,
        "successes": 3, "episodes": 6, "route_completion": 0.7, "driving_score": 0.6,
    }  # fmt: skip
    return row if version is None else {**row, "benchmark_version": version}


def test_the_table_states_its_benchmark_version(tmp_path: Path) -> None:
    expert = {"benchmark_version": 2, "episodes": [{"success": True}] * 6}
    paths = write_table([_row(0, 2), _row(1, 2)], tmp_path, expert)
    assert "Closed-loop scores: benchmark v2." in paths["markdown"].read_text()
    rows = list(csv.DictReader(paths["csv"].open()))
    assert [r["benchmark_version"] for r in rows] == ["2", "2"]


def test_a_run_scored_on_two_versions_is_refused_before_writing(tmp_path: Path) -> None:
    expert = {"episodes": [{"success": True}] * 6}  # no version field: scored on v1
    with pytest.raises(ValueError) as error:
        write_table([_row(0, 2), _row(1, 2)], tmp_path, expert)
    assert str(error.value) == (
        "cannot compare closed-loop results of different benchmark versions (v1: the expert; v2: "
        "iteration 0, iteration 1); re-score them on one version (this code scores v2) with mtlfd-evaluate"
    )
    assert not list(tmp_path.iterdir())
    # an iteration not scored yet (no episodes) has no version to compare
    unscored = {**_row(2, None), "episodes": 0, "successes": 0}
    write_table([_row(0, 1), unscored], tmp_path, expert)
    assert "benchmark v1" in (tmp_path / "iterations.md").read_text()
