"""Suites: every conf/suite option is a registry entry and expands into seeded, stable episodes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from mtlfd.eval.metrics import min_detectable_difference
from mtlfd.eval.suites import (
    BENCHMARK_VERSION,
    TASKS,
    TRAFFIC_TIERS,
    build_suite,
    deep_merge,
    env_seed_for,
    require_one_version,
    resolve_tier,
    results_version,
    timeout_s,
)
from mtlfd.paths import config_dir
from mtlfd.registries import SUITES
from mtlfd.registry import RegistryError
from mtlfd.sim.config import DEFAULT_TOWN

TINY_TOWN = {"type": "grid", "seed": 0, "nx": 3, "ny": 2, "block_length": 80.0}  # 0.40 km of road
SIM = {"town": TINY_TOWN, "n_vehicles": 8, "n_pedestrians": 10}
TOWNS = {"train": {}, "heldout": {"town": {"seed": 1, "nx": 2, "ny": 3}}}
TRAFFIC = {"regular": {}, "dense": {"n_vehicles": 15}}  # the sim's own counts; a fixed count


def _suite(**kwargs: object):
    return build_suite("t", SIM, TOWNS, TRAFFIC, **kwargs)


def test_expansion_covers_towns_cells_seeds() -> None:
    suite = _suite(seeds=(0, 1, 2), episodes=2)
    assert len(suite) == 2 * 5 * 3 * 2
    assert len({e.id for e in suite.episodes}) == len(suite)
    assert set(suite.episodes_per_cell.values()) == {3 * 2}
    heldout_dense = next(e for e in suite.episodes if e.town == "heldout" and e.traffic == "dense")
    assert heldout_dense.sim == {
        "town": {**TINY_TOWN, "seed": 1, "nx": 2, "ny": 3},
        "n_vehicles": 15,
        "n_pedestrians": 10,
    }
    assert heldout_dense.task.name == "navigation_dynamic"


def test_traffic_tiers_are_nocrash_densities_per_km_of_each_town() -> None:
    # NoCrash's Town01: 2.9 km, 20 / 100 vehicles, 50 / 250 pedestrians
    assert TRAFFIC_TIERS["regular"]["vehicles_per_km"] == pytest.approx(6.897, abs=1e-3)
    assert TRAFFIC_TIERS["dense"]["pedestrians_per_km"] == pytest.approx(86.21, abs=1e-2)
    cells = [("navigation", "empty"), ("navigation_dynamic", "regular"), ("navigation_dynamic", "dense"),
             ("navigation_dynamic", "paper")]  # fmt: skip
    default = build_suite(
        "d", {"town": dict(DEFAULT_TOWN)}, {"train": {}}, cells=cells, seeds=(0,), episodes=1
    )
    counts = {row["traffic"]: (row["n_vehicles"], row["n_pedestrians"]) for row in default.traffic}
    # the default town's 3.16 km of road; `paper` keeps the paper's fixed counts
    assert counts == {"empty": (0, 0), "regular": (22, 54), "dense": (109, 272), "paper": (120, 140)}
    tiny = build_suite("t", SIM, TOWNS, cells=cells[:3], seeds=(0,), episodes=1)
    per_town = {
        (r["town"], r["traffic"]): (r["n_vehicles"], r["n_pedestrians"], r["road_km"]) for r in tiny.traffic
    }
    assert per_town["train", "regular"] == per_town["heldout", "regular"] == (3, 7, 0.399)
    assert per_town["train", "dense"] == (14, 34, 0.399)
    spec = next(e for e in tiny.episodes if e.traffic == "dense")
    assert (spec.sim["n_vehicles"], spec.sim["n_pedestrians"]) == (
        14,
        34,
    ) and "vehicles_per_km" not in spec.sim


def test_resolve_tier_rounds_half_up_and_passes_other_keys() -> None:
    tier = {"vehicles_per_km": 2.5, "pedestrians_per_km": 0.0, "max_time_s": 9.0}
    assert resolve_tier("x", tier, 1.0) == {"n_vehicles": 3, "n_pedestrians": 0, "max_time_s": 9.0}
    assert resolve_tier("x", {"n_vehicles": 4}, 10.0) == {"n_vehicles": 4}


@pytest.mark.parametrize(
    ("tier", "message"),
    [
        ({"vehicles_per_km": -1.0}, "traffic tier 'bad': vehicles_per_km must be a density >= 0, got -1.0"),
        ({"pedestrians_per_km": float("nan")}, "pedestrians_per_km must be a density >= 0"),
        ({"n_pedestrians": -3}, "traffic tier 'bad': n_pedestrians must be >= 0, got -3"),
        ({"vehicles_per_km": 1.0, "n_vehicles": 4}, "sets both vehicles_per_km and n_vehicles; give one"),
    ],
)
def test_bad_tier_definitions_are_one_sentence(tier: dict, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        build_suite("t", SIM, TOWNS, {"bad": tier}, cells=[("navigation", "bad")])


def test_a_tier_that_overfills_a_town_fails_before_any_episode() -> None:
    with pytest.raises(ValueError) as error:
        build_suite("t", SIM, TOWNS, cells=[("navigation_dynamic", "paper")])
    assert str(error.value) == (
        "suite 't': traffic tier 'paper' puts 120 vehicles in town 'train' (0.40 km of road), which holds "
        "at most 21; lower the tier's vehicles_per_km / n_vehicles or use a larger town"
    )
    # a tier no cell drives is never resolved: the tiny suites may keep `paper` in their table
    assert len(build_suite("t", SIM, TOWNS, cells=[("straight", "empty")], seeds=(0,), episodes=1)) == 2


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
    assert timeout_s(1000.0) == pytest.approx(20.0 + 720.0)  # NoCrash: 1 km at 5 km/h, + 20 s


def test_bad_definitions_fail_before_any_episode() -> None:
    with pytest.raises(ValueError, match="unknown task 'parking'"):
        _suite(cells=[("parking", "empty")])
    with pytest.raises(
        ValueError, match=r"unknown traffic tier 'rush'; defined: empty, regular, dense, paper$"
    ):
        build_suite("t", SIM, TOWNS, cells=[("straight", "rush")])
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
    per_cell = set(suite.episodes_per_cell.values())
    assert len(per_cell) == 1
    # the header comment states the episodes per cell, so that it cannot drift from the settings
    assert f" {per_cell.pop():,} per cell" in file.read_text().split("defaults:")[0]


def test_town_full_detects_a_difference_of_015_in_one_cell() -> None:
    cfg = OmegaConf.to_container(OmegaConf.load(config_dir() / "suite" / "town_full.yaml"))["suite"]
    per_cell = len(cfg["seeds"]) * cfg["episodes"]
    for rate in (0.5, 0.7, 0.85, 0.97):  # at any observed rate: 0.5 is the hardest
        assert min_detectable_difference(rate, per_cell) <= 0.15
    assert min_detectable_difference(0.5, per_cell - 10) > 0.15  # and not much larger than it needs
    assert len(cfg["towns"]) == 3  # the training town and two held-out layouts


def test_results_carry_a_version_and_mixed_versions_are_refused() -> None:
    assert BENCHMARK_VERSION == 2
    assert results_version({"episodes": []}) == 1  # written before versions existed
    assert require_one_version({"a": 2, "b": 2}) == 2
    with pytest.raises(ValueError) as error:
        require_one_version({"old.json": 1, "new.json": 2, "other.json": 2})
    assert str(error.value) == (
        "cannot compare closed-loop results of different benchmark versions (v1: old.json; v2: new.json, "
        "other.json); re-score them on one version (this code scores v2) with mtlfd-evaluate"
    )
