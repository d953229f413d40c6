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
* **Opportunistic overtaking** (like the paper's demonstrator): when the vehicle ahead on a road lane
  is within 25 m and stopped or crawling for a reason other than a queue or a junction, and the
  opposite lane is free of vehicles (and of anything about to enter it) for 90 m with enough road left
  before the junction, the expert pulls into the opposite lane, passes, and returns 8 m past it.
"""

from __future__ import annotations

import math

import numpy as np

from mtlfd.data.schema import MANOEUVRES
from mtlfd.registries import EXPERTS
from mtlfd.sim.dynamics import A_MAX, B_MAX, LENGTH_M, STEER_MAX, WIDTH_M
from mtlfd.sim.traffic import FAR_M
from mtlfd.sim.world import World

#: Overtaking states (the ``manoeuvre`` codes of the dataset).
KEEP, OUT, BACK = (MANOEUVRES.index(m) for m in ("keep", "out", "back"))

#: Bumped whenever the expert drives differently for the same seed; ``expert.version`` in the sim
#: config (and so the dataset card) names it, and a config naming another version is refused.
EXPERT_VERSION = 2

#: A stopped vehicle with anything closer ahead than this (metres) is in a queue, not overtaken.
QUEUE_GAP_M = 20.0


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

    @property
    def manoeuvre(self) -> int:
        """The lane manoeuvre behind the last controls (index into ``schema.MANOEUVRES``), for labels."""
        return self.state

    def __call__(self, world: World) -> np.ndarray:
        """Clean controls (3,) float32 for the world's current state."""
        self._update_overtake(world)
        offset = -world.town.lane_width if self.state == OUT else 0.0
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
        i = world.route_index
        to_end = town.length[world.lane] - world.lane_s
        for nxt in world.route.lanes[i + 1 : i + 3]:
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
        if self.state == KEEP:
            gap, lead_v = float(t.gap[0]), float(t.lead_v[0])
        else:
            gap, lead_v = self._oncoming(world)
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

    # ---- overtaking -----------------------------------------------------------------------------
    def _update_overtake(self, world: World) -> None:
        if not self.allow_overtake:
            return
        t, town = world.traffic, world.town
        if self.state == KEEP:
            if self._should_overtake(world):
                self.state, self.passing = OUT, int(t.leader[0])
                self.overtakes += 1
        elif self.state == OUT:
            passed = self._passed(world)
            lane_left = town.length[world.lane] - world.lane_s
            if passed or lane_left < 20.0 or town.is_connector[world.lane]:
                self.state = BACK
            elif not world.in_opposite_lane and self._oncoming(world)[0] < 40.0:
                self.state = BACK  # abort before committing
        elif abs(world.lateral) < 0.4:
            self.state, self.passing = KEEP, -1

    def _passed(self, world: World) -> bool:
        t = world.traffic
        k = self.passing
        if k < 0 or t.lane[k] != world.lane:
            return True
        return world.lane_s > t.s[k] + 0.5 * t.length[k] + LENGTH_M + 8.0

    def _should_overtake(self, world: World) -> bool:
        t, town = world.traffic, world.town
        lane, k = world.lane, int(t.leader[0])
        if k < 1 or town.is_connector[lane] or town.opposite[lane] < 0 or t.lane[k] != lane:
            return False
        if t.gap[0] > 25.0 or world.ego.speed > 6.0:
            return False
        slow = t.stop_timer[k] > 0 or t.v[k] < 0.3 * town.speed_limit[lane]
        # Queued: something (vehicle, stop line, pedestrian) is close ahead of it -- ``leader`` alone
        # names the next vehicle at any distance -- or it stands near the junction.
        queued = t.gap[k] < QUEUE_GAP_M or (town.length[lane] - t.s[k]) < 45.0
        room = town.length[lane] - world.lane_s > t.gap[0] + t.length[k] + LENGTH_M + 35.0
        return bool(slow and not queued and room and self._oncoming(world)[0] > 90.0)

    def _oncoming(self, world: World) -> tuple[float, float]:
        """(metres, -its speed) of the nearest vehicle ahead in the opposite lane (closing = negative)."""
        t, town = world.traffic, world.town
        opp = town.opposite[world.lane]
        if opp < 0:
            return FAR_M, 0.0
        ego_opp_s = town.length[opp] - world.lane_s
        rows = np.flatnonzero((t.lane == opp) & (t.s < ego_opp_s))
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


def _wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def build_rule_based(**kwargs: float) -> RuleBasedExpert:
    """``EXPERTS`` factory for ``{type: rule_based, ...}``."""
    return RuleBasedExpert(**kwargs)


EXPERTS.register("rule_based", build_rule_based)
