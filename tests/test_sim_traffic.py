"""Array traffic: car following, red lights, sudden stops, junctions that keep flowing; pedestrians."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.sim.pedestrians import PedestrianParams, Pedestrians, build_sidewalk_graph
from mtlfd.sim.state import RED, YELLOW, Agents
from mtlfd.sim.town import build_grid_town
from mtlfd.sim.traffic import FAR_M, HEAD_ON_M, Traffic, TrafficParams

DT = 1.0 / 12.0


@pytest.fixture(scope="module")
def town():
    return build_grid_town(seed=0, nx=3, ny=3, block_length=90.0, remove_fraction=0.0)  # 4-way centre


def _traffic(town, n, **params) -> Traffic:
    return Traffic(town, n, TrafficParams(**params), np.random.default_rng(0), ego_lane=0, ego_s=10.0)


def _run(town, tr: Traffic, seconds: float, lights=None):
    for k in range(int(seconds / DT)):
        states = lights if lights is not None else town.light_states(k * DT, 15.0, 3.0, 2.0, 5.0)
        tr.step(DT, states, np.full(len(tr.s), FAR_M), drive_ego=True)


def _run_npcs(town, tr: Traffic, seconds: float):
    """Steps the NPCs only (the ego's row stands where the test put it), on all-green lights."""
    lights = (np.zeros(town.n_lanes, np.int8), np.zeros(town.n_lanes, bool))
    for _ in range(int(seconds / DT)):
        tr.step(DT, lights, np.full(len(tr.s), FAR_M))


def _signalled_lane(town) -> int:
    return next(int(r) for r in town.road_lane_ids if town.junctions[town.junction[r]].signalled)


def test_follower_stops_behind_a_stopped_leader(town):
    tr = _traffic(town, 2, sudden_stop_rate=(0.0, 0.0))
    lane = int(town.road_lane_ids[0])
    tr.lane[:] = lane
    tr.s[:] = [5.0, 40.0, 10.0]
    tr.v[:] = [8.0, 0.0, 8.0]
    tr.stop_timer[1] = 1e9  # the leader stays stopped
    tr.next_lane = tr._choose_next(tr.lane)
    _run(town, tr, 15.0, (np.zeros(town.n_lanes, np.int8), np.zeros(town.n_lanes, bool)))
    gaps = np.diff(np.sort(tr.s)) - 0.5 * (tr.length[:-1] + tr.length[1:])
    assert tr.v[[0, 2]].max() < 0.2 and tr.s[1] == 40.0
    assert gaps.min() > 0.5  # stopped with a gap, no overlap


@pytest.mark.parametrize("head_on", [True, False])
def test_an_npc_stops_short_of_the_ego_facing_it_in_its_lane(town, head_on):
    """An overtaking ego stuck in the opposite lane gets room to swing back; a leader gets the usual gap."""
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane = int(town.road_lane_ids[0])
    tr.lane[:], tr.s[:], tr.v[:] = lane, [60.0, 10.0], [0.0, 8.0]
    tr.next_lane = tr._choose_next(tr.lane)
    tr.ego_on_route = not head_on  # the world sets it False while the ego drives in the opposite lane
    _run_npcs(town, tr, 15.0)
    gap = tr.s[0] - tr.s[1] - 0.5 * (tr.length[0] + tr.length[1])
    assert tr.v[1] < 0.2 and tr.s[0] == 60.0
    # Swinging back one lane at full lock takes ~10 m of road ahead.
    assert (gap > max(HEAD_ON_M, 10.0)) if head_on else (0.5 < gap < 5.0)


def test_vehicles_stop_at_a_red_light(town):
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane = _signalled_lane(town)
    tr.lane[:], tr.s[:], tr.v[:] = lane, [town.length[lane] - 60.0, town.length[lane] - 40.0], 10.0
    tr.next_lane = tr._choose_next(tr.lane)
    red = (np.full(town.n_lanes, RED, np.int8), np.zeros(town.n_lanes, bool))
    _run(town, tr, 20.0, red)
    assert (tr.lane == lane).all() and (tr.v < 0.1).all()
    assert (tr.s < town.length[lane]).all()


@pytest.mark.parametrize(("speed", "keeps"), [(6.0, False), (1.5, True), (0.0, False)])
def test_the_ego_gives_its_grant_back_at_yellow_when_it_can_stop_unless_pulling_away(town, speed, keeps):
    """Moving, it stops for the yellow; pulling away it goes on; standing on its grant (a pedestrian
    in front) it gives it back, since pulling away late reached the line on red."""
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane = _signalled_lane(town)
    tr.lane[:], tr.v[:] = lane, [speed, 0.0]
    tr.s[:] = [town.length[lane] - 14.0, town.length[lane] - 80.0]  # the ego 14 m before its line
    tr.next_lane = tr._choose_next(tr.lane)
    tr.admitted[0] = True  # granted on the last of the green
    yellow = np.full(town.n_lanes, YELLOW, np.int8)
    tr.admit(yellow, np.zeros(town.n_lanes, bool), DT)
    assert bool(tr.admitted[0]) is keeps
    tr.admitted[1], tr.v[1], tr.s[1] = True, speed, town.length[lane] - 40.0  # an NPC keeps its grant
    tr.admit(yellow, np.zeros(town.n_lanes, bool), DT)
    assert tr.admitted[1]


@pytest.mark.parametrize("waiting_row", [0, 1])
def test_a_head_that_waited_at_its_line_may_take_the_yellow_unless_it_is_the_ego(town, waiting_row):
    """NPCs that waited at the line clear the junction on the yellow, as drivers do; the ego waits for
    the next green (pulling away, it reached the line on red)."""
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane, other = _signalled_lane(town), int(town.road_lane_ids[-1])
    tr.lane[:], tr.v[:] = other, 0.0
    tr.s[:] = 5.0
    tr.lane[waiting_row], tr.s[waiting_row] = lane, town.length[lane] - 1.0 - 0.5 * tr.length[waiting_row]
    tr.next_lane = tr._choose_next(tr.lane)
    tr.wait[waiting_row] = 2.0
    tr.update_leaders(np.full(len(tr.s), FAR_M))
    tr.admit(np.full(town.n_lanes, YELLOW, np.int8), np.zeros(town.n_lanes, bool), DT)
    assert bool(tr.admitted[waiting_row]) is (waiting_row != 0)


@pytest.mark.parametrize("facing", [True, False])
def test_an_npc_does_not_enter_a_junction_whose_exit_has_the_ego_facing_it(town, facing):
    """It would stop ``HEAD_ON_M`` short of the ego inside the box and hold up the queue beside the
    ego, which could then not return from its overtake (a standing queue, `stuck`)."""
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane = int(town.road_lane_ids[0])
    tr.lane[1], tr.s[1], tr.v[1] = lane, town.length[lane] - 1.0 - 0.5 * tr.length[1], 0.0
    tr.next_lane = tr._choose_next(tr.lane)
    exit_lane = int(town.successors[tr.next_lane[1]][0])
    tr.lane[0], tr.s[0], tr.v[0] = exit_lane, 18.0, 0.0  # the ego, standing 18 m into the exit
    tr.ego_on_route = not facing  # the world sets it False while the ego drives in the opposite lane
    tr.update_leaders(np.full(len(tr.s), FAR_M))
    tr.admit(np.zeros(town.n_lanes, np.int8), np.zeros(town.n_lanes, bool), DT)
    assert bool(tr.admitted[1]) is not facing


def test_sudden_stops_halt_npcs_for_a_while(town):
    tr = _traffic(town, 20, sudden_stop_rate=(0.5, 0.5), sudden_stop_s=(3.0, 4.0))
    _run(town, tr, 3.0)
    assert (tr.stop_timer[1:] > 0).sum() >= 3


def test_traffic_keeps_flowing_without_overlaps(town):
    tr = _traffic(town, 30)
    moved = np.zeros(len(tr.s), bool)
    max_stopped = 0.0
    for k in range(int(120 / DT)):
        tr.step(DT, town.light_states(k * DT, 15.0, 3.0, 2.0, 5.0), np.full(len(tr.s), FAR_M), drive_ego=True)
        moved |= tr.v > 2.0
        max_stopped = max(max_stopped, float(tr.stopped_for.max()))
        order = np.lexsort((tr.s, tr.lane))
        same = tr.lane[order][1:] == tr.lane[order][:-1]
        gaps = np.diff(tr.s[order]) - 0.5 * (tr.length[order][1:] + tr.length[order][:-1])
        assert (gaps[same] > -0.5).all(), "two vehicles overlap in a lane"
    assert moved.all()
    assert max_stopped < 60.0  # no junction deadlock


def test_too_many_vehicles_for_the_town_is_a_clear_error(town):
    with pytest.raises(ValueError, match="room for about"):
        _traffic(town, 2000)


def test_pedestrians_stay_on_sidewalks_unless_crossing_and_some_cross(town):
    graph = build_sidewalk_graph(town)
    peds = Pedestrians(graph, 40, PedestrianParams(crossing_cost=(1.0, 2.0)), np.random.default_rng(1))
    crossed = np.zeros(40, bool)
    for k in range(int(60 / DT)):
        peds.step(DT, Agents.empty())
        crossed |= peds.crossing
        if k % 6:
            continue  # check the positions twice a second
        on_walk = ~peds.crossing
        d = town.centreline_distance(peds.pos[on_walk])
        half = 0.5 * town.lane_width
        assert (d > half - 0.05).all(), "a pedestrian walks on the road outside a crossing"
        assert (d < half + town.sidewalk_width + 1.6).all()  # within reach of the band (bend corners)
    assert crossed.sum() >= 5


def test_pedestrians_wait_at_the_kerb_for_close_moving_vehicles(town):
    graph = build_sidewalk_graph(town)
    peds = Pedestrians(graph, 60, PedestrianParams(crossing_cost=(1.0, 1.0)), np.random.default_rng(2))
    for _ in range(200):
        peds.step(DT, Agents.empty())
        if peds.crossing.any():
            break
    i = int(np.flatnonzero(peds.crossing)[0])
    peds.pos[i] = graph.nodes[peds.leg_start[i]]
    car = Agents(
        peds.pos[i][None] + 5.0,
        np.zeros(1),
        np.full(1, 8.0),
        np.full(1, 4.5),
        np.full(1, 1.8),
        np.ones(1),
        np.zeros((1, 3), np.uint8),
    )
    before = peds.pos[i].copy()
    peds.step(DT, car)
    assert peds.waiting[i] and np.array_equal(peds.pos[i], before)


def test_a_car_follows_a_slow_turner_still_in_the_mouth_of_another_connector(town):
    """Connectors of one lane diverge from a shared start: the straight-on car must not rear-end a turner."""
    tr = _traffic(town, 1, sudden_stop_rate=(0.0, 0.0))
    lane = int(town.road_lane_ids[0])
    turn, straight = town.successors[lane][0], town.successors[lane][-1]
    assert turn != straight
    tr.lane[:], tr.s[:], tr.v[:] = [turn, lane], [1.0, town.length[lane] - 6.0], [1.0, 6.0]
    tr.next_lane[:] = [town.successors[turn][0], straight]
    tr.update_leaders(np.full(2, FAR_M))
    assert tr.leader[1] == 0 and tr.gap[1] < 5.0
    tr.s[0] = 12.0  # clear of the mouth: no longer in the way
    tr.update_leaders(np.full(2, FAR_M))
    assert tr.leader[1] != 0


def test_each_npc_draws_its_own_stop_rate_and_duration_and_a_few_break_down_mid_block():
    town = build_grid_town(seed=0, nx=3, ny=3, block_length=140.0, remove_fraction=0.0)
    ranges = dict(sudden_stop_rate=(0.01, 0.02), sudden_stop_s=(3.0, 5.0))
    tr = _traffic(town, 60, **ranges, broken_down=(2, 2), broken_down_s=(50.0, 60.0))
    for values, (lo, hi) in (
        (tr.stop_rate[1:], ranges["sudden_stop_rate"]),
        (tr.stop_s[1:], ranges["sudden_stop_s"]),
    ):
        assert ((values >= lo) & (values <= hi)).all() and values.std() > 0.1 * (hi - lo)
    broken = tr.broken
    assert len(broken) == 2 and (tr.v[broken] == 0).all() and (tr.stop_timer[broken] >= 50.0).all()
    assert (tr.s[broken] >= 30.0).all() and (town.length[tr.lane[broken]] - tr.s[broken] >= 45.0).all()
    _run(town, tr, 20.0)
    assert (tr.v[broken] == 0).all()  # still standing 20 s later
    with pytest.raises(ValueError, match=r"traffic.sudden_stop_rate must be a \[lo, hi\] range"):
        TrafficParams(sudden_stop_rate=(0.5, 0.1)).validate()
