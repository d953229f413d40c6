"""A SIGKILLed ``mtlfd-dagger`` run, rerun on its folder, continues at the same iteration: no duplicate or
lost episode, finished rollouts kept as they were, iteration 0 not trained again."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from fixtures_dagger import tiny_dagger_command

from mtlfd.dagger import collect
from mtlfd.data import store

pytestmark = pytest.mark.slow


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 900.0) -> None:
    start = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"mtlfd-dagger ended (rc {proc.returncode}) before {path} appeared")
        if time.monotonic() - start > timeout_s:
            raise AssertionError(f"{path} did not appear within {timeout_s} s")
        time.sleep(0.2)


def test_killed_run_resumes_at_the_same_iteration(tmp_path: Path) -> None:
    run = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
    proc = subprocess.Popen(
        tiny_dagger_command(run), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    first = run / "data" / store.EPISODES / "ep_010000"
    _wait_for(first, proc)  # iteration 1 is recording its rollouts
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = {i: p.stat().st_mtime_ns for i, p in collect.iteration_episodes(run / "data", 1).items()}
    assert 1 <= len(kept) < 3, "the kill should land while iteration 1 records"
    trained_at = (run / "iter_0/train/summary.json").stat().st_mtime_ns

    done = subprocess.run(tiny_dagger_command(run), env=env, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "mtlfd-dagger: policy (iteration 1) succeeded" in done.stdout

    episodes = collect.iteration_episodes(run / "data", 1)
    assert sorted(episodes) == [10000, 10001, 10002]  # none lost, none twice
    assert {i: episodes[i].stat().st_mtime_ns for i in kept} == kept  # finished rollouts kept as they were
    assert not list((run / "data" / store.PARTIAL).iterdir())
    demos = store.DemoStore(run / "data")
    attrs = [demos.attrs(i) for i in episodes]
    assert {a["source"] for a in attrs} == {"dagger"} and {a["iteration"] for a in attrs} == {1}
    assert {a["beta"] for a in attrs} == {0.5} and len({a["checkpoint_sha256"] for a in attrs}) == 1
    assert (run / "iter_0/train/summary.json").stat().st_mtime_ns == trained_at  # not trained again
    assert store.read_card(run / "data")["sources"]["dagger/1"]["episodes"] == 3  # the card covers them
    rows = list(csv.DictReader((run / "iterations.csv").open()))
    assert [r["iteration"] for r in rows] == ["0", "1"] and rows[1]["episodes_added"] == "3"
    assert (run / "iterations.png").is_file()
    shipped = run / "iter_1/train/checkpoints/last.ckpt"  # no dagger.select: the last iteration ships
    assert (run / "policy.ckpt").read_bytes() == shipped.read_bytes()
    assert json.loads((run / "selected.json").read_text())["iteration"] == 1
