"""The visual affordances (``names.AFFORDANCES``: the paper's 13, then the stop-and-go labels) from
the privileged world state.

Conventions (all in metres and m/s; see docs/simulator.md). Only what the front camera can show
is labelled: a vehicle or pedestrian counts only while its centre is inside the ``rgb`` camera's
field of view and within ``DISTANCE_CAP_M`` of it (:func:`in_view`).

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
* ``ped_approaching_*`` / ``ped_departing_*``: of the pedestrians within ``PED_CORRIDOR_M`` of the
  route path ahead, the first along the path that moves towards the path (``across * v_across < 0``,
  "approaching") or not ("departing"); reported in the ego frame, ``lon`` forward, ``lat`` positive =
  right of the ego.

The stop-and-go labels (``names.STOP_GO_AFFORDANCES``):

* ``light_red`` / ``light_yellow`` / ``light_green`` / ``light_arrow``: one-hot state of the signal for
  the movement the route takes at the next signalled junction whose stop line is within the cap
  (``light_arrow``: that turn is green by its arrow while the ball is not; ``light_green`` is then 1
  too). Invalid inside a junction and where no signalled stop line is ahead.
* ``stop_line_distance``: metres along the route to that stop line (valid with the light).
* ``lead_closing_speed``: ego speed minus the lead's (m/s, + = closing); ``lead_inverse_ttc``: the
  closing speed over the bumper gap (1/s, 0 when opening, capped at ``INVERSE_TTC_CAP``). Valid
  with the lead.
* ``hazard_stop`` (CAL's flag): 1 when the lead is less than ``HAZARD_TTC_S`` from a collision or a
  pedestrian is in the path within the braking distance ``v^2 / (2 * HAZARD_DECEL_MS2) +
  HAZARD_MARGIN_M``. Always valid.
* ``junction_conflict_distance``: metres from the ego to the nearest seen vehicle inside the next
  junction, or on another of its approaches within ``APPROACH_M`` of the stop line, while that
  junction is within the cap.
* ``lead_passable``: 1 when the car ahead (or a queue of up to three) is one the expert would pass
  (:func:`mtlfd.sim.expert.pass_distance`): its head stands or crawls mid-block, no light, stop line,
  pedestrian or car ahead of it holds it, it is within ``max(25 m, 2 s)`` of the ego and far enough
  from the junction to pass. The expert holds back behind such a car with room to swing out, then
  overtakes when the way is clear; behind any other it waits. Always valid.

Missing entries are filled with ``DISTANCE_CAP_M`` for distances and 0 for speeds, and their mask is
False (mask True = something is there); values are clipped to the caps.
"""

from __future__ import annotations

import math

import numpy as np

from mtlfd.names import AFFORDANCES, DISTANCE_CAP_M, INVERSE_TTC_CAP, SPEED_CAP_MS, STOP_REASONS
from mtlfd.sim.dynamics import LENGTH_M, WIDTH_M
from mtlfd.sim.expert import pass_distance
from mtlfd.sim.state import GREEN, RED, YELLOW
from mtlfd.sim.town import LEFT, RIGHT
from mtlfd.sim.world import World

_I = {name: i for i, name in enumerate(AFFORDANCES)}

#: Half-width (m) of the corridor around the route path in which pedestrians are labelled: the
#: ego's lane, the opposite lane and the sidewalks beside them (3.5 + 3.5 m of road, 3 m of sidewalk).
PED_CORRIDOR_M = 8.0


def affordances(world: World) -> tuple[np.ndarray, np.ndarray]:
    """(A,) float32 values and (A,) bool validity mask, in ``names.AFFORDANCES`` order."""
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
    signal = next_signal(world)
    for name, code in (("light_red", RED), ("light_yellow", YELLOW), ("light_green", GREEN)):
        put(name, signal and float(signal[1] == code), 1.0, 0.0)
    put("light_arrow", signal and float(signal[2]), 1.0, 0.0)
    put("stop_line_distance", signal and signal[0])
    closing = lead and world.ego.speed - lead[1]
    put("lead_closing_speed", closing, SPEED_CAP_MS, 0.0)
    inverse_ttc = lead and max(closing, 0.0) / max(lead[0] - LENGTH_M, 0.5)
    put("lead_inverse_ttc", inverse_ttc, INVERSE_TTC_CAP, 0.0)
    braking_m = world.ego.speed**2 / (2.0 * HAZARD_DECEL_MS2) + HAZARD_MARGIN_M
    hazard = (inverse_ttc or 0.0) > 1.0 / HAZARD_TTC_S or pedestrian_in_path(world, braking_m)
    put("hazard_stop", float(hazard), 1.0)
    put("junction_conflict_distance", junction_conflict(world))
    put("lead_passable", float(pass_distance(world) is not None), 1.0)
    return values, mask


