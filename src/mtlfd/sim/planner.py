"""Route planning over the lane graph and the high-level command at each step.

A route visits ``n_goals`` random road lanes in turn; each leg is a length-weighted Dijkstra path
(:meth:`Town.shortest_path`), and the episode's goal is the middle of the last lane. The command is
``left`` / ``right`` / ``straight`` from ``command_distance_m`` before a junction until the ego leaves
it, ``follow`` otherwise (paper: the command is the route's next manoeuvre).

On multi-lane roads a route may change lanes along a road (:meth:`Town.shortest_path`): the side lane
follows the lane it leaves in ``lanes`` with the *same* ``start_s`` (parallel lanes share their arc
length), and where along the road the change happens is up to the driver; the world moves the route
on to the side lane when the ego's centre crosses into it. A driver that changes into a side lane the
route does not (to pass a car in its own direction) gets the route re-planned from there
(:func:`change_into`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from mtlfd.sim.town import FOLLOW, Town


@dataclass
class Route:
    """A planned route as a lane sequence with cumulative arc lengths.

    Attributes:
        lanes: (R,) lane ids in driving order.
        start_s: (R,) metres of route before each lane starts (a lane changed into along the road
            starts where the lane it leaves does).
        goal_s: metres of route at the final goal.
        town: the town it runs through.
    """

    lanes: np.ndarray
    start_s: np.ndarray
    goal_s: float
    town: Town

    @property
    def length_m(self) -> float:
        """Metres from the route start to the goal."""
        return self.goal_s

    def locate(self, route_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Route arc length(s) -> (index into ``lanes``, metres along that lane); along a road with a
        lane change, the lane changed into."""
        idx = np.clip(np.searchsorted(self.start_s, route_s, side="right") - 1, 0, len(self.lanes) - 1)
        return idx, np.asarray(route_s) - self.start_s[idx]

    def pose(self, route_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centreline position (..., 2) and heading (...) at route arc length(s) (metres)."""
        idx, s = self.locate(np.asarray(route_s, dtype=np.float64))
        return self.town.polyline.pose(self.lanes[idx], s)

    def command(self, index: int, s: float, command_distance_m: float) -> int:
        """The command (index into ``names.COMMANDS``) for an ego ``s`` metres into route lane ``index``."""
        town = self.town
        lane = self.lanes[index]
        if town.is_connector[lane]:
            return int(town.turn[lane])
        nxt = self.next_road_step(index)
        if nxt < len(self.lanes) and town.length[lane] - s < command_distance_m:
            return int(town.turn[self.lanes[nxt]])
        return FOLLOW

    def next_road_step(self, index: int) -> int:
        """Index of the route lane entered at the end of route lane ``index``'s road (past any lane
        changes along it): a connector, or ``len(lanes)`` at the route's end."""
        i = index
        while i + 1 < len(self.lanes) and self.town.is_lane_change(
            int(self.lanes[i]), int(self.lanes[i + 1])
        ):
            i += 1
        return i + 1

    def pending_change(self, index: int) -> int:
        """The side lane the route changes into from route lane ``index`` along its road, else -1."""
        if index + 1 < len(self.lanes) and self.town.is_lane_change(
            int(self.lanes[index]), int(self.lanes[index + 1])
        ):
            return int(self.lanes[index + 1])
        return -1


def plan_route(town: Town, start_lane: int, start_s: float, rng: np.random.Generator, n_goals: int) -> Route:
    """Chains shortest paths from ``start_lane`` through ``n_goals`` random road lanes.

    The route's arc length 0 is at ``start_s`` on the first lane's start (``start_s[0] = -start_s``
    so that route arc length = metres driven from the start).
    """
    roads = town.road_lane_ids
    lanes = [start_lane]
    for _ in range(n_goals):
        goal = int(rng.choice(roads[roads != lanes[-1]]))
        lanes += town.shortest_path(lanes[-1], goal)[1:]
    return _route_from_lanes(town, lanes, -start_s)


def change_into(route: Route, index: int, side: int) -> Route:
    """The route re-planned for a driver that changed from route lane ``index`` into ``side``, one of its
    side lanes, where the route does not (passing a car in its own direction): from the side lane on,
    the shortest path to the road lane the route entered after this road's junction (back into the
    lane it left where the next turn leaves from there), then the rest of the route as it was. Arc
    lengths, and so the goal, stay where they were.

    Raises:
        ValueError: if ``side`` is not a side lane of route lane ``index``.
    """
    town, lanes = route.town, [int(lane) for lane in route.lanes]
    if not town.is_lane_change(lanes[index], side):
        raise ValueError(f"lane {side} is not a side lane of route lane {lanes[index]}")
    junction = route.next_road_step(index)  # past any lane change the route had planned here
    if junction < len(lanes):  # rejoin the route on the road after the junction
        path, rest = town.shortest_path(side, lanes[junction + 1]), lanes[junction + 2 :]
    else:  # the goal is on this road
        path, rest = town.shortest_path(side, lanes[-1]), []
    return _route_from_lanes(town, lanes[: index + 1] + path + rest, float(route.start_s[0]))


def _route_from_lanes(town: Town, lanes: list[int], first_start_s: float) -> Route:
    """A route over ``lanes``, its first lane starting at route arc length ``first_start_s``."""
    lanes_arr = np.array(lanes)
    lengths = town.length[lanes_arr]
    changes = [town.is_lane_change(int(a), int(b)) for a, b in itertools.pairwise(lanes_arr)]
    lengths[:-1][np.array(changes, bool)] = 0.0  # the side lane starts where the lane it leaves does
    start = np.concatenate([[0.0], np.cumsum(lengths[:-1])]) + first_start_s
    goal_s = float(start[-1] + 0.5 * lengths[-1])
    return Route(lanes_arr, start, goal_s, town)
