"""The privileged world: town + traffic + pedestrians + signals + the ego and its route, stepped together.

One :meth:`World.step` is one physics sub-step (``1 / sim_hz`` s): the ego moves by the bicycle model,
its lane position is tracked along the route and written into traffic row 0, pedestrians on the road
become stopped obstacles for every vehicle whose path they block, the NPCs move, the pedestrians
walk, and collisions / leaving the road / reaching the goal are detected.

Random streams: one ``SeedSequence(seed)`` spawns independent generators for the ego's start and
route, the traffic and the pedestrians, so the same seed gives the same episode in any process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtlfd.sim import dynamics
from mtlfd.sim.config import SimConfig, get_sidewalks, get_town
from mtlfd.sim.dynamics import LENGTH_M, WIDTH_M, EgoState
from mtlfd.sim.pedestrians import PED_SIZE_M, Pedestrians
from mtlfd.sim.planner import Route, change_into, plan_route
from mtlfd.sim.signals import Signals
from mtlfd.sim.state import GREEN, RED, Agents, TrafficLights, WorldSnapshot
from mtlfd.sim.town import LEFT, RIGHT
from mtlfd.sim.traffic import FAR_M, Traffic

#: RGB of the ego car in sensor images.
EGO_COLOR = np.array([[250, 250, 40]], np.uint8)

#: Metres ahead within which a pedestrian on the road stops a vehicle.
PED_LOOKAHEAD_M = 25.0

#: m/s below which the ego counts as waiting to merge (into a side lane for its turn, or back into
#: its own lane from an overtake), so that the NPCs behind the slot beside it let it in.
MERGE_WAIT_MS = 3.0


@dataclass
class Events:
    """What happened in the last step (strings empty / False when nothing did)."""

    collision: str = ""  # "vehicle" or "pedestrian"
    offroad: bool = False
    goal: bool = False
    stuck: bool = False

    @property
    def done_reason(self) -> str:
        """The termination reason ("collision", "offroad", "goal", "stuck") or ""."""
        if self.collision:
            return "collision"
        if self.offroad:
            return "offroad"
        if self.goal:
            return "goal"
        return "stuck" if self.stuck else ""


class World:
    """One episode's world.

    Args:
        cfg: the validated simulator config.
        seed: the episode seed.
    """

    def __init__(self, cfg: SimConfig, seed: int) -> None:
        self.cfg = cfg
        self.town = town = get_town(cfg.town)
        route_ss, traffic_ss, ped_ss = np.random.SeedSequence(seed).spawn(3)
        rng = np.random.default_rng(route_ss)
        roads = town.road_lane_ids
        start_lane = int(rng.choice(roads))
        # 10 m past the lane's start to 30 m before its end; a short block's lane (block_length near
        # its minimum, found by benchmarks/sim_fuzz.py) is shorter than 40 m: start 10 m in, or midway
        low = min(10.0, 0.5 * float(town.length[start_lane]))
        start_s = float(rng.uniform(low, max(low, float(town.length[start_lane]) - 30.0)))
        self.route: Route = plan_route(town, start_lane, start_s, rng, cfg.n_goals)
        pos, head = town.polyline.pose(np.array([start_lane]), np.array([start_s]))
        self.ego = EgoState(float(pos[0, 0]), float(pos[0, 1]), float(head[0]), 0.0)
        self.route_index, self.lane_s, self.lateral, self.route_s = 0, start_s, 0.0, 0.0
        self.traffic = Traffic(
            town,
            cfg.n_vehicles,
            cfg.traffic,
            np.random.default_rng(traffic_ss),
            start_lane,
            start_s,
            self.route.lanes,
        )
        self.peds = Pedestrians(
            get_sidewalks(cfg.town), cfg.n_pedestrians, cfg.pedestrians, np.random.default_rng(ped_ss)
        )
        self.time = 0.0
        self.stopped_s = 0.0
        self.events = Events()
        self.signals = Signals(town, cfg.lights)
        self.lights = self.signals.states()[0]
        self._light_lanes, self._light_pos, self._light_heading = self._signal_heads()
        self._light_turns = self._turn_connectors(self._light_lanes)
        self._sync_ego_row()
        self._npc_pos, self._npc_head = self.traffic.poses()

    def refresh(self) -> None:
        """Recomputes derived state after ``ego`` or traffic rows were edited by hand (scenarios, tests)."""
        self._track_route()
        self._sync_ego_row()
        self._npc_pos, self._npc_head = self.traffic.poses()
        self.traffic.update_leaders(np.full(len(self.traffic.s), FAR_M))

    # ---- stepping -------------------------------------------------------------------------------
    def step(self, controls: np.ndarray, dt: float) -> Events:
        """Advances everything by one sub-step of ``dt`` seconds with the ego's executed ``controls``."""
        self.ego = dynamics.step(self.ego, controls, dt)
        self._track_route()
        self._sync_ego_row()
        self.lights, clearing = self.signals.states()
        pos, head = self._vehicle_poses()
        traffic = self.traffic
        traffic.step(
            dt,
            (self.lights, clearing),
            self._pedestrian_gaps(pos, head, 0.5 * traffic.length, 0.5 * traffic.width),
        )
        self.signals.advance(dt, traffic.lane, traffic.s, traffic.admitted, traffic.next_lane)
        self._npc_pos, self._npc_head = traffic.poses()
        pos, head = self._vehicle_poses()
        lengths = traffic.length.copy()
        widths = traffic.width.copy()
        lengths[0], widths[0] = LENGTH_M, WIDTH_M
        vehicles = Agents(pos, head, np.abs(traffic.v), lengths, widths, traffic.height, traffic.color)
        self.peds.step(dt, vehicles)
        self.time += dt
        self.stopped_s = self.stopped_s + dt if self.ego.speed < 0.1 else 0.0
        self.events = self._detect()
        return self.events

    def _track_route(self) -> None:
        """Updates the route index, the arc length on the current lane and the lateral offset (+ right).

        The route moves on at a lane's end, and to a side lane it changes into (:mod:`planner`) once the
        ego's centre has crossed the lane line towards it. A driver that crosses into a side lane the
        route does not change into (passing a car in its own direction) gets the route re-planned from
        that lane (:func:`mtlfd.sim.planner.change_into`): the route follows the driver.
        """
        town, lanes = self.town, self.route.lanes
        i = self.route_index
        while True:
            s, d = town.lanes[lanes[i]].local_coordinates(self.ego.position)
            left, right = town.side_lanes[lanes[i]]
            into = left if d < -0.5 * town.lane_width else right if d > 0.5 * town.lane_width else -1
            if into >= 0 and into != self.route.pending_change(i):
                self.route = change_into(self.route, i, int(into))
                lanes = self.route.lanes
            if into >= 0 or (s > town.length[lanes[i]] and i + 1 < len(lanes)):
                i += 1
                self.traffic.admitted[0] = False
                continue
            break
        self.route_index, self.lane_s, self.lateral = i, float(s), float(d)
        self.route_s = float(self.route.start_s[i] + s)

    @property
    def lane(self) -> int:
        """The route lane the ego is on."""
        return int(self.route.lanes[self.route_index])

    @property
    def in_opposite_lane(self) -> bool:
        """True when the ego's centre is left of the centre line of a two-way road."""
        town = self.town
        return (
            not town.is_connector[self.lane]
            and town.opposite[self.lane] >= 0
            and self.lateral < -0.5 * town.lane_width
        )

    def _sync_ego_row(self) -> None:
        """Writes the ego into traffic row 0 (on the opposite lane, facing against it, while overtaking)."""
        t, town = self.traffic, self.town
        if self.in_opposite_lane:
            opp = int(town.opposite[self.lane])
            t.lane[0], t.s[0], t.v[0] = opp, town.length[opp] - self.lane_s, -self.ego.speed
            t.next_lane[0] = town.successors[opp][0]
            t.ego_on_route, t.ego_may_enter = False, False
            # slow there (waiting to return from an overtake): its own lane's NPCs let it back in
            t.ego_merge_lane = self.lane if self.ego.speed < MERGE_WAIT_MS else -1
            t.ego_merge_s = self.lane_s
            t.lat[0] = 0.0
            return
        t.lane[0], t.s[0], t.v[0] = self.lane, self.lane_s, self.ego.speed
        if town.lanes_per_direction > 1:
            t.lat[0] = self.lateral  # moving over into a side lane, it straddles both (traffic.py)
        nxt = self.route.next_road_step(self.route_index)
        # before a lane change the ego's movement leaves from the other lane: it asks for no admission
        changing = self.route.pending_change(self.route_index) >= 0
        t.next_lane[0] = (
            self.route.lanes[nxt]
            if nxt < len(self.route.lanes) and not changing
            else town.successors[self.lane][0]
        )
        t.ego_on_route, t.ego_may_enter = True, not changing
        # waiting to change lanes (slow, or near the junction): the side lane's NPCs let it in
        to_end = town.length[self.lane] - self.lane_s
        waiting = changing and (self.ego.speed < MERGE_WAIT_MS or to_end < 40.0)
        t.ego_merge_lane = self.route.pending_change(self.route_index) if waiting else -1
        t.ego_merge_s = self.lane_s

    def _vehicle_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(N+1, 2) positions and (N+1,) headings of all vehicles, row 0 = the ego's true pose."""
        pos, head = self._npc_pos.copy(), self._npc_head.copy()
        pos[0], head[0] = self.ego.position, self.ego.heading
        return pos, head

    def _pedestrian_gaps(self, pos, head, half_len, half_width) -> np.ndarray:
        """(N+1,) metres from each vehicle's front to a pedestrian on the road in its path (FAR_M if none)."""
        peds = self.peds
        on_road = np.flatnonzero(peds.crossing & ~peds.waiting)
        if len(on_road) == 0:
            return np.full(len(pos), FAR_M)
        rel = peds.pos[on_road][None] - pos[:, None]
        c, s = np.cos(head)[:, None], np.sin(head)[:, None]
        lon = rel[..., 0] * c + rel[..., 1] * s
        lat = -rel[..., 0] * s + rel[..., 1] * c
        blocking = (
            (lon > 0)
            & (lon < PED_LOOKAHEAD_M + half_len[:, None])
            & (np.abs(lat) < half_width[:, None] + 1.0)
        )
        gap = np.where(blocking, lon - half_len[:, None] - 1.0, FAR_M)
        return gap.min(axis=1)

    # ---- events ---------------------------------------------------------------------------------
    def _detect(self) -> Events:
        ego = self.ego
        events = Events()
        npc = slice(1, None)
        near = np.flatnonzero(np.linalg.norm(self._npc_pos[npc] - ego.position, axis=1) < 8.0) + 1
        if len(near) and obb_overlap(
            ego.position, ego.heading, LENGTH_M, WIDTH_M,
            self._npc_pos[near], self._npc_head[near], self.traffic.length[near], self.traffic.width[near],
        ).any():  # fmt: skip
            events.collision = "vehicle"
        rel = self.peds.pos - ego.position
        c, s = math.cos(ego.heading), math.sin(ego.heading)
        lon, lat = rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c
        r = 0.5 * PED_SIZE_M
        if ((np.abs(lon) < 0.5 * LENGTH_M + r) & (np.abs(lat) < 0.5 * WIDTH_M + r)).any():
            events.collision = events.collision or "pedestrian"
        events.offroad = bool(
            self.town.centreline_distance(ego.position[None])[0] > 0.5 * self.town.lane_width
        )
        events.goal = self.route_s >= self.route.goal_s - 1.0
        events.stuck = self.stopped_s > self.cfg.stuck_s
        return events

    @property
    def route_completion(self) -> float:
        """Fraction of the route's length driven, in [0, 1]."""
        return float(np.clip(self.route_s / self.route.goal_s, 0.0, 1.0))

    def command(self) -> int:
        """The current high-level command (index into ``names.COMMANDS``)."""
        return self.route.command(self.route_index, self.lane_s, self.cfg.command_distance_m)

    @property
    def in_junction(self) -> bool:
        """True while the ego drives a junction connector."""
        return bool(self.town.is_connector[self.lane])

    # ---- snapshots ------------------------------------------------------------------------------
    def _signal_heads(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signal heads: one per signalled road lane, right of its stop line, facing approaching traffic."""
        town = self.town
        signalled = np.array([town.junctions[j].signalled for j in town.junction])
        lanes = np.flatnonzero(signalled & ~town.is_connector)
        pos, head = town.polyline.pose(lanes, town.length[lanes])
        right = np.stack([-np.sin(head), np.cos(head)], axis=1)
        offset = (
            0.5 * town.lane_width + (town.lanes_per_direction - 1 - town.lane_rank[lanes]) * town.lane_width
        )
        return lanes, pos + right * (offset + 0.8)[:, None], head + math.pi

    def _turn_connectors(self, lanes: np.ndarray) -> np.ndarray:
        """(K, 2) the left / right turn connector each road lane feeds (-1 where it has none)."""
        town = self.town
        turns = np.full((len(lanes), 2), -1, np.int64)
        for row, lane in enumerate(lanes):
            for connector in town.successors[lane]:
                for col, turn in enumerate((LEFT, RIGHT)):
                    if town.turn[connector] == turn:
                        turns[row, col] = connector
        return turns

    def _lit_arrows(self, ball: np.ndarray) -> np.ndarray:
        """(K, 2) green turn arrows: the turn connector is green while the head's ball is not."""
        turn_state = np.where(self._light_turns >= 0, self.lights[np.maximum(self._light_turns, 0)], RED)
        return (turn_state == GREEN) & (ball != GREEN)[:, None]

    def snapshot(self) -> WorldSnapshot:
        """The world as plain arrays for sensors (ego, NPC vehicles, pedestrians, lights)."""
        t, ego = self.traffic, self.ego
        npc = slice(1, None)
        ego_agents = Agents(
            ego.position[None], np.array([ego.heading]), np.array([ego.speed]),
            np.array([LENGTH_M]), np.array([WIDTH_M]), np.array([1.5]), EGO_COLOR,
        )  # fmt: skip
        vehicles = Agents(
            self._npc_pos[npc].copy(), self._npc_head[npc].copy(), t.v[npc].copy(),
            t.length[npc], t.width[npc], t.height[npc], t.color[npc],
        )  # fmt: skip
        ball = self.lights[self._light_lanes].copy()
        lights = TrafficLights(self._light_pos, self._light_heading, ball, self._lit_arrows(ball))
        return WorldSnapshot(self.time, ego_agents, vehicles, self.peds.agents(), lights)

    def npc_stats(self) -> dict[str, float]:
        """NPC mean speed / speed limit and fraction stopped (< 0.1 m/s) right now."""
        t, npc = self.traffic, slice(1, None)
        return {
            "speed_ratio": float((t.v[npc] / self.town.speed_limit[t.lane[npc]]).mean()) if t.n else 0.0,
            "stopped": float((t.v[npc] < 0.1).mean()) if t.n else 0.0,
            "max_wait_s": float(t.stopped_for[npc].max()) if t.n else 0.0,
        }


def obb_overlap(c1, h1, l1, w1, c2, h2, l2, w2) -> np.ndarray:
    """Separating-axis test of one oriented box against K others; (K,) True where they overlap.

    Args:
        c1: (2,) centre (m); h1: heading (rad); l1, w1: length and width (m) of the first box.
        c2: (K, 2), h2: (K,), l2, w2: (K,) the others.
    """

    def axes(h):
        h = np.asarray(h, dtype=np.float64)
        return np.stack([np.cos(h), np.sin(h)], -1), np.stack([-np.sin(h), np.cos(h)], -1)

    a1, b1 = axes(np.full(len(c2), h1))
    a2, b2 = axes(h2)
    d = c2 - np.asarray(c1)[None]
    overlap = np.ones(len(c2), bool)
    for ax in (a1, b1, a2, b2):
        r1 = 0.5 * l1 * np.abs((a1 * ax).sum(-1)) + 0.5 * w1 * np.abs((b1 * ax).sum(-1))
        r2 = 0.5 * l2 * np.abs((a2 * ax).sum(-1)) + 0.5 * w2 * np.abs((b2 * ax).sum(-1))
        overlap &= np.abs((d * ax).sum(-1)) <= r1 + r2
    return overlap