#: ``hazard_stop``: a lead closer than this in time-to-collision (s), or a pedestrian in the path within
#: the distance the ego needs to stop at this deceleration (m/s^2) plus a margin (m).
HAZARD_TTC_S, HAZARD_DECEL_MS2, HAZARD_MARGIN_M = 2.0, 4.0, 4.0


def next_signal(world: World) -> tuple[float, int, bool] | None:
    """(metres to the stop line, lamp state, green by arrow) of the signal for the movement the route
    takes at the next signalled junction within the cap; ``None`` inside a junction or with none ahead."""
    town, route = world.town, world.route
    if town.is_connector[world.lane]:
        return None
    for i in range(world.route_index, len(route.lanes) - 1):
        lane = int(route.lanes[i])
        if town.is_connector[lane]:
            return None  # the first junction ahead is not signalled
        to_line = route.start_s[i] + town.length[lane] - world.route_s
        if to_line > DISTANCE_CAP_M:
            return None
        movement = int(route.lanes[i + 1])
        if not town.is_connector[movement]:
            continue  # a lane change along the road, not a junction
        if not town.junctions[int(town.junction[lane])].signalled:
            return None
        state = int(world.lights[movement])
        return max(float(to_line), 0.0), state, bool(state == GREEN and world.lights[lane] != GREEN)
    return None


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


def _seen_rows(world: World, rows: np.ndarray) -> np.ndarray:
    """The traffic rows (NPCs, >= 1) among ``rows`` whose centre the front camera sees."""
    rows = rows[rows > 0]
    return rows[in_view(world, world.snapshot().vehicles.position[rows - 1])]


def lead_vehicle(world: World) -> tuple[float, float] | None:
    """(centre distance m, speed m/s) of the nearest NPC ahead on the route lanes that the camera sees."""
    t, route = world.traffic, world.route
    index = np.arange(world.route_index, min(world.route_index + 4, len(route.lanes)))
    # the side lane of a lane change not yet made is beside the ego, not ahead of it
    index = index[route.lanes[index] != route.pending_change(world.route_index)]
    lanes, offsets = route.lanes[index], route.start_s[index] - world.route_s
    rows = _seen_rows(world, np.flatnonzero(np.isin(t.lane, lanes)))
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
    """(centre distance m, speed m/s) of the nearest NPC ahead in the opposite lane that the camera sees."""
    t, town = world.traffic, world.town
    opp = town.opposite[world.lane] if not town.is_connector[world.lane] else -1
    if opp < 0:
        return None
    rows = _seen_rows(world, np.flatnonzero(t.lane == opp))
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
    """(lon, lat) metres in the ego frame of the first pedestrian of the given kind along the path, or None.

    Candidates are the pedestrians the front camera sees (:func:`in_view`) within
    ``PED_CORRIDOR_M`` of the route path ahead; they are ranked by distance along the path, and one
    is "approaching" when its velocity points at the path (``across * v_across < 0``).
    """
    ego, peds = world.ego, world.peds
    near = np.flatnonzero(np.linalg.norm(peds.pos - ego.position, axis=1) <= DISTANCE_CAP_M + 5.0)
    near = near[in_view(world, peds.pos[near])]
    if len(near) == 0:
        return None
    along, across, normal = path_frame(world, peds.pos[near])
    toward = across * (peds.velocity[near] * normal).sum(axis=1) < 0.0
    ok = (np.abs(across) <= PED_CORRIDOR_M) & (toward == approaching)
    if not ok.any():
        return None
    k = near[np.argmin(np.where(ok, along + 1e-3 * np.abs(across), np.inf))]
    rel = peds.pos[k] - ego.position
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    return float(rel[0] * c + rel[1] * s), float(-rel[0] * s + rel[1] * c)


