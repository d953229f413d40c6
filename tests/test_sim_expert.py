"""The rule-based expert on constructed scenes (overtaking) and, slow, on full episodes."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.data.annotators import PrimitiveAnnotator
from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.plugins import load_builtins
from mtlfd.registries import EXPERTS
from mtlfd.sim.affordances import affordances
from mtlfd.sim.config import SimConfig
from mtlfd.sim.dynamics import LENGTH_M, EgoState
from mtlfd.sim.expert import BACK, EXPERT_VERSION, KEEP
from mtlfd.sim.noise import DartNoise, NoiseParams
from mtlfd.sim.rollout import demonstrate
from mtlfd.sim.state import RED
from mtlfd.sim.town import build_grid_town
from mtlfd.sim.world import World

load_builtins("sim")  # register at import: the conftest restores registries after every test
LONG = {"town": {"type": "grid", "seed": 0, "nx": 3, "ny": 2, "block_length": 160.0}, "render": False}


def test_every_lane_reaches_every_other_for_many_seeds():
    for seed in range(6):
        town = build_grid_town(seed=seed, nx=3, ny=2, block_length=80.0, remove_fraction=0.3)
        for start in (0, town.n_lanes // 2):
            seen, stack = {start}, [start]
            while stack:
                for nxt in town.successors[stack.pop()]:
                    if nxt not in seen:
                        seen.add(nxt)
                        stack.append(nxt)
            assert len(seen) == town.n_lanes


def _behind_a_broken_down_car(n_vehicles: int = 1) -> World:
    """The ego at 10 m along its first route lane at 3 m/s; one NPC stopped for good at 35 m on it
    (any others are left where the world put them)."""
    world = World(SimConfig.from_mapping({**LONG, "n_vehicles": n_vehicles, "n_pedestrians": 0}), seed=0)
    lane = int(world.route.lanes[0])
    ln = world.town.lanes[lane]
    x, y = ln.position(10.0, 0.0)
    world.ego = EgoState(float(x), float(y), float(ln.heading_at(10.0)), 3.0)
    t = world.traffic
    t.lane[1], t.s[1], t.v[1], t.stop_timer[1] = lane, 35.0, 0.0, 1e9
    world.route_index = 0
    world.refresh()
    return world


def test_expert_overtakes_a_stopped_car_through_the_opposite_lane():
    world = _behind_a_broken_down_car()
    expert = EXPERTS.build({"type": "rule_based"})
    lateral = []
    for _ in range(30 * 6):
        controls = expert(world)
        assert -1 <= controls[0] <= 1 and 0 <= controls[1] <= 1 and 0 <= controls[2] <= 1
        for _ in range(2):
            events = world.step(controls, 1 / 12)
            assert not events.collision and not events.offroad
        lateral.append(world.lateral)
        if world.route_index > 0 or world.lane_s > 60.0:
            break
    assert expert.overtakes == 1
    assert min(lateral) < -2.0  # it used the opposite lane
    assert world.route_index > 0 or world.lane_s > 35.0 + 8.0  # and got past


def test_expert_does_not_swing_out_into_a_car_standing_beside_it_in_the_opposite_lane():
    """A car waiting at its line in the opposite lane, its centre just behind the ego's, is not behind
    the ego yet: the ego starts to swing out only with its rear past that car's (swinging out with
    them side by side, the ego ran into one)."""
    world = _behind_a_broken_down_car(n_vehicles=2)
    t, town = world.traffic, world.town
    opp = int(town.opposite[world.route.lanes[0]])
    t.lane[2], t.s[2], t.v[2], t.stop_timer[2] = opp, town.length[opp] - 10.0 + 1.0, 0.0, 1e9
    world.refresh()
    its_rear = 10.0 - 1.0 + 0.5 * t.length[2]  # along the ego's lane
    expert = EXPERTS.build({"type": "rule_based"})
    for _ in range(30 * 6):
        controls = expert(world)
        if expert.manoeuvre != KEEP:
            assert world.lane_s - 0.5 * LENGTH_M > its_rear
        for _ in range(2):
            assert not world.step(controls, 1 / 12).collision
        if world.route_index > 0 or world.lane_s > 60.0:
            break
    assert expert.overtakes == 1


def test_expert_waits_behind_a_stopped_car_when_overtaking_is_off():
    world = _behind_a_broken_down_car()
    expert = EXPERTS.build({"type": "rule_based", "overtake": False})
    for _ in range(6 * 15):
        controls = expert(world)
        for _ in range(2):
            assert not world.step(controls, 1 / 12).collision
    assert world.ego.speed < 0.2 and 20.0 < world.lane_s < 35.0 - 4.0
    assert abs(world.lateral) < 0.3


def test_broken_down_car_scene_labels_cut_out_then_cut_in_and_no_turn():
    """The labels of the overtake come from the clean action and the manoeuvre, under noisy driving."""
    world = _behind_a_broken_down_car()
    expert = EXPERTS.build({"type": "rule_based"})
    noise = DartNoise(NoiseParams(onset_rate=(0.5, 0.5), steer_share=1.0), np.random.default_rng(3))
    keys = PrimitiveAnnotator.inputs
    frames: dict[str, list] = {k: [] for k in keys}
    for _ in range(30 * 6):
        clean = expert(world)
        values, _ = affordances(world)
        frame = dict(controls=clean, speed=world.ego.speed, command=world.command(), affordances=values)
        frame.update(in_junction=world.in_junction, manoeuvre=expert.manoeuvre)
        for key in keys:
            frames[key].append(frame[key])
        executed, _ = noise(clean, 1 / 6)
        for _ in range(2):
            assert not world.step(executed, 1 / 12).collision
        if world.route_index > 0 or (world.lane_s > 60.0 and expert.manoeuvre == KEEP):
            break
    arrays = {k: np.stack([np.asarray(v) for v in frames[k]]) for k in keys}
    labels = PrimitiveAnnotator()(arrays, 6.0)
    cut_out, cut_in = (np.flatnonzero(labels[:, PRIMITIVES.index(n)]) for n in ("cut_out", "cut_in"))
    assert len(cut_out) and len(cut_in) and cut_out.max() < cut_in.min()
    turns = labels[:, PRIMITIVES.index("turn_left")] | labels[:, PRIMITIVES.index("turn_right")]
    assert not (turns & ~arrays["in_junction"]).any()


@pytest.mark.slow
def test_expert_reaches_its_goal_at_default_density():
    reasons = [list(demonstrate({"render": False}, seed=seed))[-1].done_reason for seed in range(2000, 2005)]
    assert reasons.count("goal") >= 4, reasons
    assert "collision" not in reasons


def test_an_expert_version_other_than_the_current_one_is_refused():
    expected = f"expert.version is 1, but this rule_based expert is version {EXPERT_VERSION}"
    with pytest.raises(ValueError, match=expected):
        EXPERTS.build({"type": "rule_based", "version": 1})


def _behind_a_queue_at_a_red_light(gap_in_queue: bool = False) -> tuple[World, float]:
    """The ego 45 m before a red light (fixed-time signals) behind two cars standing at the line.

    With ``gap_in_queue`` the ego starts 100 m before the line on a block of at least 110 m and a
    third car stands 60 m before it for 15 s: the tail of the queue, behind a gap of ~40 m,
    outside the junction's 45 m.
    """
    cfg = SimConfig.from_mapping(
        {"render": False, "n_vehicles": 3, "n_pedestrians": 0, "lights": {"actuated": False}}
    )
    for seed in range(50):
        world = World(cfg, seed=seed)
        town, lane = world.town, int(world.route.lanes[0])
        long_enough = not gap_in_queue or town.length[lane] >= 110.0
        if town.junctions[town.junction[lane]].signalled and world.route.lanes.size > 1 and long_enough:
            break
    signals, junction, movement = world.signals, town.junction[lane], int(world.route.lanes[1])
    for clock in np.arange(0.0, 2 * signals.p.period, 0.5):  # a moment with >= 12 s of red ahead
        signals.clock[junction] = clock
        red_now = signals.states()[0][movement] == RED
        signals.clock[junction] = (clock + 12.0) % (2 * signals.p.period)
        if red_now and signals.states()[0][movement] == RED:
            signals.clock[junction] = clock
            break
    length = float(town.length[lane])
    ln = town.lanes[lane]
    ego_s = length - (100.0 if gap_in_queue else 45.0)
    x, y = ln.position(ego_s, 0.0)
    world.ego = EgoState(float(x), float(y), float(ln.heading_at(ego_s)), 4.0)
    t = world.traffic
    third = length - 60.0 if gap_in_queue else 5.0
    t.lane[1:], t.s[1:], t.v[1:], t.stop_timer[1:] = lane, [length - 5.5, length - 13.0, third], 0.0, 0.0
    if gap_in_queue:
        t.stop_timer[3] = 15.0  # the tail stands for a while (a sudden stop) before closing up
    else:
        t.lane[3] = int(town.road_lane_ids[town.road_lane_ids != lane][0])  # the third parked elsewhere
    t.next_lane[1:3] = movement  # the queue goes the ego's way, on the same red
    world.route_index = 0
    world.refresh()
    return world, length


@pytest.mark.parametrize(
    "gap_in_queue, last_car_s, back_m",
    [(False, 13.0, 10.0), (True, 60.0, 12.0)],  # behind the queue; behind its tail, 40 m short of it
)
def test_a_stopped_queue_at_a_red_light_is_not_overtaken(gap_in_queue, last_car_s, back_m):
    """Nor is the stopped tail of one with a gap in it: the queue moves off as one at green, and an
    ego beside it has no slot to return to (it ended standing head-on with oncoming cars)."""
    world, length = _behind_a_queue_at_a_red_light(gap_in_queue)
    expert = EXPERTS.build({"type": "rule_based"})
    for _ in range(6 * 10):
        controls = expert(world)
        for _ in range(2):
            assert not world.step(controls, 1 / 12).collision
        assert expert.manoeuvre == KEEP and world.lateral > -1.0
    assert world.lights[world.route.lanes[1]] == RED and world.ego.speed < 0.2  # it waits in the queue
    assert length - last_car_s - back_m < world.lane_s < length - last_car_s - 4.0


@pytest.mark.parametrize("scene", ["broken_down", "queue_at_red", "queue_with_gap"])
def test_lead_passable_marks_the_cars_the_expert_passes_not_those_it_waits_behind(scene):
    """The label is the expert's pass rule: 1 behind a broken-down car mid-block (within 25 m), 0
    behind a queue held at a red light, also at the tail of one with a gap in it."""
    if scene == "broken_down":
        world = _behind_a_broken_down_car()
    else:
        world, _ = _behind_a_queue_at_a_red_light(gap_in_queue=scene == "queue_with_gap")
    expert = EXPERTS.build({"type": "rule_based"})
    for _ in range(6 * 15):  # drive up to within 20 m of the car ahead
        if world.traffic.gap[0] < 20.0:
            break
        controls = expert(world)
        for _ in range(2):
            world.step(controls, 1 / 12)
    assert world.traffic.gap[0] < 20.0
    assert expert.overtakes == int(scene == "broken_down")  # what the expert does with such a car
    values, mask = affordances(world)
    passable = AFFORDANCES.index("lead_passable")
    assert mask[passable] and values[passable] == float(scene == "broken_down")


def test_a_returning_ego_drops_back_behind_a_car_driving_beside_it():
    """Returning from the opposite lane beside a car that drives on at the limit, the ego brakes to
    merge in behind it; keeping abreast, it never found the merge clear before the block ended."""
    world = _behind_a_broken_down_car()
    lane = int(world.route.lanes[0])
    ln, width = world.town.lanes[lane], world.town.lane_width
    x, y = ln.position(30.0, -width)
    world.ego = EgoState(float(x), float(y), float(ln.heading_at(30.0)), 9.0)
    t = world.traffic
    t.lane[1], t.s[1], t.v[1], t.stop_timer[1] = lane, 28.0, 9.0, 0.0  # beside it, 2 m back
    t.speed_factor[1], t.stop_rate[1] = 1.0, 0.0  # it drives on at the limit
    world.refresh()
    assert world.in_opposite_lane
    expert = EXPERTS.build({"type": "rule_based"})
    expert.state = BACK  # as after an aborted pass
    for _ in range(6 * 5):  # 5 s of 1/6 s control periods
        controls = expert(world)
        for _ in range(2):
            assert not world.step(controls, 1 / 12).collision
    assert not world.in_opposite_lane and abs(world.lateral) < 1.0  # back in its own lane within 5 s
    assert world.lane_s < t.s[1] - 0.5 * (t.length[1] + 4.5)  # behind the car


def test_npcs_behind_an_ego_waiting_in_the_opposite_lane_leave_it_a_slot():
    """Standing in the opposite lane after an overtake, the ego is let back in: a car coming up behind
    in its own lane stops short of the slot beside it. Expert 7 stood beside a queue that moved up as
    one, never clear to return, until `stuck`."""
    world = _behind_a_broken_down_car(n_vehicles=2)
    lane = int(world.route.lanes[0])
    ln, width = world.town.lanes[lane], world.town.lane_width
    x, y = ln.position(60.0, -width)
    world.ego = EgoState(float(x), float(y), float(ln.heading_at(60.0)), 0.0)
    t = world.traffic
    t.s[1] = 80.0  # the broken-down car, 20 m ahead of the ego
    t.lane[2], t.s[2], t.v[2], t.stop_timer[2], t.stop_rate[2] = lane, 20.0, 8.0, 0.0, 0.0
    world.refresh()
    assert world.in_opposite_lane
    for _ in range(12 * 10):
        world.step(np.array([0.0, 0.0, 1.0], np.float32), 1 / 12)
    assert t.ego_merge_lane == lane and abs(t.ego_merge_s - world.lane_s) < 1e-9
    room = world.lane_s - t.s[2] - 0.5 * (t.length[2] + 4.5)
    assert t.v[2] < 0.1 and room > 7.0  # it stopped short of the slot, not behind the car ahead


DEADLOCK_EPISODES = {
    # suite, traffic tier, seed, town, episode index: v6 waited to merge back wholly in the opposite
    # lane, crept up to an oncoming car that waited for it, and stood nose to nose with it
    "nose_to_nose": ("town", "paper", 0, "heldout", 0),
    # v7 stood beside a queue that moved up as one (now its NPCs let it in) ...
    "packed_queue": ("town", "paper", 24, "heldout", 0),
    "packed_queue_dense": ("town_full", "dense", 101, "heldout", 11),
    # ... or an NPC turned in to face it, stopped in the box and held the queue beside it at its line
    "blocked_box": ("town_full", "dense", 100, "heldout2", 6),
    # ... or, with a car following 1.5 s behind it, it waited up to a few metres from its own line,
    # then had no room to turn in before it
    "line_ahead": ("town_full", "regular", 114, "heldout", 4),
    "line_ahead_2": ("town_full", "regular", 114, "heldout2", 10),
}


def _expert_episode(suite_name: str, traffic: str, seed: int, town: str, index: int):
    """Drives one benchmark episode with the expert: (its result row, the expert)."""
    from mtlfd.dagger.select import SelectConfig, compose_suites
    from mtlfd.eval import simlink
    from mtlfd.eval.policy import ExpertPolicy
    from mtlfd.eval.runner import run_episode
    from mtlfd.registries import SUITES

    cell = f"suite.cells=[[navigation_dynamic,{traffic}]]"
    overrides = (f"suite={suite_name}", f"suite.seeds=[{seed}]", f"suite.episodes={index + 1}", cell)
    cfg = compose_suites(SelectConfig(first=0, suites={"cell": overrides}))["cell"]
    suite = SUITES.build(cfg["suite"], sim={**cfg["sim"], "render": False})
    spec = next(s for s in suite.episodes if s.town == town and s.index == index)
    policy = ExpertPolicy()
    return run_episode(policy, spec, simlink.make_env(spec.sim)).row, policy._expert


@pytest.mark.slow
@pytest.mark.parametrize("episode", DEADLOCK_EPISODES.values(), ids=DEADLOCK_EPISODES.keys())
def test_the_overtake_return_deadlock_episodes_reach_their_goal(episode):
    """Every episode an expert version ended `stuck` in the opposite lane now reaches its goal, and
    still overtakes on the way."""
    row, expert = _expert_episode(*episode)
    assert row["end_reason"] == "goal", row["end_reason"]
    assert expert.overtakes >= 1


@pytest.mark.slow
def test_the_ego_does_not_pull_away_on_a_yellow_it_would_reach_the_line_on_red():
    """town_full's one red-light entry of expert 7: admitted on green, it stood at its line for a
    pedestrian, held its grant through the yellow, pulled away as the pedestrian cleared and crossed
    the line on red. Standing on a grant at yellow it now gives it back."""
    row, _ = _expert_episode("town_full", "dense", 100, "heldout", 3)
    assert row["red_light"] == 0.0 and row["end_reason"] == "goal"
