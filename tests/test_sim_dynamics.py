"""The ego's bicycle model and control mapping, against highway-env's own Vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from mtlfd.sim import dynamics
from mtlfd.sim.dynamics import A_MAX, B_MAX, STEER_MAX, EgoState


def test_control_mapping_matches_the_documented_contract():
    assert dynamics.actuation(np.array([1.0, 1.0, 0.0])) == pytest.approx((A_MAX, STEER_MAX))
    assert dynamics.actuation(np.array([-0.5, 0.0, 1.0])) == pytest.approx((-B_MAX, -0.5 * STEER_MAX))
    assert dynamics.actuation(np.array([3.0, 2.0, -1.0])) == pytest.approx((A_MAX, STEER_MAX))  # clipped


def test_matches_highway_env_vehicle_step():
    road = Road(RoadNetwork.straight_road_network(lanes=1, length=1000.0))
    ref = Vehicle(road, [0.0, 0.0], heading=0.3, speed=8.0)
    ours = EgoState(0.0, 0.0, 0.3, 8.0)
    controls = np.array([0.4, 0.5, 0.0])
    accel, delta = dynamics.actuation(controls)
    for _ in range(20):
        ref.act({"acceleration": accel, "steering": delta})
        ref.step(0.05)
        ours = dynamics.step(ours, controls, 0.05)
    assert ours.x == pytest.approx(ref.position[0], abs=1e-6)
    assert ours.y == pytest.approx(ref.position[1], abs=1e-6)
    assert ours.heading == pytest.approx(ref.heading, abs=1e-6)


def test_positive_steer_turns_right_and_brake_never_reverses():
    state = EgoState(0.0, 0.0, 0.0, 5.0)
    for _ in range(10):
        state = dynamics.step(state, np.array([0.5, 0.0, 0.0]), 0.1)
    assert state.heading > 0.0 and state.y > 0.0 and state.yaw_rate > 0.0  # y down: right
    for _ in range(30):
        state = dynamics.step(state, np.array([0.0, 0.0, 1.0]), 0.1)
    assert state.speed == 0.0
    x = state.x
    state = dynamics.step(state, np.array([0.0, 0.0, 1.0]), 0.1)
    assert state.x == x and not math.isnan(state.heading)
