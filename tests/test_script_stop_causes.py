"""experiments/expert_town/stop_causes.py: one suite episode of the expert, every frame counted by its
stop cause."""

from __future__ import annotations

import re
import subprocess
import sys

from mtlfd.paths import REPO_ROOT


def _run(*args: str) -> str:
    cmd = [sys.executable, "experiments/expert_town/stop_causes.py", "--suite", "tiny", "--seed", "0", *args]
    done = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_every_frame_of_the_episode_is_counted_once_by_its_stop_cause() -> None:
    out = _run("--task", "navigation_dynamic", "--traffic", "regular")
    assert re.search(r"^tiny/train/navigation_dynamic/regular/s0/e0: \w+, route \d+ m", out, re.M)
    frames = int(re.search(r"\((\d+) frames\)", out).group(1))
    counts = {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", out)}
    assert sum(counts.values()) == frames > 0 and counts.get("moving", 0) > 0
    share = float(re.search(r"NPC mean speed / limit: ([0-9.]+)", out).group(1))
    assert 0.0 < share < 1.5


def test_an_empty_town_reports_no_npcs_and_a_missing_town_is_one_sentence() -> None:
    assert "NPC mean speed / limit: no NPCs" in _run("--task", "straight", "--traffic", "empty")
    cmd = [sys.executable, "experiments/expert_town/stop_causes.py", "--suite", "tiny", "--town", "nowhere"]
    done = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "has no town 'nowhere'" in done.stderr
