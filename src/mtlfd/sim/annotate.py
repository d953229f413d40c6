"""The 13 visual affordances (``names.AFFORDANCES``) from the privileged world state.

Conventions (all in metres and m/s; see docs/simulator.md):

* ``lead_*``: the nearest vehicle ahead on the ego's route lanes (its own lane, then the junction and
  lanes it will drive), centre-to-centre distance along the route, and that vehicle's speed.
* ``oncoming_*``: the nearest vehicle ahead in the opposite lane of the ego's road, distance along
  the road (centre to centre) and its speed (positive, towards the ego). Invalid inside junctions.
* ``opposite_lane_fraction`` / ``sidewalk_fraction``: share of the ego's footprint (its lateral extent
  across the lane for the former, 15 sample points for the latter) over the opposite lane / on the
  sidewalk band (off the road surface but within ``sidewalk_width`` of it). Always valid.
* ``intersection_distance``: metres along the route to the next junction entry, 0 inside one.
* ``left_turn_distance`` / ``right_turn_distance``: metres along the route to the next junction that
  offers a left / right turn from the ego's lane (a road feature, whatever the route does there).
* ``ped_approaching_*`` / ``ped_departing_*``: the nearest pedestrian ahead of the ego (longitudinal
  0..cap in the ego frame) that moves towards the ego's path line (``lat * v_lat < 0``, "approaching")
  or not ("departing"); ``lon`` forward, ``lat`` positive = right of the ego.

Missing entries are filled with ``DISTANCE_CAP_M`` for distances and 0 for speeds, and their mask is
False (mask True = something is there); values are clipped to the caps.
"""

from __future__ import annotations

import math

import numpy as np

from mtlfd.names import AFFORDANCES, DISTANCE_CAP_M, SPEED_CAP_MS
from mtlfd.sim.dynamics import LENGTH_M, WIDTH_M
from mtlfd.sim.town import LEFT, RIGHT
from mtlfd.sim.world import World

_I = {name: i for i, name in enumerate(AFFORDANCES)}


def affordances(world: World) -> tuple[np.ndarray, np.ndarray]:
    """(13,) float32 values and (13,) bool validity mask, in ``names.AFFORDANCES`` order."""
    values = np.zeros(len(AFFORDANCES), np.float32)
    mask = np.zeros(len(AFFORDANCES), bool)

    def put(
        name: str, value: float | None, cap: float = DISTANCE_CAP_M, fill: float = DISTANCE_CAP_M
    ) -> None:
        ok = value is not None
        values[_I[name]] = float(np.clip(value, -cap, cap)) if ok else fill
        mask[_I[name]] = ok

    lead = lead_vehicle(world)
    put("lead_distance", lead and lead[0])
    put("lead_speed", lead and lead[1], SPEED_CAP_MS, 0.0)
    onc = oncoming_vehicle(world)
    put("oncoming_distance", onc and onc[0])
    put("oncoming_speed", onc and onc[1], SPEED_CAP_MS, 0.0)
    put("opposite_lane_fraction", opposite_lane_fraction(world), 1.0)
    put("sidewalk_fraction", sidewalk_fraction(world), 1.0)
    ahead = _route_ahead(world)
    town = world.town
    inside = town.is_connector[world.lane]
    put("intersection_distance", 0.0 if inside else _first(ahead, lambda lane: True))
    for name, turn in (("left_turn_distance", LEFT), ("right_turn_distance", RIGHT)):
        put(
            name,
            _first(ahead, lambda lane, turn=turn: any(town.turn[c] == turn for c in town.successors[lane])),
        )
    for kind in ("approaching", "departing"):
        ped = nearest_pedestrian(world, approaching=kind == "approaching")
        put(f"ped_{kind}_lon", ped and ped[0])
        put(f"ped_{kind}_lat", ped and ped[1])
    return values, mask


def _route_ahead(world: World) -> list[tuple[int, float]]:
    """(road lane, metres from the ego to its end) for the route's road lanes starting within the cap."""
    town, route = world.town, world.route
    out = []
    for i in range(world.route_index, len(route.lanes)):
        lane = int(route.lanes[i])
        to_end = route.start_s[i] + town.length[lane] - world.route_s
        if route.start_s[i] - world.route_s > DISTANCE_CAP_M:
            break
        if not town.is_connector[lane]:
            out.append((lane, float(to_end)))
    return out


def _first(ahead: list[tuple[int, float]], test) -> float | None:
    """Distance to the first junction in ``ahead`` whose incoming lane passes ``test`` (within the cap)."""
    for lane, dist in ahead:
        if dist <= DISTANCE_CAP_M and test(lane):
            return max(dist, 0.0)
    return None


