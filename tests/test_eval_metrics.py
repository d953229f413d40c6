"""Closed-loop metrics and their aggregation: known step sequences give known scores."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtlfd.eval.metrics import (
    PENALTIES,
    EpisodeMetrics,
    StepFacts,
    aggregate,
    bootstrap_interval,
    format_interval,
    mean_ci95,
    min_detectable_difference,
    paired_difference,
    t_quantile_975,
    wilson_interval,
)


def _drive(steps: list[StepFacts]) -> dict[str, float]:
    metrics = EpisodeMetrics()
    for facts in steps:
        metrics.add(facts)
    return metrics.scores()


def test_clean_goal_is_success_with_full_score() -> None:
    steps = [StepFacts(dt=0.5, speed=10.0, distance=5.0, route_completion=i / 10) for i in range(10)]
    steps.append(StepFacts(dt=0.5, speed=10.0, distance=5.0, route_completion=1.0, goal_reached=True))
    scores = _drive(steps)
    assert scores["success"] == 1.0
    assert scores["driving_score"] == pytest.approx(1.0)
    assert scores["distance_m"] == pytest.approx(55.0)
    assert scores["avg_speed_ms"] == pytest.approx(10.0)
    assert scores["infractions_per_km"] == 0.0


def test_collision_fails_and_is_penalised() -> None:
    steps = [StepFacts(dt=1.0, speed=5.0, distance=5.0, route_completion=0.4)]
    steps.append(StepFacts(dt=1.0, speed=0.0, distance=1.0, route_completion=0.5, collision="pedestrian"))
    scores = _drive(steps)
    assert scores["success"] == 0.0
    assert scores["collision_pedestrian"] == 1.0
    assert scores["driving_score"] == pytest.approx(0.5 * PENALTIES["collision_pedestrian"])
    assert scores["infractions_per_km"] == pytest.approx(1 / 0.006)


def test_goal_after_a_collision_is_not_success() -> None:
    steps = [
        StepFacts(dt=1.0, speed=5.0, distance=5.0, collision="static", route_completion=0.5),
        StepFacts(dt=1.0, speed=5.0, distance=5.0, route_completion=1.0, goal_reached=True),
    ]
    scores = _drive(steps)
    assert scores["success"] == 0.0
    assert scores["driving_score"] == pytest.approx(PENALTIES["collision_static"])


def test_a_red_light_is_reported_not_failed() -> None:
    # NoCrash: a collision fails the episode, a red light run is counted (and penalised) only
    steps = [StepFacts(dt=1.0, speed=5.0, distance=5.0, red_light=True, route_completion=0.5)]
    steps.append(StepFacts(dt=1.0, speed=5.0, distance=5.0, route_completion=1.0, goal_reached=True))
    scores = _drive(steps)
    assert scores["success"] == 1.0 and scores["red_light"] == 1.0
    assert scores["driving_score"] == pytest.approx(PENALTIES["red_light"])


def test_lane_time_is_time_weighted_and_entries_are_rising_edges() -> None:
    # 4 s in the opposite lane (one overtake), then 4 s back in lane; 2 separate sidewalk touches
    opposite = [1.0] * 4 + [0.0] * 4
    sidewalk = [0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    steps = [
        StepFacts(dt=1.0, speed=8.0, distance=8.0, opposite_lane_fraction=o, sidewalk_fraction=s)
        for o, s in zip(opposite, sidewalk, strict=True)
    ]
    scores = _drive(steps)
    assert scores["opposite_lane_time_frac"] == pytest.approx(0.5)
    assert scores["sidewalk_time_frac"] == pytest.approx(0.25)
    assert scores["opposite_lane_entry"] == 1.0
    assert scores["sidewalk_entry"] == 2.0
    assert scores["driving_score"] == pytest.approx(0.0)  # no route progress reported
    assert scores["infraction_penalty"] == pytest.approx(PENALTIES["sidewalk_entry"] ** 2)


def test_bad_steps_raise() -> None:
    with pytest.raises(ValueError, match="positive time"):
        EpisodeMetrics().add(StepFacts(dt=0.0, speed=0.0, distance=0.0))
    with pytest.raises(ValueError, match="unknown collision kind"):
        EpisodeMetrics().add(StepFacts(dt=0.1, speed=0.0, distance=0.0, collision="tree"))


def test_ci_matches_student_t() -> None:
    mean, half = mean_ci95([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(4.303 * 1.0 / math.sqrt(3))
    assert math.isnan(mean_ci95([0.7])[1])
    assert t_quantile_975(1000) == 1.96
    with pytest.raises(ValueError, match="empty"):
        mean_ci95([])


def test_aggregate_averages_within_seed_then_over_seeds() -> None:
    def row(seed: int, task: str, success: float) -> dict[str, object]:
        metrics = EpisodeMetrics()
        metrics.add(
            StepFacts(dt=1.0, speed=1.0, distance=1.0, route_completion=success, goal_reached=bool(success))
        )
        return {"seed": seed, "task": task, "traffic": "empty", "town": "train", **metrics.scores()}

    rows = [
        row(0, "straight", 1.0),
        row(0, "straight", 0.0),
        row(1, "straight", 1.0),
        row(2, "straight", 1.0),
    ]
    rows += [row(s, "one_turn", 0.0) for s in range(3)]
    table = aggregate(rows)
    straight = next(r for r in table if r["task"] == "straight")
    assert straight["n_seeds"] == 3 and straight["n_episodes"] == 4
    per_seed = [0.5, 1.0, 1.0]
    assert straight["success"]["mean"] == pytest.approx(np.mean(per_seed))
    assert straight["success"]["ci95"] == pytest.approx(mean_ci95(per_seed)[1])
    # the interval shown for a rate is Wilson's over the 4 episodes (3 successes), inside [0, 1]
    assert (straight["success"]["low"], straight["success"]["high"]) == pytest.approx(wilson_interval(3, 4))
    assert 0.0 <= straight["route_completion"]["low"] <= straight["route_completion"]["high"] <= 1.0
    assert straight["detectable_difference"] == pytest.approx(min_detectable_difference(0.75, 4))
    overall = table[-1]
    assert overall["task"] == "all" and overall["n_episodes"] == 7
    assert overall["success"]["mean"] == pytest.approx(np.mean([1 / 3, 0.5, 0.5]))
    with pytest.raises(ValueError, match="no episodes"):
        aggregate([])


def test_count_intervals_never_go_below_zero() -> None:
    # one collision in five episodes on one seed each: a t-interval over the seeds reads
    # 0.2 [-0.355, 0.755]; the bootstrap over episodes stays within the counts' range
    def row(seed: int, collided: bool) -> dict[str, object]:
        metrics = EpisodeMetrics()
        metrics.add(StepFacts(dt=1.0, speed=1.0, distance=1.0, collision="vehicle" if collided else None))
        return {"seed": seed, "task": "straight", "traffic": "regular", "town": "train", **metrics.scores()}

    overall = aggregate([row(seed, seed == 0) for seed in range(5)])[-1]
    for key in ("collision_vehicle", "infractions_per_km"):
        stat = overall[key]
        assert stat["mean"] - stat["ci95"] < 0.0  # what the t-interval would have shown
        assert 0.0 <= stat["low"] <= stat["mean"] <= stat["high"]


def test_rate_intervals_stay_inside_unit_interval() -> None:
    # the t-interval over three seeds of 0/1 outcomes reads 0.667 +- 1.434; Wilson stays in [0, 1]
    assert mean_ci95([1.0, 1.0, 0.0])[1] == pytest.approx(1.434, abs=1e-3)
    low, high = wilson_interval(2, 3)
    assert 0.0 <= low < 2 / 3 < high <= 1.0
    assert wilson_interval(0, 30)[0] == 0.0 and wilson_interval(30, 30)[1] == 1.0
    # the textbook value: 8 of 10 -> [0.490, 0.943]
    assert wilson_interval(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-3)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    scores = [0.0] * 5 + [1.0] * 5
    low, high = bootstrap_interval(scores)
    assert 0.0 <= low < 0.5 < high <= 1.0 and bootstrap_interval(scores) == (low, high)  # seeded
    assert format_interval({"mean": 0.5, "low": low, "high": high}).startswith("0.500 [")
    assert format_interval({"mean": 0.5, "low": math.nan, "high": math.nan}) == "0.500"


def test_paired_difference_on_known_values() -> None:
    d = paired_difference([1.0, 2.0, 3.0], [2.0, 2.5, 3.5])  # differences -1, -0.5, -0.5
    assert d["mean"] == pytest.approx(-2 / 3)
    half = t_quantile_975(2) * np.std([-1, -0.5, -0.5], ddof=1) / math.sqrt(3)
    assert (d["low"], d["high"]) == pytest.approx((-2 / 3 - half, -2 / 3 + half))
    assert (d["n"], d["negative"], d["positive"]) == (3, 3, 0)
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference([1.0], [1.0, 2.0])


def _fleiss_n(p1: float, p2: float) -> float:
    """Episodes per policy a two-sided 5% two-proportion test needs for 80% power (Fleiss eq. 4.14)."""
    z_a, z_b, pbar = 1.959964, 0.841621, (p1 + p2) / 2
    spread = z_a * math.sqrt(2 * pbar * (1 - pbar)) + z_b * math.sqrt(p1 * (1 - p1) + p2 * (1 - p2))
    return (spread / (p1 - p2)) ** 2


@pytest.mark.parametrize(("rate", "n"), [(0.5, 170), (0.9, 100), (1.0, 30), (0.2, 60)])
def test_min_detectable_difference_inverts_the_sample_size_formula(rate: float, n: int) -> None:
    d = min_detectable_difference(rate, n)
    p1 = max(rate, 1 - rate)
    assert _fleiss_n(p1, p1 - d) == pytest.approx(n, rel=1e-6)
    assert min_detectable_difference(1 - rate, n) == pytest.approx(d)  # symmetric in success / failure


def test_min_detectable_difference_edges() -> None:
    assert min_detectable_difference(0.5, 170) == pytest.approx(0.150, abs=1e-3)
    assert min_detectable_difference(0.5, 680) == pytest.approx(0.075, abs=2e-3)  # 4 x the episodes: half
    assert min_detectable_difference(0.5, 3) == math.inf  # no difference is detectable in 3 episodes
    assert min_detectable_difference(1.0, 3) == pytest.approx(0.926, abs=1e-3)
    assert math.isnan(min_detectable_difference(0.5, 0))
