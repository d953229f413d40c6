"""benchmarks/quickstart_wall.py: the quickstart at two commits, each in its own clean worktree."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mtlfd.paths import REPO_ROOT


def _benchmark(tmp_path: Path, *argv: str, timeout: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "benchmarks/quickstart_wall.py", "--out", str(tmp_path), *argv],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=timeout,
    )  # fmt: skip


def test_an_unknown_revision_is_refused_in_one_sentence_before_any_run(tmp_path: Path) -> None:
    done = _benchmark(tmp_path, "--baseline", "no-such-commit", timeout=60)
    assert done.returncode == 2 and "'no-such-commit' is not a commit of" in done.stderr
    assert not list(tmp_path.iterdir())


@pytest.mark.slow  # two short quickstarts (2 episodes, 30 training steps), each scored on the tiny suite
def test_head_against_head_runs_both_quickstarts_and_reads_their_headlines(tmp_path: Path) -> None:
    short = ["--episodes", "2", "--steps", "20,10", "--beta", "1.0,0.0", "--rollouts", "1"]
    done = _benchmark(tmp_path, "--baseline", "HEAD", "--", *short, timeout=1500)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "quickstart_wall.json").read_text())
    for runs in result["variants"].values():
        (run,) = runs
        assert run["wall_s"] >= sum(run["steps_s"].values()) > 0
        assert set(run["steps_s"]) == {"generate", "dagger", "video"}
        assert run["episodes"] == run["expert_episodes"] == 18 and 0 <= run["successes"] <= 18
    assert result["meta"]["baseline"] == result["meta"]["current"] and result["speedup"] > 0
    assert "| baseline `" in (tmp_path / "quickstart_wall.md").read_text()
    worktrees = subprocess.run(
        ["git", "-C", str(REPO_ROOT), "worktree", "list"], capture_output=True, text=True
    )
    assert "quickstart_wall_" not in worktrees.stdout  # the temporary worktrees are removed
