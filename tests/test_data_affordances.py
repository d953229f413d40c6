"""The simulator's affordance annotator on constructed scenes with known answers.

The rules live in ``mtlfd.sim.affordances`` (the simulator's); these tests pin the values the dataset
stores: a scene is a real World whose agents are moved to known places before annotating.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtlfd.names import AFFORDANCES, DISTANCE_CAP_M
from mtlfd.plugins import load_builtins
from mtlfd.sim.affordances import affordances
from mtlfd.sim.config import SimConfig
from mtlfd.sim.world import World

load_builtins("sim")  # before conftest's registry snapshot, so the built-ins survive every test

COLUMN = {name: i for i, name in enumerate(AFFORDANCES)}


@pytest.fixture
def world():
    """An empty-ish default town: every NPC parked on a lane off the ego's route, pedestrians far away."""
    w = World(SimConfig.from_mapping({"n_vehicles": 4, "n_pedestrians": 3, "render": False}), seed=1)
    town, t = w.town, w.traffic
    busy = {int(x) for x in w.route.lanes} | {int(town.opposite[w.lane])}
    parking = next(i for i in range(len(town.length)) if i not in busy and not town.is_connector[i])
    t.lane[1:], t.s[1:], t.v[1:] = parking, 1.0, 0.0
    w.peds.pos[:] = w.ego.position + 500.0
    w.peds.velocity[:] = 0.0
    assert not town.is_connector[w.lane] and town.length[w.lane] > w.lane_s + 30, "scene needs a long lane"
    return w


def read(world):
    values, mask = affordances(world)
    return {n: (float(values[i]), bool(mask[i])) for n, i in COLUMN.items()}


def ego_frame_point(world, lon: float, lat: float) -> np.ndarray:
    """World position ``lon`` m ahead and ``lat`` m right of the ego (y down: right = (-sin, cos))."""
    c, s = math.cos(world.ego.heading), math.sin(world.ego.heading)
    return world.ego.position + lon * np.array([c, s]) + lat * np.array([-s, c])


def test_nothing_there_is_masked_and_capped(world):
    out = read(world)
    assert out["lead_distance"] == (DISTANCE_CAP_M, False)
    assert out["lead_speed"] == (0.0, False)
    assert out["ped_approaching_lon"] == (DISTANCE_CAP_M, False)
    assert out["opposite_lane_fraction"] == (0.0, True)


def test_vehicle_20_m_ahead_in_the_same_lane_reads_20_m(world):
    t = world.traffic
    t.lane[1], t.s[1], t.v[1] = world.lane, world.lane_s + 20.0, 5.0
    world.refresh()  # NPC poses follow their lane position, as after a simulation step
    out = read(world)
    assert out["lead_distance"][1] and out["lead_distance"][0] == pytest.approx(20.0, abs=0.01)
    assert out["lead_speed"] == (pytest.approx(5.0), True)


def test_oncoming_vehicle_in_the_opposite_lane(world):
    t, town = world.traffic, world.town
    opposite = int(town.opposite[world.lane])
    t.lane[2], t.s[2], t.v[2] = opposite, town.length[opposite] - world.lane_s - 30.0, 7.0
    world.refresh()  # NPC poses follow their lane position, as after a simulation step
    out = read(world)
    assert out["oncoming_distance"] == (pytest.approx(30.0, abs=0.01), True)
    assert out["oncoming_speed"] == (pytest.approx(7.0), True)
    assert not out["lead_distance"][1], "an oncoming car is not a lead vehicle"


def test_straddling_the_centre_line_reads_half_in_the_opposite_lane(world):
    town = world.town
    world.lateral = -(town.lane_rank[world.lane] + 0.5) * town.lane_width  # ego centre on the centre line
    assert read(world)["opposite_lane_fraction"][0] == pytest.approx(0.5, abs=0.02)
    world.lateral = -(town.lane_rank[world.lane] + 1.0) * town.lane_width  # centred in the opposite lane
    assert read(world)["opposite_lane_fraction"][0] == pytest.approx(1.0, abs=0.02)


def test_pedestrian_walking_towards_the_road_is_approaching(world):
    c, s = math.cos(world.ego.heading), math.sin(world.ego.heading)
    right = np.array([-s, c])
    peds = world.peds
    peds.pos[0], peds.velocity[0] = ego_frame_point(world, 10.0, 5.0), -1.2 * right  # right kerb, walking in
    peds.pos[1], peds.velocity[1] = ego_frame_point(world, 15.0, -4.0), -1.0 * right  # left side, walking off
    out = read(world)
    assert out["ped_approaching_lon"] == (pytest.approx(10.0, abs=0.01), True)
    assert out["ped_approaching_lat"] == (pytest.approx(5.0, abs=0.01), True)
    assert out["ped_departing_lon"] == (pytest.approx(15.0, abs=0.01), True)
    assert out["ped_departing_lat"] == (pytest.approx(-4.0, abs=0.01), True)
