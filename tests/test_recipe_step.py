"""benchmarks/recipe_step.py: the recipe's fit at HEAD beside the working tree, end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures_data import real_dataset_path

from mtlfd.paths import REPO_ROOT


@pytest.fixture(scope="session")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return real_dataset_path(tmp_path_factory)


@pytest.mark.slow  # two short Lightning fits of the recipe in subprocesses and a git worktree (~40 s)
@pytest.mark.parametrize("current", [[], ["--current", "trainer.precision=bf16-mixed"]], ids=["same", "bf16"])
def test_recipe_step_head_against_head_times_both_and_matches_losses(
    real_dataset: Path, tmp_path: Path, current: list[str]
) -> None:
    """HEAD against the working tree; with ``--current`` overrides only the current variant changes."""
    done = subprocess.run(
        [sys.executable, "benchmarks/recipe_step.py", "--data", str(real_dataset), "--out", str(tmp_path),
         "--baseline", "HEAD", "--steps", "4", "--warmup", "2", "--rounds", "1", "--losses", "3",
         *current, "model.feature_dim=32"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "recipe_step.json").read_text())
    assert set(result["variants"]) == {"baseline", "current"}
    for variant in result["variants"].values():
        assert variant["ms_per_step"] >= variant["train_ms_per_step"] > 0
        assert variant["samples_per_s"] > 0 and variant["val_ms_per_batch"] > 0
        assert len(variant["losses"]) == 3
    # each variant ran its own tree's code: the baseline from the temporary worktree
    assert result["variants"]["current"]["mtlfd"] == str(REPO_ROOT / "src" / "mtlfd")
    assert result["variants"]["baseline"]["mtlfd"] != result["variants"]["current"]["mtlfd"]
    assert result["speedup"] > 0 and result["meta"]["steps"] == 4
    # HEAD's code against the working tree's: only uncommitted edits, or bf16, move the losses
    if current:
        assert result["losses_max_abs_diff"] > 1e-6 and result["meta"]["current"].endswith(current[1])
    else:
        assert result["losses_max_abs_diff"] < 1e-5
    assert "| baseline `" in (tmp_path / "recipe_step.md").read_text()
    worktrees = subprocess.run(
        ["git", "-C", str(REPO_ROOT), "worktree", "list"], capture_output=True, text=True
    )
    assert "recipe_step_" not in worktrees.stdout  # the temporary worktree is removed


def test_recipe_step_refuses_a_folder_that_is_no_dataset(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "benchmarks/recipe_step.py", "--data", str(tmp_path), "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and "is not a dataset folder; make one with mtlfd-generate" in done.stderr
    assert not (tmp_path / "recipe_step.json").exists()


def test_recipe_step_refuses_a_baseline_dataset_that_is_no_dataset(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "card.json").write_text("{}")
    done = subprocess.run(
        [sys.executable, "benchmarks/recipe_step.py", "--data", str(data), "--baseline-data",
         str(tmp_path / "old"), "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120,
    )  # fmt: skip
    assert (
        done.returncode == 2 and f"--baseline-data {tmp_path / 'old'} is not a dataset folder" in done.stderr
    )
    assert not (tmp_path / "recipe_step.json").exists()
