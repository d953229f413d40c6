"""Affordances on constructed scenes: known geometry in, known numbers out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtlfd.names import AFFORDANCES, DISTANCE_CAP_M, STOP_REASONS
from mtlfd.plugins import load_builtins
from mtlfd.sim.affordances import affordances, stop_reason
from mtlfd.sim.config import SimConfig
from mtlfd.sim.dynamics import EgoState
from mtlfd.sim.world import World

load_builtins("sim")  # register at import: the conftest restores registries after every test

TINY = {
    "town": {"type": "grid", "seed": 0, "nx": 3, "ny": 2, "block_length": 80.0},
    "n_vehicles": 1,
    "n_pedestrians": 2,
    "render": False,
}
IDX = {name: i for i, name in enumerate(AFFORDANCES)}


@pytest.fixture
def world() -> World:
    w = World(SimConfig.from_mapping(TINY), seed=0)
    w.traffic.lane[1], w.traffic.s[1] = int(w.town.road_lane_ids[-1]), 5.0  # park the NPC out of the way
    w.peds.pos[:] = 1e4  # and the pedestrian far off
    return w


def _place_ego(w: World, s: float, lateral: float = 0.0) -> None:
    lane = w.town.lanes[w.route.lanes[0]]
    h = lane.heading_at(s)
    x, y = lane.position(s, lateral)
    w.ego = EgoState(float(x), float(y), float(h), 5.0)
    w.route_index = 0
    w.refresh()


def test_vehicle_twenty_metres_ahead_in_lane_reads_twenty(world):
    _place_ego(world, 10.0)
    world.traffic.lane[1], world.traffic.s[1], world.traffic.v[1] = world.route.lanes[0], 30.0, 3.0
    world.refresh()
    values, mask = affordances(world)
    assert mask[IDX["lead_distance"]] and values[IDX["lead_distance"]] == pytest.approx(20.0, abs=0.1)
    assert values[IDX["lead_speed"]] == pytest.approx(3.0)
    assert not mask[IDX["oncoming_distance"]]


def test_nothing_ahead_is_masked_not_zero(world):
    _place_ego(world, 10.0)
    values, mask = affordances(world)
    assert not mask[IDX["lead_distance"]] and values[IDX["lead_distance"]] == DISTANCE_CAP_M
    assert not mask[IDX["ped_approaching_lon"]] and not mask[IDX["ped_departing_lon"]]


def test_oncoming_vehicle_in_the_opposite_lane(world):
    _place_ego(world, 10.0)
    opp = world.town.opposite[world.route.lanes[0]]
    length = world.town.length[opp]
    world.traffic.lane[1], world.traffic.s[1], world.traffic.v[1] = opp, length - 10.0 - 25.0, 6.0
    world.refresh()
    values, mask = affordances(world)
    assert mask[IDX["oncoming_distance"]] and values[IDX["oncoming_distance"]] == pytest.approx(25.0, abs=0.1)
    assert values[IDX["oncoming_speed"]] == pytest.approx(6.0)


def test_straddling_the_centre_line_is_half_in_the_opposite_lane(world):
    _place_ego(world, 10.0, lateral=-0.5 * world.town.lane_width)
    values, _ = affordances(world)
    assert values[IDX["opposite_lane_fraction"]] == pytest.approx(0.5, abs=0.01)
    _place_ego(world, 10.0, lateral=0.0)
    assert affordances(world)[0][IDX["opposite_lane_fraction"]] == 0.0


def test_driving_on_the_sidewalk_reads_a_sidewalk_fraction(world):
    _place_ego(world, 10.0, lateral=0.5 * world.town.lane_width + 1.5)  # centre over the sidewalk band
    assert affordances(world)[0][IDX["sidewalk_fraction"]] > 0.3
    _place_ego(world, 10.0)
    assert affordances(world)[0][IDX["sidewalk_fraction"]] == 0.0


def test_intersection_distance_is_the_distance_to_the_lane_end(world):
    _place_ego(world, 10.0)
    lane_len = world.town.length[world.route.lanes[0]]
    values, mask = affordances(world)
    assert mask[IDX["intersection_distance"]]
    assert values[IDX["intersection_distance"]] == pytest.approx(lane_len - 10.0, abs=0.1)


def test_pedestrian_walking_towards_the_road_is_approaching(world):
    _place_ego(world, 10.0)
    ego = world.ego
    fwd = np.array([math.cos(ego.heading), math.sin(ego.heading)])
    right = np.array([-math.sin(ego.heading), math.cos(ego.heading)])
    world.peds.pos[0] = ego.position + 12.0 * fwd + 6.0 * right  # on the right-hand sidewalk
    world.peds.velocity[0] = -1.2 * right  # walking left, towards the road
    values, mask = affordances(world)
    assert mask[IDX["ped_approaching_lon"]] and not mask[IDX["ped_departing_lon"]]
    assert values[IDX["ped_approaching_lon"]] == pytest.approx(12.0, abs=0.01)
    assert values[IDX["ped_approaching_lat"]] == pytest.approx(6.0, abs=0.01)  # + = right of the ego
    world.peds.velocity[0] = 1.2 * right  # now walking away from the road
    values, mask = affordances(world)
    assert mask[IDX["ped_departing_lon"]] and not mask[IDX["ped_approaching_lon"]]


def test_pedestrian_outside_the_field_of_view_is_masked(world):
    _place_ego(world, 10.0)
    ego = world.ego
    fwd = np.array([math.cos(ego.heading), math.sin(ego.heading)])
    right = np.array([-math.sin(ego.heading), math.cos(ego.heading)])
    world.peds.velocity[0] = -1.2 * right  # walking towards the road
    world.peds.pos[0] = (
        ego.position + 3.0 * fwd + 5.0 * right
    )  # on the sidewalk beside the bonnet: 59 deg off-axis
    values, mask = affordances(world)
    assert not mask[IDX["ped_approaching_lon"]] and not mask[IDX["ped_departing_lon"]]
    assert values[IDX["ped_approaching_lon"]] == DISTANCE_CAP_M
    world.peds.pos[0] = ego.position + 10.0 * fwd + 5.0 * right  # the same sidewalk, 27 deg off-axis
    assert affordances(world)[1][IDX["ped_approaching_lon"]]


def test_pedestrians_are_ranked_along_the_path_within_a_corridor(world):
    _place_ego(world, 10.0)
    ego = world.ego
    fwd = np.array([math.cos(ego.heading), math.sin(ego.heading)])
    right = np.array([-math.sin(ego.heading), math.cos(ego.heading)])
    world.peds.velocity[:] = 0.0
    world.peds.pos[0] = ego.position + 10.0 * fwd + 12.0 * right  # in view but 12 m off the path
    assert not affordances(world)[1][IDX["ped_departing_lon"]]
    world.peds.pos[0] = ego.position + 12.0 * fwd + 7.9 * right  # 12 m along the path, 14.4 m away
    world.peds.pos[1] = ego.position + 13.0 * fwd  # 13 m along the path, 13 m away
    values, mask = affordances(world)
    assert mask[IDX["ped_departing_lon"]] and values[IDX["ped_departing_lon"]] == pytest.approx(
        12.0, abs=0.01
    )
    assert values[IDX["ped_departing_lat"]] == pytest.approx(7.9, abs=0.01)


def test_stop_reason_names_what_the_camera_shows(world):
    _place_ego(world, 10.0)
    assert STOP_REASONS[stop_reason(world)] == "moving"
    world.ego = EgoState(world.ego.x, world.ego.y, world.ego.heading, 0.0)
    assert STOP_REASONS[stop_reason(world)] == "unseen"  # mid-block, nothing ahead
    world.traffic.lane[1], world.traffic.s[1] = world.route.lanes[0], 20.0
    world.refresh()
    assert STOP_REASONS[stop_reason(world)] == "vehicle"
