"""Signal controllers: fixed-time equals the town's clock; actuated rests, skips and gaps out."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.sim.signals import LightParams, Signals
from mtlfd.sim.state import GREEN, RED, YELLOW
from mtlfd.sim.town import STRAIGHT, build_grid_town

DT = 1.0 / 12.0


@pytest.fixture(scope="module")
def town():
    return build_grid_town(seed=0)


def _junction_and_approaches(town):
    """The first signalled junction, and one straight-on road lane per phase (arm parity) feeding it."""
    j = next(k for k, jn in enumerate(town.junctions) if jn.signalled)
    roads = [r for r in town.road_lane_ids if town.junction[r] == j]
    by_parity = {int(town.arm[r]) % 2: r for r in roads}
    return j, by_parity


def _straight_next(town, lane):
    return next(c for c in town.successors[lane] if town.turn[c] == STRAIGHT)


def _run(signals, town, vehicles, seconds):
    """Advances ``seconds`` with vehicles (lane, metres before the line) standing still; yields states."""
    lane = np.array([v[0] for v in vehicles], np.int64)
    s = np.array([town.length[v[0]] - v[1] for v in vehicles])
    nxt = np.array([_straight_next(town, v[0]) for v in vehicles], np.int64)
    for _ in range(int(seconds / DT)):
        signals.advance(DT, lane, s, np.zeros(len(lane), bool), nxt)
        yield signals.states()[0]


def test_fixed_time_matches_the_town_clock(town):
    p = LightParams(actuated=False)
    signals = Signals(town, p)
    for k in range(1, 700):
        signals.advance(DT, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool), np.zeros(0, np.int64))
        expected = town.light_states(k * DT, p.green_s, p.yellow_s, p.all_red_s, p.left_s)[0]
        assert (signals.states()[0] == expected).all()


def test_actuated_green_rests_without_cross_traffic_and_skips_unused_turn_interval(town):
    j, lanes = _junction_and_approaches(town)
    p = LightParams()
    signals = Signals(town, p)
    signals.clock[j] = 0.0  # phase 0 opens with its protected-turn interval
    states = list(_run(signals, town, [(lanes[0], 10.0)], 120.0))
    own = np.array([st[lanes[0]] for st in states])
    assert own[0] == GREEN  # nobody turns: the straight-on green comes at once
    assert (own == GREEN).all()  # and it never ends while the crossing street is empty
    assert all(st[lanes[1]] == RED for st in states)


def test_actuated_green_gaps_out_for_a_waiting_crossing_vehicle(town):
    j, lanes = _junction_and_approaches(town)
    p = LightParams()
    signals = Signals(town, p)
    signals.clock[j] = p.left_s  # phase 0 green starts; its approaches are empty
    states = [st[lanes[1]] for st in _run(signals, town, [(lanes[1], 5.0)], 2 * p.period)]
    first_green = states.index(GREEN) * DT
    # min green, then yellow and all-red, then the crossing phase (its turn interval skipped)
    # (each of the two jumps spends one step)
    assert first_green == pytest.approx(p.min_green_s + p.yellow_s + p.all_red_s, abs=4 * DT)
    assert YELLOW not in states[: states.index(GREEN)]


def test_bad_timings_fail_with_one_sentence():
    with pytest.raises(ValueError, match="min_green_s <= green_s"):
        LightParams(min_green_s=20.0).validate()
    with pytest.raises(ValueError, match=">= 0"):
        LightParams(all_red_s=-1.0).validate()


def test_signal_heads_show_green_turn_arrows_only_in_the_protected_interval():
    from mtlfd.sim.config import SimConfig
    from mtlfd.sim.world import World

    world = World(SimConfig.from_mapping({"n_vehicles": 0, "n_pedestrians": 0}), seed=0)
    p = world.signals.p
    parity = world.town.arm[world._light_lanes] % 2  # the phase each head's approach belongs to

    world.signals.clock[:] = 0.5 * p.left_s  # phase 0, protected turns
    world.lights = world.signals.states()[0]
    lights = world.snapshot().lights
    arrows = lights.lit_arrows()
    assert arrows[parity == 0].any(axis=1).all()  # every phase-0 approach has a turn it may take
    assert (lights.state[parity == 0] == RED).all()  # ... while straight-on waits
    assert not arrows[parity == 1].any()  # the crossing phase is red, turns included

    world.signals.clock[:] = p.left_s + 0.5 * p.green_s  # phase 0, green for every movement
    world.lights = world.signals.states()[0]
    lights = world.snapshot().lights
    assert (lights.state[parity == 0] == GREEN).all() and not lights.lit_arrows().any()
