"""The privileged rule-based expert: route following, lights, car following, pedestrians, overtaking.

* **Lateral**: the route centreline (shifted one lane to the left while overtaking) is tracked with
  a curvature feed-forward (the bicycle's wheel angle for the path curvature half a control period
  ahead) plus Stanley feedback ``heading_error + atan(-k e / (v + 1))`` (``e`` = cross-track metres,
  + right), the heading error taken against the tangent less the bicycle's slip angle on that curve;
  ``steer = angle / STEER_MAX``. Pure pursuit cut the tight junction corners onto the kerb.
* **Longitudinal**: an IDM towards the lane's speed limit (lowered ahead of turning connectors) with
  the nearest obstacle as leader: the vehicle ahead, the stop line of a junction it has not been
  admitted to (red lights and right of way come from the traffic's junction rules), a pedestrian
  whose position now or 1.5 s ahead lies within ``1.0 + WIDTH/2`` m of the path. The acceleration maps
  to throttle (``a / A_MAX``) or brake (``-a / B_MAX``).
* **Opportunistic overtaking** (like the paper's demonstrator): behind a stopped or much slower
  vehicle (below 30 % of the limit), or a queue of up to three behind one, that no stop line, light or
  pedestrian holds and that is not near the junction, at whatever speed the ego has, it pulls into
  the opposite lane when the oncoming gap exceeds the pass distance plus what the oncoming car
  drives in the pass time (a time-gap test at the closing speed), with room to return before the
  junction; it passes at the speed the gap allows and returns 8 m past the queue's head, dropping
  back behind a car that drives beside it; waiting to merge back, it stands where it can still swing
  in (short of the oncoming car it faces and of its own lane's car or stop line ahead), and a swing
  back once begun goes on. A queue whose head has another stopped car ahead of it
  is one to wait in, and a car still beside the ego in the opposite lane blocks the swing out.
* **Lane changes** on multi-lane roads, where the route changes to a side lane to reach the lane its
  next turn leaves from: as soon as the side lane has a gap (``CHANGE_FRONT_M`` ahead and
  ``CHANGE_BACK_M`` behind, each grown by a time gap at the closing speed, and nothing entering the
  lane from a junction just behind), it steers one lane over (manoeuvre ``out``) and settles on the
  new lane's centre (``back``), the same two phases as an overtake, so the primitives label a cut_out
  and then a cut_in. Without a gap it waits ``CHANGE_WAIT_M`` before the lane's end. It does not
  overtake while a lane change is due.
* **Passing in its own direction** on multi-lane roads: behind a queue it would overtake, it first
  looks for a side lane in its own direction (the left one first) with a lane change's gap beside
  it. With one, it changes into it as into a lane its route asks for; once its centre crosses, the
  world re-plans the route from that lane (:func:`mtlfd.sim.planner.change_into`), which changes back
  past the queue only where its next turn leaves from the lane it left (the lane change rules give
  the room: ``CHANGE_BACK_M`` to the car it passed).
  Without one, it overtakes through the opposite lane as on a one-lane road (from the inner lane).
"""

from __future__ import annotations

import math

import numpy as np

from mtlfd.names import MANOEUVRES
from mtlfd.registries import EXPERTS
from mtlfd.sim.dynamics import A_MAX, B_MAX, LENGTH_M, STEER_MAX, WIDTH_M
from mtlfd.sim.traffic import FAR_M
from mtlfd.sim.world import World

#: Overtaking states (the ``manoeuvre`` codes of the dataset).
KEEP, OUT, BACK = (MANOEUVRES.index(m) for m in ("keep", "out", "back"))

#: Bumped whenever the expert drives differently for the same seed; ``expert.version`` in the sim
#: config (and so the dataset card) names it, and a config naming another version is refused.
#: (Lane changes on multi-lane roads came without a bump: single-lane towns drive as before, and
#: multi-lane towns were refused until then.)
EXPERT_VERSION = 8