# ---- what the front camera can see --------------------------------------------------------------
#: Below this speed (m/s) the ego counts as stopped (the primitive annotator's default ``halt_speed``).
STOP_SPEED_MS = 0.5
#: A vehicle (pedestrian) this far ahead along the path (m, centre) and this close to it explains a stop.
STOP_VEHICLE_M, STOP_PEDESTRIAN_M, PATH_HALF_WIDTH_M = 15.0, 20.0, 3.0
#: A pedestrian within this many metres of the path now or ``PED_PREVIEW_S`` later is "in the path"
#: (the expert yields within 1.9 m of its path, now or 1.5 s ahead).
PED_PATH_HALF_WIDTH_M, PED_PREVIEW_S = 2.5, 1.5
#: The ego within this many metres of its stop line is "at the junction"; traffic on another approach
#: within ``APPROACH_M`` of its own stop line (or inside the junction) is a visible reason to wait.
AT_LINE_M, APPROACH_M = 15.0, 25.0


def in_view(world: World, points: np.ndarray) -> np.ndarray:
    """(N,) True where world points (N, 2) lie in the front camera's field of view and within the cap.

    The camera is the ``rgb`` sensor of the config (its ``fov_deg``, default 100 deg, mounted
    ``mount_forward`` m ahead of the ego centre, default 0.5 m); its range is ``DISTANCE_CAP_M``.
    """
    sensor = world.cfg.sensors.get("rgb", {})
    half_fov = math.radians(float(sensor.get("fov_deg", 100.0))) / 2.0
    ego = world.ego
    fwd = np.array([math.cos(ego.heading), math.sin(ego.heading)])
    rel = np.asarray(points, np.float64).reshape(-1, 2) - (
        ego.position + float(sensor.get("mount_forward", 0.5)) * fwd
    )
    lon = rel @ fwd
    lat = rel @ np.array([-fwd[1], fwd[0]])
    return (lon > 0.0) & (np.hypot(lon, lat) <= DISTANCE_CAP_M) & (np.abs(np.arctan2(lat, lon)) <= half_fov)


