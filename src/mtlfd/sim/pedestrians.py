"""Pedestrians that walk the sidewalks to random goals and cross roads at sampled angles.

The sidewalks form a graph: a node every ~20 m along the centre of each sidewalk band (the band is
``sidewalk_width`` wide, just outside the road edge), the kerb corners of every junction, crossing
edges straight over each road at every node pair and at the junction arms. A pedestrian plans a
Dijkstra route to a random goal node in which crossings cost ``crossing_cost`` times their length
(drawn per pedestrian, so some jaywalk more than others); a mid-block crossing's far end is shifted
along the road by ``width * tan(angle)``, the angle drawn from U[-max_angle, max_angle], so people
cross at an angle. Before stepping onto the road a pedestrian waits while a vehicle is close and
approaching (a simple gap acceptance); vehicles must still yield to those already crossing.

Movement is vectorised; only arrivals at waypoints (a few per second) run Python code.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np

from mtlfd.sim.state import Agents
from mtlfd.sim.town import ARM_DIRS, Town, _right_of

#: Metres between sidewalk graph nodes along a road.
NODE_SPACING_M = 20.0

#: Pedestrian footprint (metres) used for drawing and collisions.
PED_SIZE_M = 0.6


@dataclass
class SidewalkGraph:
    """Nodes (K, 2) in metres and an adjacency list of (neighbour, length m, is_crossing, along) edges.

    ``along`` is the unit vector of the road a mid-block crossing spans (zeros otherwise), used to
    shift the far end for an angled crossing.
    """

    nodes: np.ndarray
    edges: list[list[tuple[int, float, bool, tuple[float, float]]]]
    crossing_width: float

    def route(
        self, start: int, goal: int, crossing_cost: float
    ) -> list[tuple[int, bool, tuple[float, float]]]:
        """Cheapest node path start -> goal as (node, is_crossing leg, along) steps (start excluded)."""
        dist = {start: 0.0}
        parent: dict[int, tuple[int, bool, tuple[float, float]]] = {}
        queue = [(0.0, start)]
        while queue:
            d, node = heapq.heappop(queue)
            if node == goal:
                break
            if d > dist[node]:
                continue
            for nb, length, crossing, along in self.edges[node]:
                nd = d + length * (crossing_cost if crossing else 1.0)
                if nd < dist.get(nb, math.inf):
                    dist[nb], parent[nb] = nd, (node, crossing, along)
                    heapq.heappush(queue, (nd, nb))
        steps = []
        node = goal
        while node != start and node in parent:
            prev, crossing, along = parent[node]
            steps.append((node, crossing, along))
            node = prev
        return steps[::-1]


def build_sidewalk_graph(town: Town) -> SidewalkGraph:
    """Sidewalk centre-line nodes, sidewalk edges and crossing edges of ``town``.

    Along a road the sidewalk centre runs ``road_half_width + sidewalk_width / 2`` from the road's
    centre line, from one junction box edge to the next. At a junction, each quadrant has a corner
    node: on the band around the kerb arc when both of its arms exist, else where the straight
    sidewalks meet. Existing arms get a crosswalk at the junction box edge; a missing arm's side is
    plain sidewalk.
    """
    offset = town.road_half_width + 0.5 * town.sidewalk_width
    half = town.junction_half_size
    index: dict[tuple[int, int], int] = {}
    nodes: list[np.ndarray] = []
    edges: list[list] = []

    def node(p: np.ndarray) -> int:
        key = (round(p[0] * 10), round(p[1] * 10))
        if key not in index:
            index[key] = len(nodes)
            nodes.append(p)
            edges.append([])
        return index[key]

    def link(a: int, b: int, crossing: bool, along=(0.0, 0.0)) -> None:
        length = float(np.linalg.norm(nodes[a] - nodes[b]))
        edges[a].append((b, length, crossing, along))
        edges[b].append((a, length, crossing, along))

    for a, b in town.roads:
        ca, cb = town.junctions[a].centre, town.junctions[b].centre
        u = (cb - ca) / np.linalg.norm(cb - ca)
        n = _right_of(u)
        span = np.linalg.norm(cb - ca) - 2 * half
        k = max(1, int(span // NODE_SPACING_M))
        sides = {}
        for side in (1.0, -1.0):
            pts = [node(ca + u * (half + span * i / k) + n * side * offset) for i in range(k + 1)]
            for p, q in itertools.pairwise(pts):
                link(p, q, False)
            sides[side] = pts
        for p, q in zip(sides[1.0][1:-1], sides[-1.0][1:-1], strict=True):
            link(p, q, True, (float(u[0]), float(u[1])))
    kerb = town.junction_half_size - town.road_half_width  # radius of the kerb arc at a corner
    for j in town.junctions:
        for arm, (dx, dy) in enumerate(ARM_DIRS):
            u = np.array([dx, dy], float)
            corners = []
            for r in (_right_of(u), -_right_of(u)):
                other = ARM_DIRS.index((round(r[0]), round(r[1])))
                diagonal = (u + r) / math.sqrt(2.0)
                if arm in j.arms and other in j.arms:  # inner corner: the band inside the kerb arc
                    q = j.centre + (u + r) * half
                    corners.append(node(q - diagonal * (kerb - 0.5 * town.sidewalk_width)))
                elif arm not in j.arms and other not in j.arms:  # outside of a bend: round the left-turn arc
                    q = j.centre - (u + r) * half
                    corners.append(
                        node(q + diagonal * (half + town.road_half_width + 0.5 * town.sidewalk_width))
                    )
                else:
                    corners.append(node(j.centre + (u + r) * offset))
            if arm in j.arms:
                ends = [node(j.centre + u * half + r * offset) for r in (_right_of(u), -_right_of(u))]
                link(ends[0], ends[1], True)  # crosswalk at the junction box edge
                link(ends[0], corners[0], False)
                link(ends[1], corners[1], False)
            else:
                link(corners[0], corners[1], False)
    return SidewalkGraph(np.array(nodes), edges, 2 * offset)


@dataclass(frozen=True)
class PedestrianParams:
    """Walking behaviour.

    Attributes:
        speed: (lo, hi) m/s, each pedestrian's maximum walking speed drawn uniformly.
        crossing_cost: (lo, hi) route-cost multiplier of crossing edges, drawn per pedestrian.
        max_angle_deg: mid-block crossings deviate from perpendicular by U[-max, max] degrees.
        gap_m: a pedestrian does not step onto the road while a moving vehicle is within this many metres.
    """

    speed: tuple[float, float] = (0.8, 1.8)
    crossing_cost: tuple[float, float] = (2.0, 8.0)
    max_angle_deg: float = 40.0
    gap_m: float = 15.0


class Pedestrians:
    """P pedestrians with vectorised motion along per-person waypoint queues.

    Args:
        graph: the sidewalk graph.
        n: number of pedestrians.
        params: walking behaviour.
        rng: the episode's random generator.
    """

    def __init__(
        self, graph: SidewalkGraph, n: int, params: PedestrianParams, rng: np.random.Generator
    ) -> None:
        self.graph, self.p, self.rng = graph, params, rng
        k = len(graph.nodes)
        self.node = rng.integers(0, k, n)  # the node each pedestrian walks to
        self.leg_start = self.node.copy()  # the node its current leg started from
        self.pos = graph.nodes[self.node] + rng.uniform(-0.5, 0.5, (n, 2))
        self.vmax = rng.uniform(*params.speed, n)
        self.cost = rng.uniform(*params.crossing_cost, n)
        self.height = rng.uniform(1.5, 1.9, n)
        self.color = rng.integers(30, 230, (n, 3)).astype(np.uint8)
        self.target = self.pos.copy()
        self.crossing = np.zeros(n, bool)  # True while the current leg is on the road
        self.waiting = np.zeros(n, bool)
        self.blocked_s = np.zeros(n)  # seconds standing in front of a vehicle
        self.hemmed_s = np.zeros(n)  # the same, decaying slowly: blocked whichever way it turns
        self.velocity = np.zeros((n, 2))
        self._plans: list[list[tuple[int, bool, tuple[float, float]]]] = [[] for _ in range(n)]
        for i in range(n):
            self._next_leg(i)

    def __len__(self) -> int:
        return len(self.vmax)

    def _next_leg(self, i: int) -> None:
        """Pops pedestrian ``i``'s next waypoint, planning a new route to a random goal when done."""
        while not self._plans[i]:
            goal = int(self.rng.integers(0, len(self.graph.nodes)))
            self._plans[i] = self.graph.route(int(self.node[i]), goal, float(self.cost[i]))
        node, crossing, along = self._plans[i].pop(0)
        target = self.graph.nodes[node].copy()
        if crossing and any(along):
            angle = math.radians(self.rng.uniform(-self.p.max_angle_deg, self.p.max_angle_deg))
            target += np.array(along) * self.graph.crossing_width * math.tan(angle)
        self.leg_start[i] = self.node[i]
        self.node[i] = node
        self.target[i] = target
        self.crossing[i] = crossing

    def step(self, dt: float, vehicles: Agents) -> None:
        """Walks every pedestrian ``dt`` seconds towards its waypoint.

        A pedestrian about to step onto the road waits while a moving vehicle is within ``gap_m``;
        one on the road stops rather than walk into a vehicle (a 0.5 m margin around its box), and
        after a second of that turns back to the kerb it came from, so neither waits for the other; one
        hemmed in both ways for ~4 s is moved to a random sidewalk node.

        Args:
            dt: seconds.
            vehicles: every vehicle (NPCs and the ego), for gap acceptance and not walking into cars.
        """
        delta = self.target - self.pos
        dist = np.linalg.norm(delta, axis=1)
        self.waiting = self.crossing & self._at_kerb() & self._traffic_close(vehicles)
        speed = np.where(self.waiting, 0.0, self.vmax)
        direction = delta / np.maximum(dist, 1e-6)[:, None]
        blocked = self._blocked(self.pos + direction * speed[:, None] * dt, vehicles)
        self.blocked_s = np.where(blocked, self.blocked_s + dt, 0.0)
        self.hemmed_s = np.where(blocked, self.hemmed_s + dt, np.maximum(self.hemmed_s - dt, 0.0))
        speed = np.where(blocked, 0.0, speed)
        for i in np.flatnonzero(self.hemmed_s > 4.0):
            self._respawn(int(i))
        for i in np.flatnonzero(self.blocked_s > 1.0):
            self._turn_back(int(i))
        self.velocity = direction * speed[:, None]
        arrived = dist <= speed * dt
        self.pos = np.where(arrived[:, None], self.target, self.pos + self.velocity * dt)
        for i in np.flatnonzero(arrived):
            self._next_leg(int(i))

    def _turn_back(self, i: int) -> None:
        """Sends pedestrian ``i`` back to the kerb it came from (a car it waits for also waits for it)."""
        self.node[i], self.leg_start[i] = self.leg_start[i], self.node[i]
        self.target[i] = self.graph.nodes[self.node[i]]
        self._plans[i] = []
        self.blocked_s[i] = 0.0

    def _respawn(self, i: int) -> None:
        """Moves pedestrian ``i``, hemmed in by cars both ways, to a random sidewalk node."""
        self.node[i] = self.leg_start[i] = int(self.rng.integers(0, len(self.graph.nodes)))
        self.pos[i] = self.target[i] = self.graph.nodes[self.node[i]]
        self.crossing[i] = False
        self._plans[i] = []
        self.blocked_s[i] = self.hemmed_s[i] = 0.0

    def _blocked(self, nxt: np.ndarray, vehicles: Agents) -> np.ndarray:
        """True for crossing pedestrians whose next position ``nxt`` lies within 0.5 m of a vehicle's box."""
        out = np.zeros(len(self), bool)
        ids = np.flatnonzero(self.crossing)
        if len(ids) == 0 or len(vehicles) == 0:
            return out
        rel = nxt[ids, None, :] - vehicles.position[None]
        c, s = np.cos(vehicles.heading)[None], np.sin(vehicles.heading)[None]
        lon = rel[..., 0] * c + rel[..., 1] * s
        lat = -rel[..., 0] * s + rel[..., 1] * c
        inside = (np.abs(lon) < 0.5 * vehicles.length + 0.5) & (np.abs(lat) < 0.5 * vehicles.width + 0.5)
        out[ids] = inside.any(axis=1)
        return out

    def _at_kerb(self) -> np.ndarray:
        """True for pedestrians still within ~1 m of the start of their current leg (off the road)."""
        start = self.graph.nodes[self.leg_start]
        return np.linalg.norm(self.pos - start, axis=1) < 1.0

    def _traffic_close(self, vehicles: Agents) -> np.ndarray:
        """True for crossing pedestrians with a moving vehicle within ``gap_m`` (whatever its direction)."""
        out = np.zeros(len(self), bool)
        ids = np.flatnonzero(self.crossing)
        if len(ids) == 0 or len(vehicles) == 0:
            return out
        dist = np.linalg.norm(self.pos[ids, None, :] - vehicles.position[None], axis=-1)
        out[ids] = ((dist < self.p.gap_m) & (np.abs(vehicles.speed) > 1.0)[None]).any(axis=1)
        return out

    def agents(self) -> Agents:
        """The pedestrians as :class:`Agents` (for sensors and snapshots)."""
        n = len(self)
        size = np.full(n, PED_SIZE_M)
        speed = np.linalg.norm(self.velocity, axis=1)
        heading = np.arctan2(self.velocity[:, 1], self.velocity[:, 0])
        return Agents(self.pos.copy(), heading, speed, size, size.copy(), self.height, self.color)
