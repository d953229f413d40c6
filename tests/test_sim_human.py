"""The human driver's key and gamepad mappings (no screen needed)."""

from __future__ import annotations

import numpy as np
import pytest

import mtlfd.sim.human  # noqa: F401  (registers "human")
from mtlfd.registries import EXPERTS
from mtlfd.sim.human import controls_from_gamepad, controls_from_keys


def test_keys_ramp_steering_and_set_pedals():
    c = controls_from_keys({"right": True, "throttle": True}, 0.0, 0.1)
    assert c == pytest.approx([0.2, 1.0, 0.0])
    c = controls_from_keys({"left": True, "brake": True}, 0.0, 0.1)
    assert c == pytest.approx([-0.2, 0.0, 1.0])
    assert controls_from_keys({"right": True}, 0.95, 0.1)[0] == 1.0  # clipped at full lock


def test_released_keys_recentre_without_overshoot():
    assert controls_from_keys({}, 0.5, 0.1)[0] == pytest.approx(0.2)
    assert controls_from_keys({}, 0.1, 0.1)[0] == 0.0
    assert controls_from_keys({}, -0.1, 0.1)[0] == 0.0


def test_gamepad_axes_map_to_controls():
    c = controls_from_gamepad([-0.5, 0.0, -1.0, 0.0, 0.0, 1.0])
    assert c == pytest.approx([-0.5, 1.0, 0.0])
    assert controls_from_gamepad([]) == pytest.approx(np.zeros(3))


def test_human_is_a_registered_expert():
    assert "human" in EXPERTS
