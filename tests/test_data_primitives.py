"""The primitive annotator on constructed control / lane sequences with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.data.annotate import PrimitiveAnnotator, build_annotators, centred_mean
from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.registries import ANNOTATORS
from mtlfd.registry import RegistryError

FPS = 6.0


def episode(
    n=30, steer=0.0, throttle=0.0, brake=0.0, speed=8.0, yaw=0.0, offset=0.0, opposite=0.0, junction=False
):
    """Arrays for an n-frame episode; each argument is a scalar or a length-n sequence."""

    def col(value):
        return np.broadcast_to(np.asarray(value, dtype=np.float32), (n,)).copy()

    affordances = np.zeros((n, len(AFFORDANCES)), np.float32)
    affordances[:, AFFORDANCES.index("opposite_lane_fraction")] = col(opposite)
    return {
        "controls": np.stack([col(steer), col(throttle), col(brake)], axis=1),
        "speed": col(speed),
        "yaw_rate": col(yaw),
        "lane_offset": col(offset),
        "affordances": affordances,
        "in_junction": np.broadcast_to(np.asarray(junction, dtype=bool), (n,)).copy(),
    }


def labels(arrays, **kwargs) -> dict[str, np.ndarray]:
    out = PrimitiveAnnotator(**kwargs)(arrays, FPS)
    assert out.shape == (len(arrays["speed"]), 8) and out.dtype == bool
    return {name: out[:, i] for i, name in enumerate(PRIMITIVES)}


def only(result: dict[str, np.ndarray], name: str, frames=slice(None)) -> None:
    """Exactly primitive ``name`` is on in ``frames``."""
    for other, values in result.items():
        assert values[frames].all() == (other == name), f"{other} on={values[frames]}"


def test_cruising_is_do_nothing():
    only(labels(episode()), "do_nothing")


def test_throttle_is_speed_up_and_brake_is_slow_down():
    only(labels(episode(throttle=0.6)), "speed_up")
    only(labels(episode(brake=0.5)), "slow_down")


def test_standing_still_is_halt_but_pulling_away_is_speed_up():
    only(labels(episode(speed=0.0, brake=0.3)), "halt")
    only(labels(episode(speed=0.0, throttle=0.8)), "speed_up")


def test_yaw_rate_sign_picks_the_turn():
    only(labels(episode(yaw=-0.4, steer=-0.5)), "turn_left")  # positive = right, so negative = left
    only(labels(episode(yaw=0.4, steer=0.5)), "turn_right")
    only(labels(episode(yaw=0.05)), "do_nothing")  # a lane change's gentle yaw is not a turn


def test_overtake_cuts_out_then_back_in():
    n = 60
    opposite = np.concatenate(
        [np.zeros(10), np.linspace(0, 1, 10), np.ones(20), np.linspace(1, 0, 10), np.zeros(10)]
    )
    result = labels(episode(n, opposite=opposite))
    assert result["cut_out"][12:18].all() and not result["cut_out"][25:40].any()
    assert result["cut_in"][42:48].all() and not result["cut_in"][:38].any()
    assert result["do_nothing"][25:35].all() and result["do_nothing"][:5].all()


def test_lateral_drift_while_overlapping_is_a_cut_but_a_lane_reference_jump_is_not():
    n = 30
    drift = -0.8 * np.arange(n) / FPS  # 0.8 m/s to the left
    drift_opposite = np.full(n, 0.3)
    assert labels(episode(n, offset=drift, opposite=drift_opposite))["cut_out"][5:25].all()
    jump = np.where(np.arange(n) < 15, -1.7, 1.7)  # reference lane switched at frame 15
    assert not labels(episode(n, offset=jump, opposite=drift_opposite))["cut_in"].any()


def test_a_wide_turn_leaving_a_junction_is_not_a_cut():
    n = 30
    junction = np.arange(n) < 12
    swing = np.where((np.arange(n) >= 10) & (np.arange(n) < 14), 0.14, 0.0)  # briefly over the centre line
    drift = np.cumsum(np.where(np.arange(n) < 16, 0.2, 0.0))  # and drifting right, back into the lane
    result = labels(episode(n, opposite=swing, offset=drift, junction=junction))
    assert not (result["cut_out"] | result["cut_in"]).any()
    barely = labels(episode(n, offset=-0.8 * np.arange(n) / FPS, opposite=0.02))  # drifts, 2% over the line
    assert not barely["cut_out"].any()


def test_window_is_centred_and_clipped():
    values = np.array([0, 0, 6, 0, 0], dtype=float)
    np.testing.assert_allclose(centred_mean(values, 1), [0, 2, 2, 2, 0])


def test_registry_and_bad_settings():
    assert "primitives" in ANNOTATORS
    assert set(build_annotators(None)) == {"primitives"}
    with pytest.raises(RegistryError, match=r"valid names: .*primitives"):
        build_annotators({"primitivez": {}})
    with pytest.raises(ValueError, match="halt_speed must be >= 0"):
        PrimitiveAnnotator(halt_speed=-1)
    with pytest.raises(ValueError, match="recording rate"):
        PrimitiveAnnotator()(episode(), 0.0)
