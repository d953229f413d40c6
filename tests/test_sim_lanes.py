"""Multi-lane roads (``town.lanes=2``): the lane graph, routes that change lanes, the expert's lane
changes with their cut_out / cut_in labels, and MOBIL lane changes of the NPCs."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.data.annotators import PrimitiveAnnotator
from mtlfd.names import COMMANDS, PRIMITIVES
from mtlfd.plugins import load_builtins
from mtlfd.registries import EXPERTS
from mtlfd.sim.config import SimConfig
from mtlfd.sim.dynamics import EgoState
from mtlfd.sim.expert import BACK, OUT
from mtlfd.sim.planner import change_into, plan_route
from mtlfd.sim.rollout import Demonstrator, demonstrate
from mtlfd.sim.state import GREEN
from mtlfd.sim.town import LEFT, RIGHT, build_grid_town
from mtlfd.sim.traffic import FAR_M, Traffic, TrafficParams
from mtlfd.sim.world import World

load_builtins("sim")  # register at import: the conftest restores registries after every test
TWO_LANES = {"type": "grid", "seed": 0, "nx": 3, "ny": 2, "block_length": 160.0, "lanes": 2}


def _reachable(town, start: int) -> set[int]:
    seen, stack = {start}, [start]
    while stack:
        lane = stack.pop()
        for nxt in list(town.successors[lane]) + [int(x) for x in town.side_lanes[lane] if x >= 0]:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_turns_leave_from_their_lane_and_every_lane_reaches_every_other(seed: int) -> None:
    town = build_grid_town(seed=seed, nx=3, ny=2, block_length=80.0, lanes=2, remove_fraction=0.3)
    assert all(town.successors[lane] for lane in range(town.n_lanes))  # no dead end
    assert _reachable(town, 0) == set(range(town.n_lanes))
    for lane in town.road_lane_ids:
        bend = len(town.junctions[town.junction[lane]].arms) == 2
        turns = {int(town.turn[c]) for c in town.successors[lane]}
        if not bend:  # at a crossing or T: left from the inner lane, right from the outer one
            assert LEFT not in turns or town.lane_rank[lane] == 0
            assert RIGHT not in turns or town.lane_rank[lane] == 1
        left, right = town.side_lanes[lane]
        assert (left >= 0) == (town.lane_rank[lane] == 1) and (right >= 0) == (town.lane_rank[lane] == 0)


def test_a_route_changes_lanes_along_the_road_to_reach_its_turn() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    rng = np.random.default_rng(0)
    for _ in range(50):  # a route whose first road needs a lane change
        start = int(rng.choice(town.road_lane_ids))
        route = plan_route(town, start, 20.0, rng, n_goals=2)
        if route.pending_change(0) >= 0:
            break
    else:
        pytest.fail("no route with a lane change on its first road")
    assert route.start_s[1] == route.start_s[0]  # parallel lanes share their arc length
    turn = route.lanes[route.next_road_step(0)]
    assert town.is_connector[turn] and turn in town.successors[int(route.lanes[1])]
    s = town.length[start] - 10.0  # near the junction the command is the turn after the change
    assert route.command(0, s, 30.0) == town.turn[turn]
    assert route.command(0, 25.0, 30.0) == COMMANDS.index("follow")


def test_a_route_changed_into_a_side_lane_keeps_its_length_and_rejoins_for_its_turn() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    rng = np.random.default_rng(0)
    for start in town.road_lane_ids:
        route = plan_route(town, int(start), 10.0, rng, 1)
        if route.pending_change(0) < 0 and route.next_road_step(0) + 1 < len(route.lanes):
            break
    side = int(next(x for x in town.side_lanes[route.lanes[0]] if x >= 0))
    passed = change_into(route, 0, side)
    assert passed.lanes[1] == side and passed.goal_s == route.goal_s
    rest = list(route.lanes[route.next_road_step(0) + 1 :])  # from the road past the junction on
    assert list(passed.lanes[-len(rest) :]) == rest
    for a, b in zip(passed.lanes[:-1], passed.lanes[1:], strict=True):  # a drivable lane sequence
        assert b in town.successors[a] or town.is_lane_change(int(a), int(b))
    with pytest.raises(ValueError, match="is not a side lane of route lane"):
        change_into(route, 0, int(route.lanes[0]))


def _behind_a_broken_down_car_on_two_lanes() -> tuple[World, float]:
    """A two-lane town world: the ego 10 m into a long route lane with no lane change due, at 3 m/s;
    one NPC stopped for good 35 m ahead of it on that lane; (world, the NPC's arc length)."""
    cfg = SimConfig.from_mapping({"town": TWO_LANES, "n_vehicles": 1, "n_pedestrians": 0, "render": False})
    for seed in range(50):
        world = World(cfg, seed=seed)
        lane = int(world.route.lanes[0])
        if world.town.length[lane] > 150 and world.route.pending_change(0) < 0:
            break
    ln = world.town.lanes[lane]
    x, y = ln.position(10.0, 0.0)
    world.ego = EgoState(float(x), float(y), float(ln.heading_at(10.0)), 3.0)
    t = world.traffic
    t.lane[1], t.s[1], t.v[1], t.stop_timer[1] = lane, 45.0, 0.0, 1e9
    world.route_index = 0
    world.refresh()
    return world, 45.0


def test_the_expert_passes_a_stopped_car_through_a_side_lane_in_its_own_direction() -> None:
    """On two lanes per direction it passes by a lane change, never entering the opposite lane."""
    world, car_s = _behind_a_broken_down_car_on_two_lanes()
    expert = EXPERTS.build({"type": "rule_based"})
    for _ in range(6 * 20):
        controls = expert(world)
        for _ in range(2):
            assert not world.step(controls, 1 / 12).collision
            assert not world.in_opposite_lane
    assert expert.side_passes == 1 and expert.overtakes == 0
    assert world.route_s > car_s + 10.0  # past the car


def _episode_with_a_lane_change() -> tuple[list, int]:
    """An empty two-lane town episode whose route changes lanes; (records, seed)."""
    cfg = {"town": TWO_LANES, "n_vehicles": 0, "n_pedestrians": 0, "render": False}
    for seed in range(20):
        records = list(demonstrate(cfg, seed=seed, max_frames=400))
        if any(r.manoeuvre == OUT for r in records):
            return records, seed
    pytest.fail("no episode with a lane change in 20 seeds")


def test_the_expert_changes_lanes_with_cut_out_then_cut_in_and_no_turn_label() -> None:
    records, _ = _episode_with_a_lane_change()
    assert all(not r.done_reason or r.done_reason in ("goal", "timeout") for r in records)
    manoeuvre = np.array([r.manoeuvre for r in records])
    first_out = int(np.argmax(manoeuvre == OUT))
    assert (manoeuvre[first_out:] == BACK).any()  # out of the lane, then settling in the new one
    arrays = {
        "controls": np.stack([r.controls for r in records]),
        "speed": np.array([r.speed for r in records]),
        "command": np.array([r.command for r in records]),
        "in_junction": np.array([r.in_junction for r in records]),
        "manoeuvre": manoeuvre,
        "affordances": np.stack([r.affordances for r in records]),
    }
    labels = PrimitiveAnnotator()(arrays, fps=6.0)
    cut_out, cut_in = (labels[:, PRIMITIVES.index(p)] for p in ("cut_out", "cut_in"))
    assert cut_out.any() and cut_in.any() and np.argmax(cut_out) < np.argmax(cut_in)
    near_junction = np.convolve(arrays["in_junction"].astype(float), np.ones(19), mode="same") > 0
    turns = labels[:, PRIMITIVES.index("turn_left")] | labels[:, PRIMITIVES.index("turn_right")]
    assert not (turns & ~near_junction).any()  # a lane change is no turn


def _two_lane_traffic(rows: dict[int, tuple[int, float, float]], stopped: tuple[int, ...] = ()) -> Traffic:
    """Traffic on the two-lane town with the given rows placed by hand: {row: (lane, s, speed)}."""
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    params = TrafficParams(sudden_stop_rate=(0.0, 0.0), broken_down=(0, 0))
    traffic = Traffic(town, len(rows), params, np.random.default_rng(0), 0, 0.0)
    far = town.road_lane_ids[-1]
    traffic.lane[0], traffic.s[0], traffic.v[0] = far, 1.0, 0.0  # the ego, out of the way
    for row, (lane, s, v) in rows.items():
        traffic.lane[row], traffic.s[row], traffic.v[row] = lane, s, v
    traffic.stop_timer[list(stopped)] = 1e9
    traffic.next_lane = traffic._choose_next(traffic.lane)
    traffic.change_cooldown[:] = 0.0
    return traffic


def _step(traffic: Traffic, seconds: float, dt: float = 0.1) -> list[np.ndarray]:
    lights = (np.full(traffic.town.n_lanes, GREEN, np.int8), np.zeros(traffic.town.n_lanes, bool))
    poses = []
    for _ in range(round(seconds / dt)):
        traffic.step(dt, lights, np.full(len(traffic.s), FAR_M), drive_ego=False)
        poses.append(traffic.poses()[0].copy())
    return poses


def _outer_lane(town) -> int:
    return int(
        next(lane for lane in town.road_lane_ids if town.lane_rank[lane] == 1 and town.length[lane] > 120)
    )


def test_an_npc_behind_a_stopped_car_changes_lanes_smoothly() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    outer = _outer_lane(town)
    traffic = _two_lane_traffic({1: (outer, 15.0, 8.0), 2: (outer, 60.0, 0.0)}, stopped=(2,))
    poses = _step(traffic, 8.0)
    inner = int(town.side_lanes[outer, 0])
    assert traffic.lane_changes == 1 and traffic.lane[1] in (inner, *town.successors[inner])
    assert abs(traffic.lat[1]) < 1e-9  # on the new lane's centre after lane_change_s
    jumps = np.linalg.norm(np.diff(np.stack(poses)[:, 1], axis=0), axis=1)
    assert jumps.max() < 12.0 * 0.1 + 0.05  # no sideways jump: at most what it drives in a step


def test_an_npc_does_not_change_into_a_car_beside_it() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    outer = _outer_lane(town)
    inner = int(town.side_lanes[outer, 0])
    beside = {1: (outer, 30.0, 6.0), 2: (outer, 45.0, 0.0), 3: (inner, 28.0, 6.0)}
    traffic = _two_lane_traffic(beside, stopped=(2,))
    traffic.update_leaders(np.full(len(traffic.s), FAR_M))
    assert len(traffic.change_lanes(0.1)) == 0  # row 3 is beside it: unsafe
    traffic = _two_lane_traffic({**beside, 3: (inner, 90.0, 6.0)}, stopped=(2,))
    traffic.update_leaders(np.full(len(traffic.s), FAR_M))
    assert traffic.change_lanes(0.1).tolist() == [1]


def test_npcs_change_lanes_in_two_lane_traffic_and_the_expert_drives_through() -> None:
    demo = Demonstrator({"town": TWO_LANES, "n_vehicles": 40, "n_pedestrians": 0, "render": False}, 1, 400)
    records = list(demo)
    assert demo.world.traffic.lane_changes > 0
    assert records[-1].done_reason in ("goal", "timeout")


def test_npcs_behind_the_waiting_ego_leave_it_a_slot_in_the_side_lane() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    outer = _outer_lane(town)
    inner = int(town.side_lanes[outer, 0])
    traffic = _two_lane_traffic({1: (inner, 40.0, 5.0)})
    traffic.lane[0], traffic.s[0], traffic.v[0] = outer, 70.0, 0.0  # the ego, waiting to change
    traffic.ego_merge_lane, traffic.ego_merge_s = inner, 70.0
    _step(traffic, 10.0)
    room = traffic.s[0] - traffic.s[1] - 0.5 * (traffic.length[0] + traffic.length[1])
    assert traffic.v[1] < 0.1 and room > 7.0  # it stopped short of the slot beside the ego
    traffic.ego_merge_lane = -1  # the ego is in: it drives on
    _step(traffic, 5.0)
    assert traffic.s[1] > 70.0 or traffic.lane[1] != inner


@pytest.mark.parametrize(("claim_s", "admitted"), [(None, {2}), (12.0, {1})])
def test_a_long_waiting_turner_claims_its_movement(claim_s: float | None, admitted: set[int]) -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    left = next(
        c for c in np.flatnonzero(town.is_connector) if town.turn[c] == LEFT and town.conflicts[c].any()
    )
    straight = next(c for c in np.flatnonzero(town.conflicts[left]) if town.turn[c] != LEFT)
    feeder = {int(c): lane for lane in town.road_lane_ids for c in town.successors[lane]}
    a, b = feeder[int(left)], feeder[int(straight)]
    traffic = _two_lane_traffic({1: (a, town.length[a] - 3.0, 0.0), 2: (b, town.length[b] - 4.0, 2.0)})
    traffic.p = TrafficParams(sudden_stop_rate=(0.0, 0.0), broken_down=(0, 0), claim_s=claim_s)
    traffic.next_lane[1], traffic.next_lane[2] = left, straight
    traffic.wait[1] = 20.0  # the left turner has waited 20 s at its line
    traffic.update_leaders(np.full(len(traffic.s), FAR_M))
    lights = np.full(town.n_lanes, GREEN, np.int8)
    traffic.admit(lights, np.zeros(town.n_lanes, bool), 0.1)
    assert set(np.flatnonzero(traffic.admitted[1:3]) + 1) == admitted


def test_a_car_moving_over_follows_and_is_followed_in_both_lanes() -> None:
    town = build_grid_town(**{k: v for k, v in TWO_LANES.items() if k != "type"})
    outer = _outer_lane(town)
    inner = int(town.side_lanes[outer, 0])
    # row 1 has just pulled out of the outer lane, from behind row 2 standing there; row 3 follows
    traffic = _two_lane_traffic({1: (inner, 20.0, 7.0), 2: (outer, 32.0, 0.0), 3: (outer, 8.0, 7.0)}, (2,))
    traffic.lat[1] = town.lane_width  # still over the outer lane, right of its new lane's centre
    traffic.update_leaders(np.full(len(traffic.s), FAR_M))
    assert traffic.leader[1] == 2 and traffic.leader[3] == 1
    traffic.lat[1] = 0.5  # moved over: the lanes are separate again
    traffic.update_leaders(np.full(len(traffic.s), FAR_M))
    assert traffic.leader[1] != 2 and traffic.leader[3] == 2