#: A stopped vehicle with anything closer ahead than this (metres) is in a queue, not overtaken.
QUEUE_GAP_M = 20.0
#: Overtaking: at most this many vehicles are passed at once; a vehicle slower than this share of
#: the limit counts as much slower; the decision is taken within ``max(OVERTAKE_LOOK_M, 2 s * v)``
#: of it; the ego returns ``RETURN_M`` past the last one; the oncoming gap must exceed the pass
#: distance plus what the oncoming car drives in the pass time (+ ``LANE_CHANGE_S``) by ``SAFETY_M``.
MAX_QUEUE, SLOW_FRACTION, OVERTAKE_LOOK_M, RETURN_M = 3, 0.3, 25.0, 8.0
LANE_CHANGE_S, SAFETY_M = 2.0, 15.0
#: Once in the opposite lane, an oncoming car closer than this (bumper gap, m) ends the pass.
ABORT_M = 12.0
#: Bumper gap (m) the swing out needs: closer behind a stopped car the bicycle cannot clear its
#: corner (a 35 deg lock turns on a ~7.5 m radius) and would run into it.
SWING_M = 8.0
#: A lane change needs this bumper gap (m) to the car ahead in the side lane plus 2 s of closing on
#: it, and this much to the car behind there plus 1 s at its speed and 2 s of its closing; without
#: one the ego waits this far before its lane's end (room to swing over once a gap comes).
CHANGE_FRONT_M, CHANGE_BACK_M, CHANGE_WAIT_M = 10.0, 6.0, 15.0


