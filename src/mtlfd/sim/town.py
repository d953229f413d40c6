"""A seeded grid town of two-way roads built from highway-env's road primitives.

Junctions sit on an ``nx`` x ``ny`` grid, ``block_length`` metres apart. Some grid edges are removed
(seeded) while the road graph stays connected and every junction keeps at least two arms, so the town
mixes 4-way crossings, T junctions and bends without dead ends. Each road carries ``lanes`` lanes per
direction (right-hand traffic); every junction gets straight / left / right connector lanes
(``StraightLane`` and ``CircularLane``), and the 4-way crossings get split-phase traffic lights. On
multi-lane roads a left turn leaves from the inner lane (rank 0) and a right turn from the outer one,
as lane markings prescribe, while every lane goes straight on and follows a bend; vehicles change
lanes along a road to reach the lane their turn leaves from (``side_lanes``, and lane-change edges in
:meth:`Town.shortest_path`).

Besides the highway-env :class:`~highway_env.road.road.RoadNetwork` (which the raster and anything
stock can use) the town keeps flat numpy tables of its lanes -- lengths, successors, turn types,
dense centreline polylines -- so that traffic and the ego can look poses up in a vectorised way.

Frame: highway-env's (metres, x right, y down); "right" of a heading ``h`` is ``(-sin h, cos h)``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from mtlfd.names import COMMANDS
from mtlfd.registries import TOWNS
from mtlfd.sim.state import GREEN, RED, YELLOW

#: Turn codes of connector lanes (indices into ``names.COMMANDS``); road lanes have FOLLOW.
FOLLOW, LEFT, RIGHT, STRAIGHT = (COMMANDS.index(c) for c in ("follow", "left", "right", "straight"))

#: Arm directions (unit vectors from a junction centre towards a neighbour), y down: E, S, W, N.
ARM_DIRS: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))

#: Polyline spacing used for pose look-ups (metres).
POLYLINE_STEP_M = 0.5

#: Route cost (metres) of one lane change in :meth:`Town.shortest_path`: a change is taken only where
#: the route needs it, not to shave a few metres off a bend.
LANE_CHANGE_COST_M = 30.0


@dataclass
class Junction:
    """One grid node.

    Attributes:
        centre: (2,) world metres.
        arms: indices into :data:`ARM_DIRS` of the roads that meet here.
        signalled: True for 4-way crossings, which get split-phase traffic lights.
        phase_offset: seconds added to the clock before computing the light phase (desynchronises junctions).
    """

    centre: np.ndarray
    arms: list[int]
    signalled: bool
    phase_offset: float = 0.0


@dataclass
class Town:
    """A built town: the highway-env network plus flat lane tables.

    Attributes:
        network: the highway-env road network (road lanes and junction connectors).
        lanes: every lane, indexed by lane id.
        lane_keys: highway-env ``(from, to, index)`` of each lane id.
        length: (L,) metres.
        speed_limit: (L,) m/s.
        is_connector: (L,) True for lanes inside a junction.
        turn: (L,) turn code (FOLLOW for road lanes, LEFT/RIGHT/STRAIGHT for connectors).
        junction: (L,) junction id a road lane ends at / a connector lies in.
        arm: (L,) arm (index into ARM_DIRS) a road lane approaches its end junction from (-1 for connectors).
        opposite: (L,) lane id of the innermost opposite-direction lane on the same road (-1 if none).
        lane_rank: (L,) lane index inside its road direction (0 = next to the centre line).
        side_lanes: (L, 2) the road lane of the same direction to the left (rank - 1) and to the right
            (rank + 1), -1 where there is none (connectors, the centre line, the kerb).
        successors: lane id -> lane ids one may drive into at the lane end.
        conflicts: (L, L) True where two connectors of one junction cross or merge.
        priority: (L,) connector right-of-way rank at unsignalled junctions (higher goes first).
        junctions: the grid nodes.
        lane_width: metres.
        lanes_per_direction: lanes on each side of a road.
        junction_half_size: metres from a junction centre to where its connectors start.
        sidewalk_width: metres; pedestrians walk on a band this wide outside the road edge.
        block_length: metres between neighbouring junction centres.
        roads: (a, b) junction-id pairs with a road between them (a < b).
    """

    network: RoadNetwork
    lanes: list[AbstractLane]
    lane_keys: list[tuple[str, str, int]]
    length: np.ndarray
    speed_limit: np.ndarray
    is_connector: np.ndarray
    turn: np.ndarray
    junction: np.ndarray
    arm: np.ndarray
    opposite: np.ndarray
    lane_rank: np.ndarray
    side_lanes: np.ndarray
    successors: list[list[int]]
    conflicts: np.ndarray
    priority: np.ndarray
    junctions: list[Junction]
    lane_width: float
    lanes_per_direction: int
    junction_half_size: float
    sidewalk_width: float
    block_length: float
    roads: list[tuple[int, int]]
    polyline: Polylines = field(init=False)

    def __post_init__(self) -> None:
        self.polyline = Polylines.from_lanes(self.lanes, self.length)
        signalled = np.array([j.signalled for j in self.junctions])
        offsets = np.array([j.phase_offset for j in self.junctions])
        # A connector is controlled by the signal of the road lane feeding it.
        feeder = np.arange(self.n_lanes)
        for lane, succ in enumerate(self.successors):
            if not self.is_connector[lane]:
                feeder[succ] = lane
        self._arm_of = self.arm[feeder]
        self._straight = np.where(self.is_connector, self.turn == STRAIGHT, True)
        self._signalled = signalled[self.junction]
        self._phase_offset = offsets[self.junction]

    @property
    def n_lanes(self) -> int:
        """Number of lanes (road lanes + connectors)."""
        return len(self.lanes)

    @property
    def road_length_m(self) -> float:
        """Drivable road length in metres, counting each two-way road once."""
        road = ~self.is_connector & (self.lane_rank == 0)
        return float(self.length[road].sum() / 2.0)

    @property
    def road_length_km(self) -> float:
        """:attr:`road_length_m` in km: what traffic densities (vehicles per km of road) scale with."""
        return self.road_length_m / 1000.0

    @property
    def vehicle_capacity(self) -> int:
        """NPC vehicles that fit at spawn: one per 24 m of usable road lane.

        Spawning packs one car per 12 m of each road lane (minus 20 m near its junctions); half of
        that packing is the most a town is given, so that traffic still moves (a town at its spawn
        packing is a standing queue).
        """
        usable = (self.length[self.road_lane_ids] - 20.0).clip(min=0.0)
        return int((usable // 12.0).sum()) // 2

    @property
    def road_lane_ids(self) -> np.ndarray:
        """Ids of the lanes between junctions (where vehicles spawn)."""
        return np.flatnonzero(~self.is_connector)

    @property
    def road_half_width(self) -> float:
        """Metres from a road's centre line to its outer edge."""
        return self.lanes_per_direction * self.lane_width

    def centreline_distance(self, xy: np.ndarray, radius: float = 15.0) -> np.ndarray:
        """(Q,) metres from points ``xy`` (Q, 2) to the nearest lane centreline (inf beyond ``radius``).

        A point is on the road surface when this is below ``lane_width / 2`` -- the raster's definition.
        """
        xy = np.atleast_2d(xy)
        pts, heading = self.polyline.points, self.polyline.heading
        lo, hi = xy.min(axis=0) - radius, xy.max(axis=0) + radius
        near = np.flatnonzero(
            (pts[:, 0] > lo[0]) & (pts[:, 0] < hi[0]) & (pts[:, 1] > lo[1]) & (pts[:, 1] < hi[1])
        )
        if len(near) == 0:
            return np.full(len(xy), np.inf)
        rel = xy[:, None, :] - pts[near][None]
        k = near[np.argmin((rel**2).sum(-1), axis=1)]
        # Perpendicular distance to the nearest sample's tangent: exact between the 0.5 m samples.
        d = xy - pts[k]
        return np.abs(-d[:, 0] * np.sin(heading[k]) + d[:, 1] * np.cos(heading[k]))

    def shortest_path(self, start: int, goal: int) -> list[int]:
        """Length-weighted Dijkstra over the lane graph; lane ids from ``start`` to ``goal`` inclusive.

        Besides driving to a successor at a lane's end (the lane's length), a route may change to a side
        lane along a road (:data:`LANE_CHANGE_COST_M`); such a step lists the side lane right after the
        lane it leaves (:meth:`is_lane_change`).

        Raises:
            ValueError: if ``goal`` cannot be reached from ``start``.
        """
        dist = {start: 0.0}
        parent: dict[int, int] = {}
        queue = [(0.0, start)]
        while queue:
            d, lane = heapq.heappop(queue)
            if lane == goal:
                break
            if d > dist[lane]:
                continue
            steps = [(nxt, float(self.length[lane])) for nxt in self.successors[lane]]
            steps += [(int(side), LANE_CHANGE_COST_M) for side in self.side_lanes[lane] if side >= 0]
            for nxt, cost in steps:
                nd = d + cost
                if nd < dist.get(nxt, math.inf):
                    dist[nxt], parent[nxt] = nd, lane
                    heapq.heappush(queue, (nd, nxt))
        if goal not in dist:
            raise ValueError(f"lane {goal} is unreachable from lane {start}")
        path = [goal]
        while path[-1] != start:
            path.append(parent[path[-1]])
        return path[::-1]

    def is_lane_change(self, lane: int, nxt: int) -> bool:
        """True when ``nxt`` is a side lane of ``lane`` (a change along the road, not a successor)."""
        return bool(nxt >= 0 and (self.side_lanes[lane] == nxt).any())

    def light_states(
        self, time: float, green_s: float, yellow_s: float, all_red_s: float, left_s: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Signal state of every lane at ``time`` (seconds).

        Two phases: east-west, then north-south. Each opens with ``left_s`` seconds in which only
        turns may go (a protected left: permissive lefts starve behind steady oncoming traffic), then
        ``green_s`` for all movements -- the left turns now yielding to the oncoming straights by the
        traffic's right-of-way rule -- then yellow and all-red.

        Returns:
            (L,) state (GREEN/YELLOW/RED): for a connector, what a vehicle about to enter it sees; for
            a road lane, its signal head (the straight-on movement). GREEN where unsignalled.
            (L,) True during the all-red right after a movement's yellow, when a vehicle still
            waiting at the line may clear the junction.
        """
        period = left_s + green_s + yellow_s + all_red_s
        return self.states_at(
            (time + self._phase_offset) % (2 * period), green_s, yellow_s, all_red_s, left_s
        )

    def states_at(
        self, clock: np.ndarray, green_s: float, yellow_s: float, all_red_s: float, left_s: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`light_states`, from each lane's own cycle clock (L,) in ``[0, 2 * period)`` s."""
        period = left_s + green_s + yellow_s + all_red_s
        phase, within = np.divmod(clock, period)
        own = phase == self._arm_of % 2
        states = np.where(within >= left_s + green_s, YELLOW, GREEN).astype(np.int8)
        states[(within >= left_s + green_s + yellow_s) | ~own] = RED
        states[(within < left_s) & self._straight] = RED  # protected turns first
        states[~self._signalled] = GREEN
        clearing = own & (within >= left_s + green_s + yellow_s) & self._signalled
        return states, clearing


@dataclass
class Polylines:
    """Every lane's centreline sampled densely, for vectorised pose look-up.

    Attributes:
        points: (P, 2) metres, all lanes concatenated.
        heading: (P,) radians.
        start: (L,) index of each lane's first sample.
        count: (L,) samples per lane.
        step: (L,) metres between samples of each lane.
    """

    points: np.ndarray
    heading: np.ndarray
    start: np.ndarray
    count: np.ndarray
    step: np.ndarray

    @staticmethod
    def from_lanes(lanes: Sequence[AbstractLane], length: np.ndarray) -> Polylines:
        """Samples each lane every ~:data:`POLYLINE_STEP_M` metres."""
        points, heading, start, count, step = [], [], [], [], []
        offset = 0
        for lane, lane_len in zip(lanes, length, strict=True):
            n = max(2, math.ceil(lane_len / POLYLINE_STEP_M) + 1)
            s = np.linspace(0.0, lane_len, n)
            points.append(np.array([lane.position(si, 0.0) for si in s]))
            heading.append(np.unwrap(np.array([lane.heading_at(si) for si in s])))
            start.append(offset)
            count.append(n)
            step.append(lane_len / (n - 1))
            offset += n
        return Polylines(
            np.concatenate(points),
            np.concatenate(heading),
            np.array(start),
            np.array(count),
            np.array(step, dtype=np.float64),
        )

    def pose(self, lane: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centreline position (N, 2) and heading (N,) at arc length ``s`` (metres) on lanes ``lane``."""
        lane = np.asarray(lane)
        u = np.clip(np.asarray(s, dtype=np.float64) / self.step[lane], 0.0, self.count[lane] - 1.000001)
        i = np.floor(u).astype(np.int64)
        f = u - i
        k = self.start[lane] + i
        pos = self.points[k] * (1.0 - f)[..., None] + self.points[k + 1] * f[..., None]
        head = self.heading[k] * (1.0 - f) + self.heading[k + 1] * f
        return pos, head


def _right_of(h: np.ndarray) -> np.ndarray:
    """Unit vector to the right of direction ``h`` (a (2,) vector) in the y-down frame."""
    return np.array([-h[1], h[0]], dtype=np.float64)


def _grid_edges(nx: int, ny: int, remove_fraction: float, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Grid edges minus a seeded random subset; every lane stays reachable from every other."""
    node = lambda i, j: j * nx + i  # noqa: E731
    edges = [(node(i, j), node(i + 1, j)) for j in range(ny) for i in range(nx - 1)]
    edges += [(node(i, j), node(i, j + 1)) for j in range(ny - 1) for i in range(nx)]
    target = round(remove_fraction * len(edges))
    kept = set(edges)
    for k in rng.permutation(len(edges)):
        if len(edges) - len(kept) >= target:
            break
        edge = edges[int(k)]
        trial = kept - {edge}
        degree = np.bincount(np.array(list(trial)).ravel(), minlength=nx * ny)
        # Connected, min degree 2 and not a single cycle: then the no-U-turn lane graph is strongly
        # connected (the non-backtracking walk matrix of such a graph is irreducible).
        if degree.min() >= 2 and degree.max() >= 3 and _connected(trial, nx * ny):
            kept = trial
    return sorted(kept)


def _connected(edges: set[tuple[int, int]], n: int) -> bool:
    """True if the undirected graph on ``n`` nodes is connected."""
    adj: dict[int, list[int]] = {i: [] for i in range(n)}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen, stack = {0}, [0]
    while stack:
        for nb in adj[stack.pop()]:
            if nb not in seen:
                seen.add(nb)
                stack.append(nb)
    return len(seen) == n


class _Builder:
    """Accumulates lanes and their tables while the town is laid out."""

    def __init__(self) -> None:
        self.network = RoadNetwork()
        self.lanes: list[AbstractLane] = []
        self.keys: list[tuple[str, str, int]] = []
        self.meta: list[dict] = []

    def add(self, frm: str, to: str, lane: AbstractLane, **meta: int) -> int:
        self.network.add_lane(frm, to, lane)
        index = len(self.network.graph[frm][to]) - 1
        self.lanes.append(lane)
        self.keys.append((frm, to, index))
        self.meta.append(meta)
        return len(self.lanes) - 1


def build_grid_town(
    seed: int = 0,
    nx: int = 5,
    ny: int = 4,
    block_length: float = 140.0,
    lanes: int = 1,
    lane_width: float = 3.5,
    remove_fraction: float = 0.12,
    speed_limit: float = 12.0,
    turn_speed_limit: float = 6.0,
    corner_radius: float = 8.0,
    sidewalk_width: float = 3.0,
) -> Town:
    """Lays out a seeded grid town.

    Args:
        seed: layout seed (which grid edges are missing, signal offsets); a held-out town is one seed away.
        nx, ny: junctions per row / column (>= 2 each, and not 2x2: that grid is one loop).
        block_length: metres between neighbouring junction centres.
        lanes: lanes per direction.
        lane_width: metres.
        remove_fraction: fraction of grid edges to try to remove (makes T junctions and bends).
        speed_limit: m/s on roads; ``turn_speed_limit``: m/s on turning connectors.
        corner_radius: metres of kerb radius (junction half-size = lanes * lane_width + corner_radius).
        sidewalk_width: metres of sidewalk outside each road edge.

    Raises:
        ValueError: on a grid smaller than 3x2, blocks too short for the junctions, or bad counts.
    """
    half = lanes * lane_width + corner_radius
    if nx < 2 or ny < 2 or nx * ny < 6:
        # a 2x2 grid is a single loop: without U-turns its two directions never reach each other
        # (found by benchmarks/sim_fuzz.py: "lane 1 is unreachable from lane 3" at reset)
        raise ValueError(f"a grid town needs at least 3x2 (or 2x3) junctions, got {nx}x{ny}")
    if lanes < 1 or lane_width <= 0 or sidewalk_width < 0:
        raise ValueError("lanes must be >= 1 and lane_width > 0, sidewalk_width >= 0")
    if block_length < 2 * half + 20.0:
        raise ValueError(f"block_length {block_length} m is too short: needs >= {2 * half + 20.0:.1f} m")
    if not 0.0 <= remove_fraction < 0.5:
        raise ValueError(f"remove_fraction must be in [0, 0.5), got {remove_fraction}")
    rng = np.random.default_rng(seed)
    edges = _grid_edges(nx, ny, remove_fraction, rng)
    centres = [np.array([i * block_length, j * block_length], float) for j in range(ny) for i in range(nx)]
    arms: list[dict[int, int]] = [{} for _ in centres]  # junction -> {arm index: neighbour}
    for a, b in edges:
        d = (centres[b] - centres[a]) / block_length
        arm_ab = ARM_DIRS.index((round(d[0]), round(d[1])))
        arms[a][arm_ab] = b
        arms[b][(arm_ab + 2) % 4] = a
    junctions = [
        Junction(c, sorted(arms[k]), len(arms[k]) == 4, float(rng.uniform(0.0, 100.0)))
        for k, c in enumerate(centres)
    ]
    builder = _Builder()
    offsets = [(k + 0.5) * lane_width for k in range(lanes)]
    road_lane = _add_roads(builder, junctions, arms, offsets, half, lanes, lane_width, speed_limit)
    _add_connectors(builder, junctions, arms, offsets, half, lane_width, turn_speed_limit, road_lane)
    return _finish(builder, junctions, edges, lane_width, lanes, half, sidewalk_width, block_length)


def _add_roads(builder, junctions, arms, offsets, half, lanes, lane_width, speed_limit) -> dict:
    """Adds the lanes between junctions; returns {(from_junction, to_junction, rank): lane id}."""
    road_lane = {}
    for a, jn in enumerate(junctions):
        for arm, b in arms[a].items():
            u = np.array(ARM_DIRS[arm], float)
            right = _right_of(u)
            for k, off in enumerate(offsets):
                start = jn.centre + u * half + right * off
                end = junctions[b].centre - u * half + right * off
                inner = LineType.STRIPED if k == 0 else LineType.NONE  # centre line may be crossed
                outer = LineType.CONTINUOUS_LINE if k == lanes - 1 else LineType.STRIPED
                lane = StraightLane(
                    start, end, width=lane_width, line_types=(inner, outer), speed_limit=speed_limit
                )
                road_lane[(a, b, k)] = builder.add(
                    f"x{a}_{b}", f"e{b}_{a}", lane, junction=b, arm=(arm + 2) % 4, rank=k, conn=0
                )
    return road_lane


def _add_connectors(builder, junctions, arms, offsets, half, lane_width, turn_speed, road_lane) -> None:
    """Adds straight / left / right connector lanes inside every junction."""
    lanes = len(offsets)
    for c, jn in enumerate(junctions):
        for in_arm, a in arms[c].items():
            u_in = np.array(ARM_DIRS[in_arm], float)
            h_in = -u_in
            for out_arm, b in arms[c].items():
                if out_arm == in_arm:
                    continue  # no U-turns
                u_out = np.array(ARM_DIRS[out_arm], float)
                bend = len(arms[c]) == 2  # the road just turns: every lane follows it
                if np.allclose(u_out, -u_in):
                    turn, ranks = STRAIGHT, range(lanes)
                elif np.allclose(u_out, _right_of(h_in)):
                    turn, ranks = RIGHT, range(lanes) if bend else [lanes - 1]
                else:
                    turn, ranks = LEFT, range(lanes) if bend else [0]
                for k in ranks:
                    start = jn.centre + u_in * half + _right_of(h_in) * offsets[k]
                    end = jn.centre + u_out * half + _right_of(u_out) * offsets[k]
                    lane = _connector_lane(start, end, turn, jn.centre + (u_in + u_out) * half, lane_width)
                    lane.speed_limit = (
                        turn_speed if turn != STRAIGHT else builder.lanes[road_lane[(a, c, k)]].speed_limit
                    )
                    lid = builder.add(f"e{c}_{a}", f"x{c}_{b}", lane, junction=c, arm=-1, rank=k, conn=1)
                    builder.meta[lid].update(turn=turn, src=road_lane[(a, c, k)], dst=road_lane[(c, b, k)])


def _connector_lane(start, end, turn, corner, lane_width) -> AbstractLane:
    """A straight or quarter-circle lane from ``start`` to ``end`` turning about ``corner``."""
    none = (LineType.NONE, LineType.NONE)
    if turn == STRAIGHT:
        return StraightLane(start, end, width=lane_width, line_types=none)
    radius = float(np.linalg.norm(start - corner))
    phi0 = math.atan2(start[1] - corner[1], start[0] - corner[0])
    clockwise = turn == RIGHT  # y down: clockwise on screen is a right turn
    phi1 = phi0 + (math.pi / 2 if clockwise else -math.pi / 2)
    return CircularLane(corner, radius, phi0, phi1, clockwise=clockwise, width=lane_width, line_types=none)


def _finish(builder, junctions, edges, lane_width, lanes, half, sidewalk_width, block_length) -> Town:
    """Turns the builder's lists into the Town's tables (successors, conflicts, priorities)."""
    n = len(builder.lanes)
    meta = builder.meta
    length = np.array([ln.length for ln in builder.lanes], float)
    is_conn = np.array([m["conn"] == 1 for m in meta])
    successors: list[list[int]] = [[] for _ in range(n)]
    for lid, m in enumerate(meta):
        if m["conn"]:
            successors[m["src"]].append(lid)
            successors[lid].append(m["dst"])
    opposite = np.full(n, -1)
    side_lanes = np.full((n, 2), -1)
    road = {
        (k[0], k[1], meta[lid]["rank"]): lid for lid, k in enumerate(builder.keys) if not meta[lid]["conn"]
    }
    for (frm, to, rank), lid in road.items():
        side_lanes[lid] = road.get((frm, to, rank - 1), -1), road.get((frm, to, rank + 1), -1)
    by_key = {k[:2]: lid for lid, k in enumerate(builder.keys) if not meta[lid]["conn"] and k[2] == 0}
    for (frm, _to), lid in by_key.items():
        a, b = frm[1:].split("_")
        opposite[lid] = by_key.get((f"x{b}_{a}", f"e{a}_{b}"), -1)
    turn = np.array([m.get("turn", FOLLOW) for m in meta])
    conflicts = _conflicts(meta, Polylines.from_lanes(builder.lanes, length), lane_width)
    priority = np.zeros(n)
    rank = {STRAIGHT: 2, RIGHT: 1, LEFT: 0}
    for lid, m in enumerate(meta):
        if m["conn"]:
            j = junctions[m["junction"]]
            through = (meta[m["src"]]["arm"] + 2) % 4 in j.arms  # the road continues straight on
            priority[lid] = 10 * through + rank[m["turn"]] + lid / (10 * n)  # strict order: no mutual yield
    return Town(
        network=builder.network,
        lanes=builder.lanes,
        lane_keys=builder.keys,
        length=length,
        speed_limit=np.array([ln.speed_limit for ln in builder.lanes], float),
        is_connector=is_conn,
        turn=turn,
        junction=np.array([m["junction"] for m in meta]),
        arm=np.array([m["arm"] for m in meta]),
        opposite=opposite,
        lane_rank=np.array([m["rank"] for m in meta]),
        side_lanes=side_lanes,
        successors=successors,
        conflicts=conflicts,
        priority=priority,
        junctions=junctions,
        lane_width=lane_width,
        lanes_per_direction=lanes,
        junction_half_size=half,
        sidewalk_width=sidewalk_width,
        block_length=block_length,
        roads=sorted(edges),
    )


def _conflicts(meta: list[dict], polyline: Polylines, lane_width: float) -> np.ndarray:
    """(L, L) True for connectors of one junction that come closer than a lane width, or merge."""
    n = len(meta)
    out = np.zeros((n, n), bool)
    by_junction: dict[int, list[int]] = {}
    for lid, m in enumerate(meta):
        if m["conn"]:
            by_junction.setdefault(m["junction"], []).append(lid)
    for ids in by_junction.values():
        pts = [polyline.points[polyline.start[i] : polyline.start[i] + polyline.count[i]] for i in ids]
        for x, i in enumerate(ids):
            for y in range(x + 1, len(ids)):
                j = ids[y]
                if meta[i]["src"] == meta[j]["src"]:
                    continue  # same queue: they leave one after the other
                gap = np.min(np.linalg.norm(pts[x][:, None] - pts[y][None], axis=-1))
                if gap < 0.8 * lane_width or meta[i]["dst"] == meta[j]["dst"]:
                    out[i, j] = out[j, i] = True
    return out


TOWNS.register("grid", build_grid_town)
