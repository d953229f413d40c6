"""Suites: every conf/suite option is a registry entry and expands into seeded, stable episodes."""

from __future__ import annotations

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from mtlfd.eval.suites import TASKS, build_suite, deep_merge, env_seed_for, timeout_s
from mtlfd.paths import config_dir
from mtlfd.registries import SUITES
from mtlfd.registry import RegistryError

SIM = {"town": {"seed": 0, "grid": [2, 2]}, "traffic": {"vehicles": 10, "pedestrians": 5}}
TOWNS = {"train": {}, "heldout": {"town": {"seed": 1001}}}
TRAFFIC = {
    "empty": {"traffic": {"vehicles": 0, "pedestrians": 0}},
    "regular": {},
    "dense": {"traffic": {"vehicles": 30}},
}


def _suite(**kwargs: object):
    return build_suite("t", SIM, TOWNS, TRAFFIC, **kwargs)


def test_expansion_covers_towns_cells_seeds() -> None:
    suite = _suite(seeds=(0, 1, 2), episodes=2)
    assert len(suite) == 2 * 5 * 3 * 2
    assert len({e.id for e in suite.episodes}) == len(suite)
    heldout_dense = next(e for e in suite.episodes if e.town == "heldout" and e.traffic == "dense")
    assert heldout_dense.sim == {
        "town": {"seed": 1001, "grid": [2, 2]},
        "traffic": {"vehicles": 30, "pedestrians": 5},
    }
    assert heldout_dense.task.name == "navigation_dynamic"


def test_env_seeds_are_stable_and_distinct() -> None:
    a, b = _suite(), _suite()
    assert [e.env_seed for e in a.episodes] == [e.env_seed for e in b.episodes]
    # pinned: a change here changes every published score, so it must be deliberate
    assert env_seed_for("tiny/train/straight/empty/e0", 0) == 1583902591
    per_town = {
        (e.task.name, e.traffic, e.seed, e.index): e.env_seed for e in a.episodes if e.town == "train"
    }
    assert len(set(per_town.values())) == len(per_town)


def test_tasks_pick_route_shapes_and_short_tiers_have_one_leg() -> None:
    suite = _suite(cells=[("one_turn", "empty"), ("navigation", "empty")])
    assert {e.sim.get("n_goals") for e in suite.episodes if e.task.name == "one_turn"} == {1}
    assert {e.sim.get("n_goals") for e in suite.episodes if e.task.name == "navigation"} == {None}
    assert TASKS["straight"].accepts(0) and not TASKS["straight"].accepts(1)
    assert TASKS["one_turn"].accepts(1) and not TASKS["one_turn"].accepts(2)
    assert timeout_s(1000.0) == pytest.approx(10.0 + 360.0)  # 1 km at 10 km/h


def test_bad_definitions_fail_before_any_episode() -> None:
    with pytest.raises(ValueError, match="unknown task 'parking'"):
        _suite(cells=[("parking", "empty")])
    with pytest.raises(ValueError, match="unknown traffic tier 'rush'"):
        _suite(cells=[("straight", "rush")])
    with pytest.raises(ValueError, match="at least one town"):
        build_suite("t", SIM, {}, TRAFFIC)
    with pytest.raises(RegistryError, match="unknown benchmark suite 'nope'; valid names"):
        SUITES.get("nope")


def test_deep_merge_does_not_touch_inputs() -> None:
    base = {"a": {"b": 1, "c": [1]}}
    merged = deep_merge(base, {"a": {"b": 2}})
    merged["a"]["c"].append(2)
    assert base == {"a": {"b": 1, "c": [1]}} and merged["a"]["b"] == 2


@pytest.mark.parametrize("file", sorted((config_dir() / "suite").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_suite_option_builds(file: Path) -> None:
    cfg = OmegaConf.to_container(OmegaConf.load(file), resolve=False)
    suite_cfg = cfg.get("suite", cfg)
    assert suite_cfg["type"] == file.stem and file.stem in SUITES  # option file name = registry key
    sim = OmegaConf.to_container(
        OmegaConf.load(config_dir() / "sim" / f"{suite_cfg.get('sim_base', 'default')}.yaml")
    )
    suite = SUITES.build({k: v for k, v in suite_cfg.items() if k != "sim_base"}, sim=sim)
    assert len(suite) > 0
    assert len({e.seed for e in suite.episodes}) >= 3  # a confidence interval needs >= 3 seeds
