"""``experiments/traffic_levers/levers.py``: variants from levers, episode pairing, the table."""

from __future__ import annotations

import pytest
from fixtures_scripts import load_script

levers = load_script("experiments/traffic_levers/levers.py")


def _episodes(outcomes: list[int], completion: float = 0.5) -> list[dict]:
    return [
        {"id": f"e{i}", "success": float(s), "route_completion": completion if not s else 1.0,
         "collision_vehicle": float(not s), "collision_pedestrian": 0.0}
        for i, s in enumerate(outcomes)
    ]  # fmt: skip


def test_a_variant_joins_its_levers_and_an_unknown_one_lists_the_valid_names() -> None:
    assert levers.overrides_of("recipe") == []
    both = [*levers.LEVERS["focus"], *levers.LEVERS["lbc_sampling"]]
    assert levers.overrides_of("focus+lbc_sampling") == both
    with pytest.raises(ValueError, match=r"unknown levers \['fcus'\] in variant 'fcus\+s4'; valid: recipe, "):
        levers.overrides_of("fcus+s4")


def test_episodes_are_paired_by_id_and_compared_with_the_recipe_and_the_expert() -> None:
    variant = _episodes([1, 1, 1, 0, 1, 0])
    recipe = _episodes([0, 1, 0, 0, 1, 0])
    expert = _episodes([1, 1, 1, 1, 1, 1])
    extra = {"id": "only_here", "success": 1.0, "route_completion": 1.0, "collision_vehicle": 0.0,
             "collision_pedestrian": 0.0}  # fmt: skip
    cell = levers.compare([*variant, extra], recipe, expert)
    assert cell["episodes"] == 6 and cell["successes"] == 4 and cell["expert_successes"] == 6
    assert cell["x_expert"] == pytest.approx(4 / 6)
    mean, low, high = cell["success_diff"]
    assert mean == pytest.approx(2 / 6) and low <= mean <= high and high <= 1
    assert cell["collisions"] == 2
    row = {"variant": "focus", "seed": 0, "set": "traffic", "wall_s": 600.0, "cell": cell}
    table = levers.markdown([row])
    assert "| focus | 0 | traffic | 4/6 (expert 6) |" in table and "| 0.67 | +0.33 [" in table
    assert table.rstrip().endswith("| 2 | 0 | 10.0 |")
    green = {"end_reason": "stuck", "stuck_cause": "green_light"}
    stuck = [green, {"end_reason": "stuck"}, {"end_reason": "goal"}, green]
    assert levers.stuck_causes(stuck) == {"green_light": 2, "unrecorded": 1}
    assert levers.stuck_text(levers.stuck_causes(stuck)) == "3: green_light 2, unrecorded 1"


def test_the_guidance_table_pairs_an_intervention_with_the_policys_own_predictions() -> None:
    own, fed = _episodes([0, 0, 1, 0]), _episodes([1, 0, 1, 1])
    cell = levers.compare(fed, own, _episodes([1, 1, 1, 1]))
    table = levers.guidance_markdown([{"variant": "recipe", "seed": 0, "mode": "gt", "cell": cell}])
    assert "| recipe | 0 | gt | 3/4 | +0.50 [" in table


def test_an_unfinished_evaluation_is_skipped_not_run_when_only_reporting(tmp_path) -> None:
    assert levers.evaluate(tmp_path, "recipe/seed0", "tiny", ["policy=expert"], run=False) is None
    assert not (tmp_path / "logs").exists()