class RuleBasedExpert:
    """Privileged driver producing clean (steer, throttle, brake).

    Args:
        a_max: m/s^2 comfortable acceleration; b_comf: m/s^2 comfortable braking.
        headway_s: desired time gap; min_gap_m: standstill gap.
        speed_margin: fraction of the speed limit it aims for.
        overtake: allow overtaking through the opposite lane.
        cross_gain: Stanley cross-track gain (1/s).
        version: must equal :data:`EXPERT_VERSION` (a dataset made by an older expert is another dataset).

    Raises:
        ValueError: for another ``version``.
    """

    def __init__(
        self,
        a_max: float = 2.5,
        b_comf: float = 3.5,
        headway_s: float = 1.2,
        min_gap_m: float = 3.0,
        speed_margin: float = 0.95,
        overtake: bool = True,
        cross_gain: float = 1.5,
        version: int = EXPERT_VERSION,
    ) -> None:
        if version != EXPERT_VERSION:
            raise ValueError(
                f"expert.version is {version!r}, but this rule_based expert is version {EXPERT_VERSION}; "
                f"set expert.version={EXPERT_VERSION} (older versions cannot be reproduced)"
            )
        self.a_max, self.b_comf, self.headway_s, self.min_gap_m = a_max, b_comf, headway_s, min_gap_m
        self.speed_margin, self.allow_overtake, self.cross_gain = speed_margin, overtake, cross_gain
        self.reset()

    def reset(self) -> None:
        """Forgets per-episode state (overtaking manoeuvre, counters)."""
        self.state = KEEP
        self.passing: int = -1  # traffic row being overtaken
        self.overtakes = 0
        self.holding_back = False  # behind a passable queue, waiting for a gap in oncoming traffic
        self.changing_to: int = -1  # the side lane of a lane change under way
        self.lane_changes = 0
        self.side_passes = 0  # passes through a side lane in its own direction (multi-lane roads)

    @property
    def manoeuvre(self) -> int:
        """The lane manoeuvre behind the last controls (index into ``names.MANOEUVRES``), for labels."""
        return self.state

    def __call__(self, world: World) -> np.ndarray:
        """Clean controls (3,) float32 for the world's current state."""
        if not self._update_lane_change(world):
            self._update_overtake(world)
        wait = self.state == BACK and self._waiting_to_return(world)
        offset = -world.town.lane_width if self.state == OUT or wait else 0.0
        if self.changing_to >= 0 and self.state == OUT:
            left = world.town.side_lanes[world.lane, 0] == self.changing_to
            offset = (-1.0 if left else 1.0) * world.town.lane_width
        steer = self._steer(world, offset)
        accel = self._accel(world)
        if accel >= 0.0:
            return np.array([steer, min(accel / A_MAX, 1.0), 0.0], np.float32)
        return np.array([steer, 0.0, min(-accel / B_MAX, 1.0)], np.float32)

    # ---- lateral --------------------------------------------------------------------------------
    def _steer(self, world: World, offset: float) -> float:
        """Curvature feed-forward + Stanley feedback on heading and cross-track error (metres, + right)."""
        ego = world.ego
        preview = world.route_s + 0.5 * ego.speed / world.cfg.record_hz  # half a control period ahead
        _, head = world.route.pose(np.array([preview - 0.5, preview + 0.5, world.route_s]))
        curvature = _wrap(float(head[1] - head[0]))  # rad per metre (the samples are 1 m apart)
        idx, _ = world.route.locate(np.array([preview]))
        on_road = not world.town.is_connector[world.route.lanes[idx[0]]]
        error = world.lateral - (offset if on_road else 0.0)
        # The bicycle's centre moves at heading + slip: on a curve of this curvature it runs on the
        # path when its heading trails the tangent by the slip angle. Aiming the heading at the
        # tangent itself put the car ~1 m inside every right turn (onto the corner's sidewalk).
        slip = math.asin(np.clip(0.5 * curvature * LENGTH_M, -0.99, 0.99))
        heading_error = _wrap(float(head[2]) - slip - ego.heading)  # at the ego: a previewed one cuts corners
        feed_forward = math.atan(2.0 * math.tan(slip))
        delta = feed_forward + heading_error + math.atan(-self.cross_gain * error / (ego.speed + 1.0))
        return float(np.clip(delta / STEER_MAX, -1.0, 1.0))

    # ---- longitudinal ---------------------------------------------------------------------------
    def target_speed(self, world: World) -> float:
        """m/s: the lane's limit, lowered so that the next turning connector is taken at its limit."""
        town = world.town
        v = self.speed_margin * town.speed_limit[world.lane]
        i = world.route.next_road_step(world.route_index)  # past a lane change along this road
        to_end = town.length[world.lane] - world.lane_s
        for nxt in world.route.lanes[i : i + 2]:
            v = min(
                v, math.sqrt(town.speed_limit[nxt] ** 2 + 2.0 * 0.5 * self.b_comf * max(to_end - 2.0, 0.0))
            )
            to_end += town.length[nxt]
        return max(v, 0.5)

    def _accel(self, world: World) -> float:
        """m/s^2 from an IDM on the closest obstacle (vehicle, stop line or pedestrian)."""
        gap, lead_v = self._obstacle(world)
        v = world.ego.speed
        v0 = self.target_speed(world)
        s_star = self.min_gap_m + max(
            0.0, v * self.headway_s + v * (v - lead_v) / (2 * math.sqrt(self.a_max * self.b_comf))
        )
        acc = self.a_max * (1.0 - (v / v0) ** 4 - (s_star / max(gap, 0.1)) ** 2)
        acc = min(acc, 2.0 * (v0 - v))  # track the speed profile when above it (IDM alone brakes too softly)
        if v < 0.2 and gap < self.min_gap_m + 0.5:
            acc = min(acc, -0.5 * B_MAX)  # hold the car at a standstill
        return float(np.clip(acc, -B_MAX, self.a_max))

    def _obstacle(self, world: World) -> tuple[float, float]:
        """(gap m, its speed m/s) of the most constraining obstacle ahead."""
        t = world.traffic
        if self.changing_to >= 0 or world.route.pending_change(world.route_index) >= 0:
            gap, lead_v = self._change_gap(world)
        elif self.state == KEEP:
            gap, lead_v = float(t.gap[0]), float(t.lead_v[0])
            if self.holding_back and t.leader[0] >= 1:
                gap -= SWING_M + 1.0 - self.min_gap_m  # wait where it can still swing out
        elif self.state == OUT:
            # Passing: the oncoming car counts as a standing obstacle. The time-gap test left room
            # for its approach; braking hard for it would only keep the ego longer in its way.
            gap, lead_v = self._oncoming(world)[0], 0.0
        else:
            gap, lead_v = self._own_lane_gap(world)  # returning: its own lane's traffic and line
            if world.in_opposite_lane:  # ... and what it still faces there
                oncoming = self._oncoming(world)[0]
                if self._waiting_to_return(world):
                    # Wait where it can still swing back: standing nose to nose with an oncoming car
                    # (which waits for the ego), it could not turn out of its way; standing close to
                    # its own lane's line or car, it could not turn into its lane before them.
                    room = SWING_M + 1.0 - self.min_gap_m
                    gap, oncoming = gap - room, oncoming - room
                gap = min(gap, oncoming)
        ped_gap = self._pedestrian_gap(world)
        if ped_gap < gap:
            gap, lead_v = ped_gap, 0.0
        return gap, lead_v

    def _pedestrian_gap(self, world: World) -> float:
        """Metres to the nearest pedestrian within reach of the route ahead (now or 1.5 s later)."""
        peds = world.peds
        ego = world.ego
        near = np.flatnonzero(np.linalg.norm(peds.pos - ego.position, axis=1) < 35.0)
        if len(near) == 0:
            return FAR_M
        s = world.route_s + np.arange(0.0, 30.0, 1.0)
        path, head = world.route.pose(s)
        if self.state == OUT:  # the path runs one lane to the left (negative lateral)
            left = -world.town.lane_width * np.stack([-np.sin(head), np.cos(head)], axis=1)
            path = np.concatenate([path, path + left])
        best = FAR_M
        for future in (0.0, 1.5):
            p = peds.pos[near] + peds.velocity[near] * future
            d = np.linalg.norm(p[:, None] - path[None], axis=-1)
            hit = d.min(axis=1) < 1.0 + 0.5 * WIDTH_M
            if hit.any():
                along = np.argmin(d[hit], axis=1) % len(s)
                best = min(best, float(along.min()) - 0.5 * LENGTH_M - 1.0)
        return best

    # ---- lane changes along the road ---------------------------------------------------------------
    def _update_lane_change(self, world: World) -> bool:
        """Starts, follows and ends a lane change the route asks for; True while one is due or under way
        (no overtaking then)."""
        if self.changing_to >= 0:
            if world.lane == self.changing_to:  # the centre has crossed: settle on the new lane
                self.state = BACK
                if abs(world.lateral) < 0.4:
                    self.state, self.changing_to = KEEP, -1
            return True
        target = world.route.pending_change(world.route_index)
        if target < 0 or self.state != KEEP:
            return False
        if world.traffic.gap[0] > SWING_M and self._change_clear(world, target):
            self.state, self.changing_to = OUT, target
            self.lane_changes += 1
        return True

    def _change_clear(self, world: World, target: int) -> bool:
        """True when side lane ``target`` has room beside the ego (see ``CHANGE_*_M``)."""
        t, town = world.traffic, world.town
        v = world.ego.speed
        rows = np.flatnonzero(t.lane == target)
        rows = rows[rows > 0]
        rel = t.s[rows] - world.lane_s  # parallel lanes share their arc length; + ahead
        gap = np.abs(rel) - 0.5 * (t.length[rows] + LENGTH_M)
        ahead = rel >= 0
        need = np.where(
            ahead,
            CHANGE_FRONT_M + 2.0 * np.maximum(v - t.v[rows], 0.0),
            CHANGE_BACK_M + 1.0 * t.v[rows] + 2.0 * np.maximum(t.v[rows] - v, 0.0),
        )
        if (gap < need).any():
            return False
        entering = np.isin(t.lane[1:], self._feeders(town, target))  # about to enter it behind the ego
        return not (entering.any() and world.lane_s < 30.0 + 2.0 * v)

    def _change_gap(self, world: World) -> tuple[float, float]:
        """(gap m, its speed m/s) ahead while a lane change is due or under way: the own lane's, the
        side lane's car ahead once moving over, and the wait point before the lane's end until then."""
        t, town = world.traffic, world.town
        gap, lead_v = float(t.gap[0]), float(t.lead_v[0])
        if self.changing_to >= 0 and world.lane != self.changing_to:
            rows = np.flatnonzero((t.lane == self.changing_to) & (t.s > world.lane_s))
            rows = rows[rows > 0]
            if len(rows):
                k = rows[np.argmin(t.s[rows])]
                ahead = float(t.s[k] - world.lane_s - 0.5 * (t.length[k] + LENGTH_M))
                if ahead < gap:
                    gap, lead_v = ahead, float(t.v[k])
        elif self.changing_to < 0:
            wait = float(town.length[world.lane] - world.lane_s - CHANGE_WAIT_M - 0.5 * LENGTH_M)
            if wait < gap:
                gap, lead_v = wait, 0.0
        return gap, lead_v

    # ---- overtaking -----------------------------------------------------------------------------
    def _update_overtake(self, world: World) -> None:
        if not self.allow_overtake:
            return
        t, town = world.traffic, world.town
        self.holding_back = False
        if self.state == KEEP:
            pass_m = pass_distance(world)
            self.holding_back = pass_m is not None
            if pass_m is None:
                return
            side = self._side_lane_to_pass(world)
            if side >= 0:  # a lane change the route does not ask for: the world re-plans on crossing
                self.state, self.changing_to, self.holding_back = OUT, side, False
                self.lane_changes, self.side_passes = self.lane_changes + 1, self.side_passes + 1
            elif self._should_overtake(world, pass_m):
                self.state, self.passing = OUT, queue_head(world)[0]
                self.overtakes += 1
        elif self.state == OUT:
            k = self.passing
            drove_on = t.v[k] >= SLOW_FRACTION * town.speed_limit[world.lane] and t.stop_timer[k] <= 0
            passed = self._passed(world) or drove_on  # it drove on: back in behind it
            lane_left = town.length[world.lane] - world.lane_s
            if passed or lane_left < 20.0 or town.is_connector[world.lane]:
                self.state = BACK
            elif self._oncoming(world)[0] < (ABORT_M if world.in_opposite_lane else 40.0):
                # Abort before committing; once out, only when an oncoming car stands close ahead
                # (it would wait for the ego, and the ego for it) or closes in.
                self.state = BACK
        elif abs(world.lateral) < 0.4:
            self.state, self.passing = KEEP, -1

    def _passed(self, world: World) -> bool:
        t = world.traffic
        k = self.passing
        if k < 0 or t.lane[k] != world.lane:
            return True
        return world.lane_s > t.s[k] + 0.5 * t.length[k] + LENGTH_M + RETURN_M

    def _side_lane_to_pass(self, world: World) -> int:
        """The side lane in the ego's own direction to pass a passable queue through (the left one
        first), when it has room beside the ego (:meth:`_change_clear`) and the ego room to swing out;
        -1 otherwise (one-lane roads: always)."""
        if world.traffic.gap[0] < SWING_M:
            return -1
        for side in world.town.side_lanes[world.lane]:
            if side >= 0 and self._change_clear(world, int(side)):
                return int(side)
        return -1

    def _should_overtake(self, world: World, pass_m: float) -> bool:
        """Through the opposite lane, past a passable queue ``pass_m`` metres long: room to swing out,
        and an oncoming gap that exceeds the pass distance plus what the oncoming car drives meanwhile
        (a time-gap test)."""
        if world.traffic.gap[0] < SWING_M or world.town.opposite[world.lane] < 0:
            return False
        gap, closing = self._oncoming(world)
        return gap > pass_m + max(-closing, 0.0) * self._pass_time(world, pass_m) + SAFETY_M

    def _pass_time(self, world: World, pass_m: float) -> float:
        """Seconds to drive ``pass_m`` metres from the current speed (accelerating at ``a_max`` towards
        the target speed), plus ``LANE_CHANGE_S`` to swing out."""
        v, v0, a = world.ego.speed, max(self.target_speed(world), 1.0), self.a_max
        t_acc = max(v0 - v, 0.0) / a
        d_acc = (v + v0) / 2.0 * t_acc
        if d_acc >= pass_m:
            return (math.sqrt(v * v + 2.0 * a * pass_m) - v) / a + LANE_CHANGE_S
        return t_acc + (pass_m - d_acc) / v0 + LANE_CHANGE_S

    def _waiting_to_return(self, world: World) -> bool:
        """True while the ego, still wholly in the opposite lane, has no room to merge back: once the
        swing back has begun it goes on (turning back out, it stood nose to nose with oncoming cars)."""
        started = abs(world.lateral) < world.town.lane_width - 0.5
        return world.in_opposite_lane and not started and not self._merge_clear(world)

    def _merge_clear(self, world: World) -> bool:
        """True when no vehicle in the ego's own lane is beside it or closing from less than 1.5 s behind."""
        t = world.traffic
        rows = np.flatnonzero(t.lane == world.lane)
        rows = rows[rows > 0]
        rel = t.s[rows] - world.lane_s  # + ahead
        reach = 0.5 * (t.length[rows] + LENGTH_M) + 2.0
        return not ((rel < reach) & (rel > -reach - 1.5 * t.v[rows])).any()

    def _own_lane_gap(self, world: World) -> tuple[float, float]:
        """(bumper gap m, its speed m/s) to the vehicle or stop line ahead in the ego's own lane."""
        t, town = world.traffic, world.town
        if not world.in_opposite_lane:
            return float(t.gap[0]), float(t.lead_v[0])
        # From the opposite lane the ego asks for no admission: its line stands. A car driving
        # beside it counts as ahead (a negative gap): the ego drops back to merge in behind it,
        # instead of running abreast of it, never clear to return, to the end of the block.
        gap, speed = float(town.length[world.lane] - world.lane_s - 1.0 - 0.5 * LENGTH_M), 0.0
        beside = t.s + 0.5 * (t.length + LENGTH_M) + 2.0 > world.lane_s
        rows = np.flatnonzero((t.lane == world.lane) & ((t.s > world.lane_s) | (beside & (t.v > 1.0))))
        rows = rows[rows > 0]
        if len(rows):
            k = rows[np.argmin(t.s[rows])]
            ahead = float(t.s[k] - 0.5 * (t.length[k] + LENGTH_M) - world.lane_s)
            if ahead < gap:
                gap, speed = ahead, float(t.v[k])
        return gap, speed

    def _oncoming(self, world: World) -> tuple[float, float]:
        """(metres, -its speed) of the nearest vehicle ahead of or beside the ego in the opposite lane
        (closing = negative; a car beside it gives a negative gap)."""
        t, town = world.traffic, world.town
        opp = town.opposite[world.lane]
        if opp < 0:
            return FAR_M, 0.0
        ego_opp_s = town.length[opp] - world.lane_s
        # A car still beside the ego counts too (a negative gap): swinging out into one standing at
        # its line, its centre just behind the ego's, was a collision.
        reach = 0.5 * (t.length + LENGTH_M) + 1.0
        rows = np.flatnonzero((t.lane == opp) & (t.s < ego_opp_s + reach))
        rows = rows[rows > 0]
        gap, speed = FAR_M, 0.0
        if len(rows):
            k = rows[np.argmax(t.s[rows])]
            gap, speed = float(ego_opp_s - t.s[k] - 0.5 * (t.length[k] + LENGTH_M)), float(t.v[k])
        if np.isin(t.lane[1:], self._feeders(town, opp)).any():
            gap = min(gap, float(ego_opp_s))  # something is about to enter the opposite lane
        return gap, -speed

    def _feeders(self, town, lane: int) -> list[int]:
        """Connectors that lead into ``lane`` (cached per town)."""
        if getattr(self, "_feeder_town", None) is not town:
            self._feeder_town, self._feeder = town, {}
            for c in np.flatnonzero(town.is_connector):
                self._feeder.setdefault(town.successors[c][0], []).append(int(c))
        return self._feeder.get(lane, [])


