"""Affordances on constructed scenes: known geometry in, known numbers out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtlfd.names import AFFORDANCES, DISTANCE_CAP_M, STOP_REASONS
from mtlfd.plugins import load_builtins
from mtlfd.sim.affordances import affordances, stand_cause, stop_reason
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


# ---- the stop-and-go labels ----------------------------------------------------------------------
def _place_on_route_lane(w: World, index: int, s: float, speed: float = 5.0) -> None:
    """The ego ``s`` metres along the route's lane ``index``, at ``speed``."""
    lane = w.town.lanes[w.route.lanes[index]]
    x, y = lane.position(s, 0.0)
    w.ego = EgoState(float(x), float(y), float(lane.heading_at(s)), speed)
    w.route_index = index
    w.refresh()


def _signalled_approach() -> tuple[World, int]:
    """A 4x4 town of 80 m blocks whose route drives a signalled approach: (world, index of that road lane)."""
    cfg = {**TINY, "town": {**TINY["town"], "nx": 4, "ny": 4, "remove_fraction": 0.0}}
    for seed in range(50):
        w = World(SimConfig.from_mapping(cfg), seed=seed)
        town, lanes = w.town, w.route.lanes
        for i in range(len(lanes) - 1):
            feeds_signal = town.junctions[int(town.junction[lanes[i]])].signalled
            if not town.is_connector[lanes[i]] and town.is_connector[lanes[i + 1]] and feeds_signal:
                w.traffic.lane[1], w.traffic.s[1] = int(lanes[-1]), 1.0  # the NPC out of the way
                w.peds.pos[:] = 1e4
                return w, i
    raise AssertionError("no 4x4 town with a signalled approach on its route")


def _light(values: np.ndarray, mask: np.ndarray) -> dict[str, float] | None:
    names_ = ("light_red", "light_yellow", "light_green", "light_arrow", "stop_line_distance")
    return {n: float(values[IDX[n]]) for n in names_} if mask[IDX["light_red"]] else None


def test_standing_at_a_green_stop_line_is_the_stall_and_at_a_red_one_is_not():
    from mtlfd.sim.state import GREEN, RED

    w, i = _signalled_approach()
    length = float(w.town.length[int(w.route.lanes[i])])
    _place_on_route_lane(w, i, length - 5.0)
    assert stand_cause(w) == "moving"
    _place_on_route_lane(w, i, length - 5.0, speed=0.0)
    w.lights[:] = RED
    assert stand_cause(w) == "red_light"
    w.lights[:] = GREEN
    assert stand_cause(w) == "green_light"
    _place_on_route_lane(w, i, length - 40.0, speed=0.0)  # mid-block, no line near: not the stall
    assert stand_cause(w) == "unseen"


def test_the_signal_for_the_routes_movement_and_its_stop_line():
    from mtlfd.sim.state import GREEN, RED

    w, i = _signalled_approach()
    lane, movement = int(w.route.lanes[i]), int(w.route.lanes[i + 1])
    length = float(w.town.length[lane])
    _place_on_route_lane(w, i, length - 20.0)
    w.lights[:] = RED
    light = _light(*affordances(w))
    assert light == {
        "light_red": 1.0,
        "light_yellow": 0.0,
        "light_green": 0.0,
        "light_arrow": 0.0,
        "stop_line_distance": pytest.approx(20.0, abs=0.1),
    }
    w.lights[movement] = GREEN  # the route's turn is green while the ball (the lane's straight) is red
    light = _light(*affordances(w))
    assert light["light_green"] == 1.0 and light["light_red"] == 0.0
    assert light["light_arrow"] == 1.0
    w.lights[lane] = GREEN
    assert _light(*affordances(w))["light_arrow"] == 0.0  # green ball: no arrow
    _place_on_route_lane(w, i, max(length - 60.0, 0.0))
    if length - 60.0 > 0:
        assert _light(*affordances(w)) is None  # the stop line is beyond the cap
    _place_on_route_lane(w, i + 1, 1.0)
    assert _light(*affordances(w)) is None  # inside the junction: past the line


def test_closing_speed_inverse_ttc_and_hazard_stop(world):
    from mtlfd.sim.dynamics import LENGTH_M

    _place_ego(world, 10.0)  # at 5 m/s
    world.traffic.lane[1], world.traffic.s[1], world.traffic.v[1] = world.route.lanes[0], 30.0, 3.0
    world.refresh()
    values, mask = affordances(world)
    assert mask[IDX["lead_closing_speed"]] and values[IDX["lead_closing_speed"]] == pytest.approx(2.0)
    assert values[IDX["lead_inverse_ttc"]] == pytest.approx(2.0 / (20.0 - LENGTH_M), abs=1e-3)
    assert mask[IDX["hazard_stop"]] and values[IDX["hazard_stop"]] == 0.0  # 7.5 s from the lead
    world.traffic.s[1], world.traffic.v[1] = 18.0, 0.0  # a standing car 8 m ahead: 1 s away
    world.refresh()
    values, mask = affordances(world)
    assert values[IDX["hazard_stop"]] == 1.0
    assert values[IDX["lead_inverse_ttc"]] == pytest.approx(5.0 / (8.0 - LENGTH_M), abs=1e-3)
    world.traffic.v[1] = 9.0  # pulling away: opening, no collision course
    world.refresh()
    values, _ = affordances(world)
    assert values[IDX["lead_closing_speed"]] == pytest.approx(-4.0)
    assert values[IDX["lead_inverse_ttc"]] == 0.0 and values[IDX["hazard_stop"]] == 0.0


def test_a_pedestrian_in_the_path_within_braking_distance_is_a_hazard(world):
    _place_ego(world, 10.0)
    fwd = np.array([math.cos(world.ego.heading), math.sin(world.ego.heading)])
    world.peds.pos[0] = world.ego.position + 6.0 * fwd  # in the path, inside 5^2 / 8 + 4 = 7.1 m
    world.peds.velocity[0] = 0.0
    assert affordances(world)[0][IDX["hazard_stop"]] == 1.0
    world.peds.pos[0] = world.ego.position + 15.0 * fwd  # in the path but beyond the braking distance
    assert affordances(world)[0][IDX["hazard_stop"]] == 0.0


def test_junction_conflict_is_the_nearest_car_in_or_entering_the_next_junction():
    w, i = _signalled_approach()
    lane = int(w.route.lanes[i])
    _place_on_route_lane(w, i, float(w.town.length[lane]) - 10.0)
    values, mask = affordances(w)
    assert not mask[IDX["junction_conflict_distance"]]
    junction = int(w.town.junction[lane])
    box = [
        c
        for c in np.flatnonzero(w.town.is_connector & (w.town.junction == junction))
        if c != w.route.lanes[i + 1]
    ]
    w.traffic.lane[1], w.traffic.s[1] = int(box[0]), 2.0
    w.refresh()
    values, mask = affordances(w)
    npc = w.snapshot().vehicles.position[0]
    if mask[IDX["junction_conflict_distance"]]:  # seen by the camera
        expected = float(np.linalg.norm(npc - w.ego.position))
        assert values[IDX["junction_conflict_distance"]] == pytest.approx(expected, abs=0.1)
    else:
        from mtlfd.sim.affordances import in_view

        assert not in_view(w, npc[None])[0]
