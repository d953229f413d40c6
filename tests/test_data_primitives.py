"""The primitive annotator on constructed control / lane sequences with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.data.annotators import PrimitiveAnnotator, build_annotators, centred_mean
from mtlfd.names import AFFORDANCES, COMMANDS, MANOEUVRES, PRIMITIVES
from mtlfd.registries import ANNOTATORS
from mtlfd.registry import RegistryError

FPS = 6.0


def episode(
    n=30, steer=0.0, throttle=0.0, brake=0.0, speed=8.0, command="follow", opposite=0.0, junction=False,
    manoeuvre="keep",
):  # fmt: skip
    """Arrays for an n-frame episode; each argument is a scalar or a length-n sequence."""

    def col(value, dtype=np.float32):
        return np.broadcast_to(np.asarray(value, dtype=dtype), (n,)).copy()

    def codes(value, names):
        return col(np.vectorize(names.index)(np.asarray(value)), np.int8)

    affordances = np.zeros((n, len(AFFORDANCES)), np.float32)
    affordances[:, AFFORDANCES.index("opposite_lane_fraction")] = col(opposite)
    return {
        "controls": np.stack([col(steer), col(throttle), col(brake)], axis=1),
        "speed": col(speed),
        "command": codes(command, COMMANDS),
        "manoeuvre": codes(manoeuvre, MANOEUVRES),
        "affordances": affordances,
        "in_junction": col(junction, bool),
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


def test_a_turn_needs_the_route_to_turn_and_the_clean_steer_to_follow():
    only(labels(episode(steer=-0.5, command="left", junction=True)), "turn_left")
    only(labels(episode(steer=0.6, command="right", junction=True)), "turn_right")
    only(
        labels(episode(steer=0.05, command="right", junction=True)), "do_nothing"
    )  # entering, wheels straight
    only(labels(episode(steer=0.6, command="right", junction=False)), "do_nothing")  # a noise correction
    only(labels(episode(steer=-0.5, command="straight", junction=True)), "do_nothing")


def test_overtake_cuts_out_then_back_in_from_the_manoeuvre():
    n = 60
    opposite = np.concatenate(
        [np.zeros(10), np.linspace(0, 1, 10), np.ones(20), np.linspace(1, 0, 10), np.zeros(10)]
    )
    manoeuvre = np.array(["keep"] * 10 + ["out"] * 30 + ["back"] * 14 + ["keep"] * 6)
    result = labels(episode(n, opposite=opposite, manoeuvre=manoeuvre, steer=-0.3))
    assert result["cut_out"][10:19].all() and not result["cut_out"][20:].any()
    assert result["cut_in"][40:54].all() and not result["cut_in"][:40].any()
    assert result["do_nothing"][20:40].all() and result["do_nothing"][:10].all()
    assert not (result["turn_left"] | result["turn_right"]).any()  # a pull-out is not a turn


def test_a_noise_swerve_over_the_centre_line_is_not_a_cut():
    swing = np.where((np.arange(30) >= 10) & (np.arange(30) < 16), 0.3, 0.0)
    only(labels(episode(opposite=swing, steer=np.where(swing > 0, 0.5, 0.0))), "do_nothing")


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


def test_annotators_without_primitives_are_refused_before_any_episode() -> None:
    ANNOTATORS.register("harsh", PrimitiveAnnotator)  # a user label (the conftest unregisters it)
    with pytest.raises(ValueError, match=r"annotators \['harsh'\] lack 'primitives', which every dataset"):
        build_annotators({"harsh": {}})
    with pytest.raises(ValueError, match=r"annotator 'primitives' has no option 'windw_s'; its options"):
        build_annotators({"primitives": {"windw_s": 1.0}})
