"""benchmarks/profile_step.py: phase times from nested profiler ranges, and the recipe's table end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fixtures_data import real_dataset_path
from fixtures_scripts import load_script
from torch.profiler import ProfilerActivity, profile, record_function

from mtlfd.paths import REPO_ROOT

profile_step = load_script("benchmarks/profile_step.py")


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def test_phase_times_subtract_nested_phases_and_keep_validation_whole() -> None:
    p = profile_step.PREFIX
    # phases of 40-60 ms, 20 ms apart from what a wrong subtraction would give, so that a loaded
    # machine's delays at the phase edges (up to ~6 ms seen) do not decide the test
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        with record_function(p + "optimizer"):
            _busy(0.04)
            with record_function(p + "forward"):
                _busy(0.06)
        with record_function(p + "validation"):
            with record_function(p + "forward"):  # part of the validation loop's own time
                _busy(0.02)
            with record_function(p + "callback ModelCheckpoint"):  # a checkpoint written at validation
                _busy(0.02)
    times = profile_step.phase_times(prof.events())
    assert set(times) == {"optimizer", "forward", "validation", "callback ModelCheckpoint (at validation)"}
    assert times["forward"]["calls"] == 1 and times["forward"]["ms"] == pytest.approx(60, abs=9)
    assert times["optimizer"]["ms"] == pytest.approx(40, abs=9)
    assert times["validation"]["ms"] == pytest.approx(20, abs=9)
    assert times["callback ModelCheckpoint (at validation)"]["ms"] == pytest.approx(20, abs=9)


@pytest.fixture(scope="session")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return real_dataset_path(tmp_path_factory)


@pytest.mark.slow  # a short Lightning fit of the recipe with the profiler on (~30 s on a shared CPU)
def test_profile_step_writes_the_phase_table(real_dataset: Path, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "benchmarks/profile_step.py", "--data", str(real_dataset), "--out", str(tmp_path),
         "--steps", "4", "--warmup", "2", "--top", "3", "model.feature_dim=32"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "profile_step.json").read_text())
    phases = {row["phase"]: row for row in result["phases"]}
    for name in (
        "window decode",
        "augmentation",
        "forward",
        "backward",
        "optimizer",
        "validation (amortised)",
    ):
        assert phases[name]["ms_per_step"] > 0, name
    assert sum(row["share"] for row in result["phases"]) == pytest.approx(1.0)
    assert len(result["top_ops"]) == 3 and result["meta"]["encoder"] == "small_cnn"
    assert "| forward |" in (tmp_path / "profile_step.md").read_text()


def test_profile_step_refuses_a_folder_that_is_no_dataset(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "benchmarks/profile_step.py", "--data", str(tmp_path), "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and "is not a dataset folder; make one with mtlfd-generate" in done.stderr
    assert not (tmp_path / "profile_step.json").exists()
