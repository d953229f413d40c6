"""``trainer=ddp``: Lightning DDP as 2 CPU processes over gloo trains and writes one set of outputs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures_training import SMALL_RUN, write_runner

from mtlfd.paths import REPO_ROOT


@pytest.mark.slow
def test_ddp_two_cpu_processes(tmp_path: Path) -> None:
    script = write_runner(tmp_path / "runner.py", [*SMALL_RUN, "trainer=ddp", "trainer.max_steps=20"])
    run = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "run")],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Initializing distributed: GLOBAL_RANK: 1, MEMBER: 2/2" in run.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["global_step"] == 20 and summary["last_checkpoint"]
    with (tmp_path / "run" / "metrics.csv").open() as file:
        rows = list(csv.DictReader(file))
    val_steps = [int(r["step"]) for r in rows if r.get("val/control_mse")]
    assert val_steps == sorted(set(val_steps)) and len(val_steps) == 2  # rank 0 logs once per validation
