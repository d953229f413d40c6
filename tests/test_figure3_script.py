"""scripts/figure3.py: trains, scores closed loop (plain and intervened), reports; a rerun resumes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
TINY = ["data.generate.frames=300", "trainer.max_steps=3", "trainer.val_check_interval=3",
        "++sim.sensors.rgb={type:front_camera,width:64,height:36,fov_deg:100.0}"]  # fmt: skip


def _run(out: Path) -> subprocess.CompletedProcess:
    args = [sys.executable, "scripts/figure3.py", "--out", str(out),
            "--variants", "attention-full,attention-none", "--seeds", "0", "--eval-seeds", "20",
            "--intervene", "attention-full", *TINY]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(args, cwd=REPO_ROOT, capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_grid_is_trained_scored_reported_and_resumed(tmp_path: Path) -> None:
    out = tmp_path / "figure3"
    first = _run(out)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    job = out / "attention-full" / "seed0"
    for name in ("summary.json", "closed_loop.json", "closed_loop_gt.json", "closed_loop_shuffle.json",
                 "closed_loop_zero.json", "interventions.json"):  # fmt: skip
        assert (job / name).is_file(), name
    assert len(json.loads((job / "closed_loop.json").read_text())["episodes"]) == 6  # one tiny-suite seed
    assert not (out / "attention-none" / "seed0" / "closed_loop_gt.json").exists()  # not --intervene
    report = (out / "report" / "report.md").read_text()
    assert "| aux=full | gt | 1 |" in report and "closed-loop success (none)" in report
    again = _run(out)  # everything is on disk: no job is trained or scored again
    assert again.returncode == 0
    assert "train.py" not in again.stdout and "intervention=gt" not in again.stdout