def queue_head(world: World) -> tuple[int, int]:
    """(row, count) of the first vehicle of the queue the ego is behind on its lane (-1 if none).

    The queue is the chain of vehicles on the ego's lane each closer than ``QUEUE_GAP_M`` behind
    the next; its head is the first one with a longer gap ahead of it (or held by an obstacle).
    """
    t = world.traffic
    head, count = int(t.leader[0]), 1
    if head < 1 or t.lane[head] != world.lane:
        return -1, 0
    while True:
        nxt = int(t.leader[head])
        if nxt < 1 or t.lane[nxt] != world.lane or t.gap[head] >= QUEUE_GAP_M or count > MAX_QUEUE:
            return head, count
        head, count = nxt, count + 1


def pass_distance(world: World) -> float | None:
    """Metres to drive to pass the queue ahead, or None when it is not one to pass.

    Passable: up to ``MAX_QUEUE`` vehicles on the ego's road lane with a stopped or much slower
    head that no stop line, light or pedestrian holds, far enough from the junction that the ego
    can return ``RETURN_M`` past the head with 20 m of road to spare. The ``lead_passable`` label
    (``mtlfd.sim.affordances``) is this rule: the queue the expert holds back behind, then passes.
    """
    t, town = world.traffic, world.town
    lane = world.lane
    if town.is_connector[lane]:
        return None
    head, count = queue_head(world)
    if head < 1 or count > MAX_QUEUE or t.gap[0] > max(OVERTAKE_LOOK_M, 2.0 * world.ego.speed):
        return None
    slow_v = SLOW_FRACTION * town.speed_limit[lane]
    slow = t.stop_timer[head] > 0 or t.v[head] < slow_v
    # Held: something close ahead of the head (a stop line, a light, a pedestrian, a car on the
    # next lane), the head stands near the junction, or the next car ahead on the lane is also
    # stopped or crawling (a queue at a light with a gap in it, which moves off as one) -- then
    # it is a queue to wait in. Passing one left the ego beside it with no slot to return to.
    ahead = int(t.leader[head])
    queued_ahead = ahead >= 1 and t.lane[ahead] == lane and t.v[ahead] < slow_v
    held = t.gap[head] < QUEUE_GAP_M or town.length[lane] - t.s[head] < 45.0 or queued_ahead
    pass_m = float(t.s[head] + 0.5 * t.length[head] - world.lane_s + 1.5 * LENGTH_M + RETURN_M)
    if not slow or held or town.length[lane] - world.lane_s < pass_m + 20.0:
        return None
    return pass_m


def _wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def build_rule_based(**kwargs: float) -> RuleBasedExpert:
    """``EXPERTS`` factory for ``{type: rule_based, ...}``."""
    return RuleBasedExpert(**kwargs)


EXPERTS.register("rule_based", build_rule_based)
