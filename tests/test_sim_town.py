"""The grid town: layout, lane tables, junction geometry, signals, determinism by seed."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mtlfd.sim.state import GREEN, RED
from mtlfd.sim.town import LEFT, RIGHT, STRAIGHT, build_grid_town


@pytest.fixture(scope="module")
def town():
    return build_grid_town(seed=0)


def test_default_town_is_about_three_km_with_t_and_four_way_junctions(town):
    assert 2500.0 < town.road_length_m < 4000.0
    degrees = [len(j.arms) for j in town.junctions]
    assert 3 in degrees and 4 in degrees and min(degrees) >= 2
    assert all(j.signalled == (len(j.arms) == 4) for j in town.junctions)


def test_road_length_and_vehicle_capacity_scale_with_the_town(town):
    # the default 5x4 grid of 140 m blocks: 3.16 km of two-way road, room for 216 NPCs at spawn
    assert town.road_length_km == pytest.approx(town.road_length_m / 1000.0) == pytest.approx(3.159, abs=1e-3)
    assert town.vehicle_capacity == 216
    tiny = build_grid_town(seed=0, nx=3, ny=2, block_length=80.0)
    assert tiny.road_length_km == pytest.approx(0.399, abs=1e-3) and tiny.vehicle_capacity == 21
    two_lane = build_grid_town(seed=0, lanes=2)  # the same road carries twice the lanes
    assert two_lane.road_length_km < town.road_length_km and two_lane.vehicle_capacity > town.vehicle_capacity


def test_every_lane_has_a_successor_and_every_road_lane_an_opposite(town):
    assert all(town.successors[lane] for lane in range(town.n_lanes))
    roads = town.road_lane_ids
    assert (town.opposite[roads] >= 0).all()
    assert (town.opposite[town.opposite[roads]] == roads).all()


def test_connector_turns_change_heading_the_right_way(town):
    """y is down, so a right turn increases the heading by pi/2 and a left turn decreases it."""
    for lane in np.flatnonzero(town.is_connector):
        ln = town.lanes[lane]
        change = math.remainder(ln.heading_at(town.length[lane]) - ln.heading_at(0.0), 2 * math.pi)
        expected = {LEFT: -math.pi / 2, RIGHT: math.pi / 2, STRAIGHT: 0.0}[int(town.turn[lane])]
        assert change == pytest.approx(expected, abs=1e-6)


def test_connectors_start_where_their_road_lane_ends(town):
    for lane in town.road_lane_ids:
        end = town.lanes[lane].position(town.length[lane], 0.0)
        for conn in town.successors[lane]:
            assert np.allclose(town.lanes[conn].position(0.0, 0.0), end, atol=1e-6)


def test_left_turn_conflicts_with_the_oncoming_straight(town):
    j = next(k for k, jn in enumerate(town.junctions) if jn.signalled)
    conns = [c for c in np.flatnonzero(town.is_connector) if town.junction[c] == j]
    left = next(c for c in conns if town.turn[c] == LEFT)
    src = next(r for r in town.road_lane_ids if left in town.successors[r])
    straights = [c for c in conns if town.turn[c] == STRAIGHT and town.conflicts[left, c]]
    assert straights, "a left turn must conflict with some straight movement"
    assert not town.conflicts[left, town.successors[src]].any()  # same queue: never a conflict
    assert (town.conflicts == town.conflicts.T).all()


def test_polyline_pose_matches_highway_env_lanes(town):
    rng = np.random.default_rng(0)
    lanes = rng.integers(0, town.n_lanes, 50)
    s = rng.uniform(0, 1, 50) * town.length[lanes]
    pos, head = town.polyline.pose(lanes, s)
    for k in range(50):
        ln = town.lanes[lanes[k]]
        assert np.allclose(pos[k], ln.position(s[k], 0.0), atol=0.05)
        assert math.remainder(head[k] - ln.heading_at(s[k]), 2 * math.pi) == pytest.approx(0.0, abs=0.05)


def test_same_seed_same_layout_other_seed_differs():
    a, b, c = build_grid_town(seed=3), build_grid_town(seed=3), build_grid_town(seed=4)
    assert a.roads == b.roads and a.n_lanes == b.n_lanes
    assert a.roads != c.roads


def test_shortest_path_is_connected(town):
    path = town.shortest_path(int(town.road_lane_ids[0]), int(town.road_lane_ids[-1]))
    assert all(b in town.successors[a] for a, b in itertools.pairwise(path))


def test_split_signals_never_green_for_crossing_arms(town):
    for t in np.arange(0.0, 80.0, 0.5):
        states, _ = town.light_states(float(t), 15.0, 3.0, 2.0, 5.0)
        for j, jn in enumerate(town.junctions):
            if not jn.signalled:
                continue
            green_arms = {
                int(town.arm[r]) % 2
                for r in town.road_lane_ids
                if town.junction[r] == j and states[r] == GREEN
            }
            assert len(green_arms) <= 1
    assert (states[~town._signalled] == GREEN).all() and (states == RED).any()


@pytest.mark.parametrize(
    "kwargs", [{"nx": 1}, {"lanes": 0}, {"block_length": 30.0}, {"remove_fraction": 0.7}]
)
def test_bad_town_arguments_raise_one_clear_error(kwargs):
    with pytest.raises(ValueError):
        build_grid_town(**kwargs)
