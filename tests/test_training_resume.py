"""SIGKILL mid-run, rerun with ``ckpt_path=last``: the step counter and metrics.csv continue exactly."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from fixtures_training import SMALL_RUN, write_runner

from mtlfd.paths import REPO_ROOT

MAX_STEPS = 80


def _rows(run: Path) -> list[dict[str, str]]:
    path = run / "metrics.csv"
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _signature(rows: list[dict[str, str]]) -> Counter:
    """Each row as (step, the metrics it holds): equal multisets = nothing duplicated, nothing lost."""
    return Counter(
        (int(r["step"]), tuple(sorted(k for k, v in r.items() if v and k != "step"))) for r in rows
    )


def _start(script: Path, run: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(script), str(run)],
        cwd=REPO_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow  # three training processes: ~30 s on a quiet 2-core machine
def test_sigkill_then_resume_continues_exactly(tmp_path: Path) -> None:
    script = write_runner(
        tmp_path / "runner.py", [*SMALL_RUN, f"trainer.max_steps={MAX_STEPS}", "ckpt_path=last"]
    )
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    ref = _start(script, reference)

    victim = _start(script, killed)
    deadline = time.time() + 120
    while time.time() < deadline:  # kill once a checkpoint exists and training has moved past it
        steps = [int(r["step"]) for r in _rows(killed)]
        if steps and max(steps) >= 35:
            break
        time.sleep(0.02)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert victim.returncode == -signal.SIGKILL
    before = _rows(killed)
    assert 35 <= max(int(r["step"]) for r in before) < MAX_STEPS - 1, "the kill must land mid-run"

    resumed = _start(script, killed)
    assert resumed.wait(timeout=180) == 0, resumed.stderr.read()
    assert ref.wait(timeout=180) == 0, ref.stderr.read()

    summary = json.loads((killed / "summary.json").read_text())
    assert (
        summary["global_step"]
        == MAX_STEPS
        == json.loads((reference / "summary.json").read_text())["global_step"]
    )
    after = _rows(killed)
    assert _signature(after) == _signature(_rows(reference))
    # what was saved before the last checkpoint is kept verbatim (only rows after it are redone)
    kept = [r for r in after if int(r["step"]) < 30]
    assert kept == [r for r in before if int(r["step"]) < 30]
    assert sum(1 for r in after if r.get("val/control_mse")) == MAX_STEPS // 10