def path_frame(
    world: World, points: np.ndarray, ahead_m: float = DISTANCE_CAP_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coordinates of world points (N, 2) relative to the route path ahead of the ego.

    Returns ``(along, across, normal)``: the route distance (m) from the ego to the path sample
    nearest each point (0..ahead_m in 1 m steps; points beside or behind the ego read 0), the signed
    offset from that sample (m, + right) and the path's right-pointing unit normal there (N, 2).
    """
    s = world.route_s + np.arange(0.0, ahead_m + 1.0, 1.0)
    path, head = world.route.pose(s)
    rel = np.asarray(points, np.float64).reshape(-1, 1, 2) - path[None]
    d2 = (rel**2).sum(-1)
    k = np.argmin(d2, axis=1)
    r = rel[np.arange(len(k)), k]
    normal = np.stack([-np.sin(head[k]), np.cos(head[k])], axis=1)
    return k.astype(np.float64), (r * normal).sum(axis=1), normal


def stop_reason(world: World) -> int:
    """Index into :data:`STOP_REASONS` of why the ego stands still now (0 = moving).

    The first visible cause wins: a vehicle in the path within ``STOP_VEHICLE_M``; a non-green
    signal head at the stop line ahead (the head shows the lane's straight-on movement); a pedestrian
    within ``STOP_PEDESTRIAN_M`` in the path or walking into it; at the junction, a vehicle in it or
    on another approach near its line; else ``unseen`` (the expert waits for something the camera
    does not show). Vehicles and pedestrians count only when :func:`in_view`.
    """
    if world.ego.speed >= STOP_SPEED_MS:
        return 0
    town, t = world.town, world.traffic
    npc = np.arange(1, t.n + 1)
    pos = world.snapshot().vehicles.position
    near = np.linalg.norm(pos - world.ego.position, axis=1) < DISTANCE_CAP_M + 5.0
    npc, pos = npc[near], pos[near]
    seen = in_view(world, pos)
    along, across, _ = path_frame(world, pos)
    if (seen & (along <= STOP_VEHICLE_M) & (np.abs(across) < PATH_HALF_WIDTH_M)).any():
        return STOP_REASONS.index("vehicle")
    if not town.is_connector[world.lane] and town.length[world.lane] - world.lane_s < AT_LINE_M:
        signalled = town.junctions[int(town.junction[world.lane])].signalled
        if signalled and world.lights[world.lane] != GREEN:
            return STOP_REASONS.index("red_light")
    if pedestrian_in_path(world, STOP_PEDESTRIAN_M):
        return STOP_REASONS.index("pedestrian")
    lane = world.lane
    junction = int(town.junction[lane])
    at_line = town.is_connector[lane] or town.length[lane] - world.lane_s < AT_LINE_M
    if not at_line:
        return STOP_REASONS.index("unseen")
    if len(_junction_traffic(world, junction, lane)):
        return STOP_REASONS.index("junction")
    return STOP_REASONS.index("unseen")


def stand_cause(world: World) -> str:
    """Why the ego stands, as the benchmark reports a ``stuck`` ending: :func:`stop_reason`'s name, or
    ``green_light``.

    ``green_light``: the ego stands within ``AT_LINE_M`` of a signalled stop line where the movement
    its route takes is green (by the ball or by its arrow), and no vehicle, pedestrian or junction
    traffic the camera shows holds it: the green-light stall of a learned policy, which no expert
    label asks for. ``moving`` when the ego is not standing.
    """
    reason = STOP_REASONS[stop_reason(world)]
    if reason not in ("red_light", "unseen"):
        return reason
    signal = next_signal(world)
    at_green_line = signal is not None and signal[0] < AT_LINE_M and signal[1] == GREEN
    return "green_light" if at_green_line else reason


def pedestrian_in_path(world: World, ahead_m: float) -> bool:
    """True when a pedestrian the camera sees is in the route path within ``ahead_m`` metres, now or
    ``PED_PREVIEW_S`` later (within ``PED_PATH_HALF_WIDTH_M`` of it)."""
    peds = world.peds
    close = np.flatnonzero(np.linalg.norm(peds.pos - world.ego.position, axis=1) < ahead_m + 5.0)
    close = close[in_view(world, peds.pos[close])]
    if not len(close):
        return False
    along, across, normal = path_frame(world, peds.pos[close], ahead_m)
    later = across + PED_PREVIEW_S * (peds.velocity[close] * normal).sum(axis=1)
    in_path = np.minimum(np.abs(across), np.abs(later)) < PED_PATH_HALF_WIDTH_M
    return bool((in_path & (along <= ahead_m)).any())


def _junction_traffic(world: World, junction: int, own_lane: int) -> np.ndarray:
    """The NPC rows (>= 1) that the camera sees inside ``junction`` or on another of its approaches
    within ``APPROACH_M`` of the stop line."""
    town, t = world.town, world.traffic
    npc = np.arange(1, t.n + 1)
    lanes = t.lane[npc]
    in_box = town.is_connector[lanes] & (town.junction[lanes] == junction)
    approaching = (
        ~town.is_connector[lanes]
        & (town.junction[lanes] == junction)
        & (lanes != own_lane)
        & (town.length[lanes] - t.s[npc] < APPROACH_M)
    )
    rows = npc[in_box | approaching]
    return rows[in_view(world, world.snapshot().vehicles.position[rows - 1])]


def junction_conflict(world: World) -> float | None:
    """Metres to the nearest vehicle of :func:`_junction_traffic` at the junction the ego is in or
    drives to next (within the cap), or ``None``."""
    town, lane = world.town, world.lane
    if not town.is_connector[lane] and town.length[lane] - world.lane_s > DISTANCE_CAP_M:
        return None
    rows = _junction_traffic(world, int(town.junction[lane]), lane)
    if not len(rows):
        return None
    positions = world.snapshot().vehicles.position[rows - 1]
    return float(np.linalg.norm(positions - world.ego.position, axis=1).min())
