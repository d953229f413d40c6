"""The ego's kinematic bicycle model and the one mapping from (steer, throttle, brake) to it.

Same equations as highway-env's ``Vehicle.step`` (a bicycle with the centre of gravity half-way along
``LENGTH_M``), written on plain floats so one ego step costs microseconds:

    beta        = atan(tan(delta) / 2)                 slip angle at the centre
    x', y'      = v * (cos(h + beta), sin(h + beta))   metres / s
    h'          = v * sin(beta) / (LENGTH_M / 2)       rad / s, positive = right turn (y down)
    v'          = a

Controls (``names.CONTROLS``): ``steer`` in [-1, 1] (positive = right), ``throttle`` and ``brake`` in
[0, 1]. ``a = throttle * A_MAX - brake * B_MAX`` (m/s^2) and the speed is clamped to [0, V_MAX]: the car
never reverses. ``delta = steer * STEER_MAX``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: m/s^2 at full throttle (a brisk city car).
A_MAX = 4.0
#: m/s^2 at full brake (dry-road emergency stop).
B_MAX = 8.0
#: radians of front-wheel angle at full steer (35 degrees).
STEER_MAX = math.radians(35.0)
#: m/s top speed.
V_MAX = 20.0
#: metres; highway-env's ``Vehicle.LENGTH`` (the bicycle's wheelbase stand-in).
LENGTH_M = 5.0
#: metres; highway-env's ``Vehicle.WIDTH``.
WIDTH_M = 2.0


@dataclass(frozen=True)
class EgoState:
    """Ego pose: position (metres), heading (rad, y-down frame), speed (m/s), yaw rate (rad/s, + right)."""

    x: float
    y: float
    heading: float
    speed: float
    yaw_rate: float = 0.0

    @property
    def position(self) -> np.ndarray:
        """(2,) metres."""
        return np.array([self.x, self.y])


def actuation(controls: np.ndarray) -> tuple[float, float]:
    """(steer, throttle, brake) -> (acceleration m/s^2, front-wheel angle rad), clipping to valid ranges."""
    steer = min(max(float(controls[0]), -1.0), 1.0)
    throttle = min(max(float(controls[1]), 0.0), 1.0)
    brake = min(max(float(controls[2]), 0.0), 1.0)
    return throttle * A_MAX - brake * B_MAX, steer * STEER_MAX


def step(state: EgoState, controls: np.ndarray, dt: float) -> EgoState:
    """Integrates the bicycle model for ``dt`` seconds (explicit Euler, as highway-env does)."""
    accel, delta = actuation(controls)
    beta = math.atan(0.5 * math.tan(delta))
    v = state.speed
    x = state.x + v * math.cos(state.heading + beta) * dt
    y = state.y + v * math.sin(state.heading + beta) * dt
    yaw_rate = v * math.sin(beta) / (LENGTH_M / 2.0)
    heading = state.heading + yaw_rate * dt
    speed = min(max(v + accel * dt, 0.0), V_MAX)
    return EgoState(x, y, heading, speed, yaw_rate)