def lead_vehicle(world: World) -> tuple[float, float] | None:
    """(centre distance m, speed m/s) of the nearest NPC ahead on the route lanes, or None within the cap."""
    t, route = world.traffic, world.route
    lanes = route.lanes[world.route_index : world.route_index + 4]
    offsets = route.start_s[world.route_index : world.route_index + 4] - world.route_s
    rows = np.flatnonzero(np.isin(t.lane, lanes))
    rows = rows[rows > 0]
    if len(rows) == 0:
        return None
    first_index = {int(ln): k for k, ln in reversed(list(enumerate(lanes)))}
    where = np.array([first_index[int(ln)] for ln in t.lane[rows]])
    dist = offsets[where] + t.s[rows]
    ok = (dist > 0.0) & (dist <= DISTANCE_CAP_M)
    if not ok.any():
        return None
    k = np.argmin(np.where(ok, dist, np.inf))
    return float(dist[k]), float(t.v[rows[k]])


def oncoming_vehicle(world: World) -> tuple[float, float] | None:
    """(centre distance m, speed m/s) of the nearest NPC ahead in the opposite lane, or None."""
    t, town = world.traffic, world.town
    opp = town.opposite[world.lane] if not town.is_connector[world.lane] else -1
    if opp < 0:
        return None
    rows = np.flatnonzero(t.lane == opp)
    rows = rows[rows > 0]
    dist = (town.length[opp] - world.lane_s) - t.s[rows]
    ok = (dist > 0.0) & (dist <= DISTANCE_CAP_M)
    if not ok.any():
        return None
    k = np.argmin(np.where(ok, dist, np.inf))
    return float(dist[k]), float(t.v[rows[k]])


def _lateral_extent(world: World) -> float:
    """Half of the ego footprint's extent across its lane (metres), given its heading error."""
    lane = world.town.lanes[world.lane]
    psi = world.ego.heading - lane.heading_at(max(world.lane_s, 0.0))
    return 0.5 * (LENGTH_M * abs(math.sin(psi)) + WIDTH_M * abs(math.cos(psi)))


def opposite_lane_fraction(world: World) -> float:
    """Share of the ego's lateral extent over the opposite-direction lanes (0 in junctions)."""
    town = world.town
    if town.is_connector[world.lane] or town.opposite[world.lane] < 0:
        return 0.0
    w = town.lane_width
    centre_line = (
        -(town.lane_rank[world.lane] + 0.5) * w
    )  # lateral of the centre line from this lane's centre
    far = centre_line - town.lanes_per_direction * w
    e = _lateral_extent(world)
    lo, hi = world.lateral - e, world.lateral + e
    overlap = max(0.0, min(hi, centre_line) - max(lo, far))
    return float(overlap / (hi - lo))


def footprint_points(world: World, n_long: int = 5, n_lat: int = 3) -> np.ndarray:
    """(n_long * n_lat, 2) world points spread over the ego's footprint."""
    ego = world.ego
    u = np.linspace(-0.5, 0.5, n_long) * LENGTH_M
    v = np.linspace(-0.5, 0.5, n_lat) * WIDTH_M
    uu, vv = np.meshgrid(u, v)
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    x = ego.x + uu * c - vv * s
    y = ego.y + uu * s + vv * c
    return np.stack([x.ravel(), y.ravel()], axis=1)


def sidewalk_fraction(world: World) -> float:
    """Share of footprint points off the road surface but within ``sidewalk_width`` of its edge."""
    town = world.town
    d = town.centreline_distance(footprint_points(world))
    half = 0.5 * town.lane_width
    return float(((d > half) & (d <= half + town.sidewalk_width)).mean())


def nearest_pedestrian(world: World, approaching: bool) -> tuple[float, float] | None:
    """(lon, lat) metres in the ego frame of the nearest pedestrian ahead of the given kind, or None."""
    ego, peds = world.ego, world.peds
    rel = peds.pos - ego.position
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    lon = rel[:, 0] * c + rel[:, 1] * s
    lat = -rel[:, 0] * s + rel[:, 1] * c
    v_lat = -peds.velocity[:, 0] * s + peds.velocity[:, 1] * c
    toward = lat * v_lat < 0.0
    ok = (lon >= 0.0) & (lon <= DISTANCE_CAP_M) & (np.abs(lat) <= DISTANCE_CAP_M) & (toward == approaching)
    if not ok.any():
        return None
    k = np.argmin(np.where(ok, np.hypot(lon, lat), np.inf))
    return float(lon[k]), float(lat[k])
