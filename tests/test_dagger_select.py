"""``dagger.select``: the run ships the iteration that drives best on the selection suites."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from fixtures_dagger import tiny_dagger_command

from mtlfd.dagger.select import Candidate, SelectConfig, compose_suites, pick, score


def test_pick_prefers_successes_then_route_completion_then_the_later_iteration() -> None:
    a, b = Candidate(2, 13, 18, 0.80), Candidate(5, 12, 18, 0.95)
    assert pick([a, b]) is a  # successes first, though b completes more of its routes
    c = Candidate(3, 13, 18, 0.85)
    assert pick([a, b, c]) is c  # equal successes: the higher route completion
    d = Candidate(4, 13, 18, 0.85)
    assert pick([a, c, d]) is d  # equal on both: the later iteration, which has seen more data
    with pytest.raises(ValueError, match="no iteration was scored"):
        pick([])


def test_score_pools_every_suite_of_an_iteration() -> None:
    tiny = {
        "episodes": [{"success": True, "route_completion": 1.0}, {"success": False, "route_completion": 0.5}]
    }
    town = {"episodes": [{"success": True, "route_completion": 1.0}]}
    assert score(3, [tiny, town]) == Candidate(3, 2, 3, 2.5 / 3)


ONE_SUITE = {"tiny": ["suite=tiny"]}


@pytest.mark.parametrize(
    ("cfg", "message"),
    [
        (
            {"first": 4, "suites": ONE_SUITE},
            "dagger.select.first=4 must name one of the run's iterations, 0 to 3",
        ),
        ({"first": 1, "suites": {}}, "dagger.select.suites must map a name to a list of mtlfd-evaluate"),
        (
            {"first": 1, "suites": {"tiny": "suite=tiny"}},
            "dagger.select.suites.tiny must be a list of override",
        ),
        ({"first": 1, "suites": ONE_SUITE, "last": 2}, "unknown dagger.select settings ['last']"),
    ],
)
def test_bad_select_settings_are_one_sentence(cfg: dict, message: str) -> None:
    with pytest.raises(ValueError) as err:
        SelectConfig.from_mapping(cfg, iterations=4)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_selection_suites_are_composed_as_mtlfd_evaluate_would() -> None:
    select = SelectConfig.from_mapping(
        {"suites": {"tiny": ["suite=tiny", "suite.seeds=[0,1]"], "town": ["suite=town", "suite.episodes=1"]}},
        iterations=2,
    )
    composed = compose_suites(select)
    assert composed["tiny"]["suite"]["seeds"] == [0, 1] and composed["tiny"]["suite"]["type"] == "tiny"
    assert (composed["tiny"]["sim"]["town"]["nx"], composed["town"]["sim"]["town"]["nx"]) == (
        3,
        5,
    )  # own towns
    assert composed["town"]["suite"]["episodes"] == 1


@pytest.mark.slow
def test_the_run_ships_the_best_scored_iteration(tmp_path: Path) -> None:
    run = tmp_path / "run"
    slice_ = "['suite=tiny', 'suite.cells=[[one_turn,empty]]', 'suite.seeds=[5]']"
    select = f"dagger.select={{first: 0, suites: {{tiny: {slice_}}}}}"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
    done = subprocess.run(
        tiny_dagger_command(run, select), env=env, capture_output=True, text=True, timeout=1800
    )
    assert done.returncode == 0, done.stderr[-3000:]

    record = json.loads((run / "selected.json").read_text())
    candidates = [Candidate(**c) for c in record["candidates"]]
    assert [c.iteration for c in candidates] == [0, 1]
    assert all(c.episodes == 2 for c in candidates)  # one cell x 2 towns x 1 seed, each iteration
    chosen = pick(candidates).iteration
    assert record["iteration"] == chosen
    picked = run / f"iter_{chosen}/train/checkpoints/last.ckpt"
    assert (run / "policy.ckpt").read_bytes() == picked.read_bytes()
    assert (run / f"iter_{chosen}/eval/closed_loop.json").is_file()  # the shipped one is scored on the suite
    assert f"mtlfd-dagger: policy (iteration {chosen}) succeeded" in done.stdout
    assert "on the selection suites" in done.stdout
    assert f"| **{chosen}** |" in (run / "iterations.md").read_text()

    again = subprocess.run(
        tiny_dagger_command(run, select), env=env, capture_output=True, text=True, timeout=600
    )
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads((run / "selected.json").read_text()) == record  # resumed: nothing scored twice
