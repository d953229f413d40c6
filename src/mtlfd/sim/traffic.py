"""Fast NPC traffic: vehicles as numpy arrays driving lane centrelines with a vectorised IDM.

Stock highway-env scans every vehicle for every vehicle and applies intersection rules pairwise, which
costs ~0.3 s per step at 120 vehicles. Here each vehicle is a row ``(lane, s, speed, ...)``; one
``lexsort`` per step orders the vehicles along every lane, which gives each vehicle its leader (in its
lane, or the first vehicle of the next one or two lanes) in O(N log N). Junctions use a reservation
rule rather than pairwise negotiation:

* only the vehicle nearest the end of a lane (its *head*) may ask to enter the junction, once it is
  within its comfortable braking distance + 10 m of the stop line;
* it is admitted when its light is green (or yellow and it cannot stop comfortably), no connector
  that crosses or merges with its own is occupied or reserved, its exit lane has room (no blocking the
  box; ``HEAD_ON_M`` more when the ego stands in it facing the entrant, after an overtake), and no
  approaching head on green with a higher-priority conflicting movement is waiting (priorities form a
  strict order, so two heads never yield to each other); a left turner that has waited at the line
  may clear the junction on yellow or in the all-red after it, as drivers do (NPCs only: the ego,
  standing at its line, waits for the next green -- pulling away on a yellow, it reached the line on
  red);
* a grant is given back when the movement turns red before the vehicle reaches its line and it can
  still stop comfortably; the ego gives it back already at yellow (a grant taken on the last of the
  green, then slowing for its turn, would otherwise reach the line on red), unless it is pulling
  away from the line (``STANDING_MS`` to ``YELLOW_REVOKE_MS``): a grant held standing at the line
  (for a pedestrian crossing in front) is given back too, since pulling away on the yellow it reached
  the line on red;
* a head that has waited more than ``deadlock_s`` ignores priorities (still never a conflict);
* with ``claim_s`` set (``sim=two_lane`` sets it; off by default, so single-lane towns drive as they
  were measured), a head that has waited more than ``claim_s`` at its line on a movement that may go
  *claims* it: no
  other head whose movement conflicts is admitted (a higher-priority claimant excepted) until it is
  in, so a turn across a steady stream gets its gap once the junction clears, as drivers yield to
  someone who has waited long. Two lanes of oncoming traffic (``town.lanes=2``) left no gap otherwise:
  a left-turn queue stood for minutes on a green.

On multi-lane roads NPCs change lanes by MOBIL (Kesting, Treiber & Helbing 2007, the model behind
highway-env's ``MOBIL`` vehicles), vectorised over the array: a vehicle mid-block moves to a side
lane when its own IDM acceleration there, plus ``politeness`` times the change in its new follower's,
beats staying by ``lane_change_gain``, and neither the new nor the old follower would have to brake
harder than ``lane_change_safe_brake``. The change is instant in the lane tables (the new follower
follows it at once) and continuous on the road: the vehicle keeps a lateral offset from its new lane's
centreline that it drives down to zero in ``lane_change_s``, so its pose, its footprint in collision
tests and its image move over smoothly. While it still overlaps the lane it left (and the ego while
it moves over, row 0's ``lat``), it straddles both: it follows the vehicle ahead in either lane, and
the vehicle behind it in either lane follows it. Without that, a car that pulled out from behind the
stopped ego drove into its rear while moving over (6 of 7 collisions in 100 two-lane episodes).

NPCs let the ego in: while it waits to change into a side lane for its turn, or to return from the
opposite lane after an overtake (``ego_merge_lane``, with ``ego_merge_s`` its position along that
lane), an NPC behind it in that lane, within ``MERGE_COURTESY_M``, that can still stop comfortably
short of the slot beside the ego stops there, ``MERGE_ROOM_M`` behind it. In a queue at a light the
lane otherwise never had a gap beside the ego (the queue moves up as one), and it stood there until
the episode ended ``stuck``.

Row 0 is the ego: the world writes its lane position and speed, and it takes part in occupancy,
leader look-up and admission exactly like an NPC, but it is not integrated here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtlfd.sim.state import GREEN, RED, YELLOW
from mtlfd.sim.town import Town

#: A gap this large (metres) means "nothing ahead".
FAR_M = 1.0e3

#: Metres into a connector within which it still overlaps the other connectors of its lane: a right
#: (left) turn's centreline is ~1.9 m, a car width, from the straight one only after ~6 (7) m. A car
#: standing with its rear 4.5 m in was not followed, and the ego ran into it.
MOUTH_M = 8.0

#: m/s above which the ego gives a junction grant back when its light turns yellow and it can still
#: stop comfortably; slower, it is pulling away from the line and goes on.
YELLOW_REVOKE_MS = 2.0

#: m/s below which a vehicle counts as standing (its wait at the line runs; the ego standing on a
#: grant gives it back at yellow).
STANDING_MS = 0.5

#: Metres of extra standstill gap an NPC keeps to the ego when the ego faces it in its lane (an
#: overtake that could not return in time): the room the ego needs to swing back into its own lane.
#: Closing up bumper to bumper left both waiting for each other until the episode ended ``stuck``.
HEAD_ON_M = 15.0

#: An NPC changes lanes at most once per this many seconds, and only this far (metres) past a lane's
#: start and before its end (not into a junction queue, where its turn decides its lane).
LANE_CHANGE_COOLDOWN_S, LANE_CHANGE_FROM_M, LANE_CHANGE_BEFORE_END_M = 10.0, 10.0, 40.0

#: Metres behind the waiting ego within which side-lane NPCs let it in, and the room they leave.
MERGE_COURTESY_M, MERGE_ROOM_M = 30.0, 8.0

#: Car colours (RGB) NPCs are painted with.
PALETTE = np.array(
    [[200, 30, 30], [30, 60, 200], [230, 230, 230], [40, 40, 40], [120, 120, 130], [220, 180, 30],
     [30, 140, 60], [150, 60, 160], [240, 120, 20], [90, 170, 210]],
    dtype=np.uint8,
)  # fmt: skip


@dataclass(frozen=True)
class TrafficParams:
    """IDM and junction parameters (SI units).

    Attributes:
        a_max: m/s^2 maximum acceleration; b_comf: m/s^2 comfortable braking; b_hard: m/s^2 emergency.
        headway_s: desired time gap; min_gap_m: standstill gap (bumper to bumper).
        speed_factor: (lo, hi) of each NPC's desired speed as a fraction of the limit.
        sudden_stop_rate: (lo, hi) per-second probability that a moving NPC brakes to a halt
            ("temporal noise", paper 4.1); each NPC draws its own rate uniformly from the range.
        sudden_stop_s: (lo, hi) seconds an NPC then stays stopped; each NPC draws its own duration.
        broken_down: (lo, hi) vehicles per episode, drawn uniformly (at most one per 30 NPCs), that
            stand broken down mid-block from the start; the first stands on the ego's route ahead.
        broken_down_s: (lo, hi) seconds a broken-down vehicle stands before it drives on.
        deadlock_s: seconds a waiting head yields to priority before it ignores it.
        claim_s: seconds a waiting head waits before it claims its movement (module docstring); None:
            never.
        politeness: MOBIL's weight of the new follower's loss in a lane-change decision.
        lane_change_gain: m/s^2 a lane change must gain (MOBIL's threshold).
        lane_change_safe_brake: m/s^2 the new or old follower may have to brake at most.
        lane_change_s: seconds the move across to the new lane's centreline takes.
    """

    a_max: float = 3.0
    b_comf: float = 3.0
    b_hard: float = 8.0
    headway_s: float = 1.0
    min_gap_m: float = 2.0
    speed_factor: tuple[float, float] = (0.9, 1.0)
    sudden_stop_rate: tuple[float, float] = (0.002, 0.01)
    sudden_stop_s: tuple[float, float] = (2.0, 8.0)
    broken_down: tuple[int, int] = (1, 3)
    broken_down_s: tuple[float, float] = (30.0, 60.0)
    deadlock_s: float = 8.0
    claim_s: float | None = None
    politeness: float = 0.3
    lane_change_gain: float = 0.3
    lane_change_safe_brake: float = 3.0
    lane_change_s: float = 3.0

    def validate(self) -> None:
        """Raises ValueError naming the first range that is not ``0 <= lo <= hi`` (rates at most 1/s)."""
        for name in ("speed_factor", "sudden_stop_rate", "sudden_stop_s", "broken_down", "broken_down_s"):
            value = getattr(self, name)
            ok = isinstance(value, tuple) and len(value) == 2 and 0 <= value[0] <= value[1]
            if not ok or (name == "sudden_stop_rate" and value[1] > 1.0):
                allowed = "per-second rates in [0, 1]" if name == "sudden_stop_rate" else "values >= 0"
                raise ValueError(
                    f"traffic.{name} must be a [lo, hi] range with lo <= hi of {allowed}, got {value}"
                )
        if self.claim_s is not None and self.claim_s <= 0:
            raise ValueError(f"traffic.claim_s must be > 0 seconds or null, got {self.claim_s}")
        for name in ("politeness", "lane_change_gain", "lane_change_safe_brake", "lane_change_s"):
            if getattr(self, name) < 0 or (name == "lane_change_s" and self.lane_change_s == 0):
                raise ValueError(
                    f"traffic.{name} must be > 0 (politeness, gain: >= 0), got {getattr(self, name)}"
                )


class Traffic:
    """NPC vehicles (rows 1..N) plus the ego's lane state (row 0).

    Args:
        town: the town they drive in.
        n_npcs: number of NPC vehicles.
        params: IDM / junction parameters.
        rng: the episode's random generator (spawn, models, turns, sudden stops).
        ego_lane, ego_s: where the ego starts (NPCs are not spawned within 25 m of it).
        route_lanes: the ego's route; the first broken-down vehicle stands on it, ahead of the ego.

    Raises:
        ValueError: if the town has no room for ``n_npcs`` vehicles.
    """

    def __init__(
        self,
        town: Town,
        n_npcs: int,
        params: TrafficParams,
        rng: np.random.Generator,
        ego_lane: int,
        ego_s: float,
        route_lanes: np.ndarray | None = None,
    ) -> None:
        self.town, self.p, self.rng = town, params, rng
        m = n_npcs + 1
        self.lane = np.zeros(m, np.int64)
        self.s = np.zeros(m)
        self.v = np.zeros(m)
        self.length = rng.uniform(4.0, 5.2, m)
        self.width = rng.uniform(1.7, 2.0, m)
        self.height = rng.uniform(1.4, 1.9, m)
        self.color = PALETTE[rng.integers(0, len(PALETTE), m)]
        self.speed_factor = rng.uniform(*params.speed_factor, m)
        self.stop_rate = rng.uniform(*params.sudden_stop_rate, m)  # per NPC, 1/s
        self.stop_s = rng.uniform(*params.sudden_stop_s, m)  # per NPC, s
        self.admitted = np.zeros(m, bool)
        self.wait = np.zeros(m)
        self.stopped_for = np.zeros(m)  # seconds continuously below 0.1 m/s (stats, stuck detection)
        self.stop_timer = np.zeros(m)
        self.gap = np.full(
            m, FAR_M
        )  # metres bumper to bumper to whatever is ahead (leader, stop line, pedestrian)
        self.lead_v = np.zeros(m)
        self.leader = np.full(m, -1)
        self.lat = np.zeros(m)  # metres right of the lane centreline, driven to 0 after a lane change
        self.lat_rate = np.zeros(m)  # m/s of that move (for the heading)
        self.change_cooldown = np.zeros(m)
        self.lane_changes = 0  # NPC lane changes so far (statistics)
        self._succ, self._n_succ = _successor_table(town)
        self.lane[0], self.s[0] = ego_lane, ego_s
        self._spawn(n_npcs)
        self.broken = self._break_down(route_lanes)
        self.next_lane = self._choose_next(self.lane)
        self.ego_on_route = True  # False while the ego drives in the opposite lane (it asks for no admission)
        self.ego_may_enter = True  # False while the ego must still change lanes for its movement
        self.ego_merge_lane = -1  # the lane the ego waits to merge into (NPCs there let it in)
        self.ego_merge_s = 0.0  # the ego's arc length along that lane
        self.yielding = np.zeros(m, bool)  # rows stopping to let the ego in (they do not change lanes)

    @property
    def n(self) -> int:
        """Number of NPCs (rows 1..n)."""
        return len(self.lane) - 1

    def _spawn(self, n: int) -> None:
        """Drops NPCs on road lanes (uniform by length), >= 12 m apart and >= 25 m from the ego."""
        town = self.town
        roads = town.road_lane_ids
        usable = np.maximum(town.length[roads] - 20.0, 0.0)
        capacity = int((usable // 12.0).sum())
        if n > capacity // 2:
            raise ValueError(
                f"the town has room for about {capacity // 2} NPC vehicles, {n} requested; "
                "use a larger town or fewer vehicles"
            )
        placed: dict[int, list[float]] = {}
        k = 1
        while k <= n:
            lane = int(roads[self.rng.choice(len(roads), p=usable / usable.sum())])
            s = float(self.rng.uniform(5.0, town.length[lane] - 15.0))
            too_close = any(abs(s - o) < 12.0 for o in placed.get(lane, []))
            if too_close or (lane == self.lane[0] and abs(s - self.s[0]) < 25.0):
                continue
            placed.setdefault(lane, []).append(s)
            self.lane[k], self.s[k] = lane, s
            self.v[k] = self.speed_factor[k] * town.speed_limit[lane] * self.rng.uniform(0.5, 1.0)
            k += 1

    def _break_down(self, route_lanes: np.ndarray | None) -> np.ndarray:
        """Stops a few NPCs mid-block for ``broken_down_s``; returns their rows.

        Candidates stand on a road lane at least 30 m from its start and 45 m from its end (mid-block,
        not in a junction queue). The first is the one nearest ahead of the ego along its route, at
        least 40 m ahead, so that most episodes meet one; the others are drawn at random.
        """
        town, p = self.town, self.p
        count = min(int(self.rng.integers(p.broken_down[0], p.broken_down[1] + 1)), self.n // 30)
        rows = np.arange(1, self.n + 1)
        lane, s = self.lane[rows], self.s[rows]
        mid = rows[(s >= 30.0) & (town.length[lane] - s >= 45.0) & ~town.is_connector[lane]]
        chosen: list[int] = []
        if count and route_lanes is not None and len(mid):
            offset = np.concatenate([[0.0], np.cumsum(town.length[route_lanes[:-1]])]) - self.s[0]
            first = {int(ln): i for i, ln in reversed(list(enumerate(route_lanes)))}
            ahead = np.array(
                [
                    offset[first[int(self.lane[r])]] + self.s[r] if int(self.lane[r]) in first else np.inf
                    for r in mid
                ]
            )
            ahead[ahead < 40.0] = np.inf
            if np.isfinite(ahead).any():
                chosen.append(int(mid[np.argmin(ahead)]))
        rest = [r for r in mid if r not in chosen]
        chosen += [int(r) for r in self.rng.permutation(rest)[: max(count - len(chosen), 0)]]
        chosen = np.array(chosen[:count], np.int64)
        self.v[chosen] = 0.0
        self.stop_timer[chosen] = self.rng.uniform(*p.broken_down_s, len(chosen))
        return chosen

    def _choose_next(self, lanes: np.ndarray) -> np.ndarray:
        """A uniformly random successor of each lane (connectors have exactly one)."""
        pick = np.floor(self.rng.random(len(lanes)) * self._n_succ[lanes]).astype(np.int64)
        return self._succ[lanes, pick]

    def desired_speed(self) -> np.ndarray:
        """(N+1,) m/s: limit x each NPC's factor, lowered to take turning connectors at their limit."""
        town = self.town
        v0 = self.speed_factor * town.speed_limit[self.lane]
        to_end = np.maximum(town.length[self.lane] - self.s, 0.0)
        v_turn = town.speed_limit[self.next_lane]
        return np.minimum(v0, np.sqrt(v_turn**2 + 2.0 * self.p.b_comf * to_end))

    def update_leaders(self, stop_gap: np.ndarray) -> None:
        """Fills ``gap``, ``lead_v`` and ``leader`` (metres, m/s, row) for every vehicle.

        Args:
            stop_gap: (N+1,) metres to any extra stopped obstacle (pedestrian ahead), FAR_M if none.
        """
        town, lane, s = self.town, self.lane, self.s
        order = np.lexsort((s, lane))
        ls = lane[order]
        same_next = np.r_[ls[1:] == ls[:-1], False]
        leader = np.full(len(s), -1)
        leader[order[:-1][same_next[:-1]]] = order[1:][same_next[:-1]]
        first = np.r_[True, ls[1:] != ls[:-1]]
        first_id = np.full(town.n_lanes, -1)
        first_id[ls[first]] = order[first]
        # The last vehicle of a lane looks into the next lane, then the one after (connectors are short).
        tail = leader < 0
        n1 = self.next_lane
        ahead = np.where(tail, first_id[n1], -1)
        base = town.length[lane] - s
        n2 = self._succ[n1, 0]
        second = tail & (ahead < 0) & town.is_connector[n1]
        ahead = np.where(second, first_id[n2], ahead)
        base = base + np.where(second, town.length[n1], 0.0)
        leader = np.where(tail, ahead, leader)
        has = leader >= 0
        lead_s = np.where(has, s[np.maximum(leader, 0)], 0.0)
        gap = np.where(tail, base + lead_s, lead_s - s) - 0.5 * (
            self.length + self.length[np.maximum(leader, 0)]
        )
        gap = np.where(has, gap, FAR_M)
        leader, gap = self._diverging_leaders(tail, first_id, leader, gap)
        leader, gap = self._let_ego_in(leader, gap)
        leader, gap = self._straddling(leader, gap)
        gap = np.where((leader == 0) & ~self.ego_on_route & ~self.yielding, gap - HEAD_ON_M, gap)
        lead_v = np.where(leader >= 0, self.v[np.maximum(leader, 0)], 0.0)
        # Stop line: a vehicle not admitted stops 1 m before the end of a road lane.
        line = np.where(
            ~town.is_connector[lane] & ~self.admitted, town.length[lane] - s - 1.0 - 0.5 * self.length, FAR_M
        )
        for obstacle in (line, stop_gap):
            closer = obstacle < gap
            gap = np.where(closer, obstacle, gap)
            lead_v = np.where(closer, 0.0, lead_v)
            leader = np.where(closer, -1, leader)
        self.gap, self.lead_v, self.leader = gap, lead_v, leader
        self._first_id = first_id

    def _straddling(self, leader: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vehicles still overlapping the side lane their lateral offset points to (a lane change in
        progress) follow that lane's vehicle ahead, and its vehicle behind follows them."""
        town, s, half = self.town, self.s, 0.5 * self.length
        if town.lanes_per_direction < 2:
            return leader, gap
        rows = np.flatnonzero(np.abs(self.lat) > town.lane_width - 0.5 * (self.width + 2.0))
        others = town.side_lanes[self.lane[rows], np.where(self.lat[rows] > 0, 1, 0)]
        rows, others = rows[others >= 0], others[others >= 0]
        if len(rows) == 0:
            return leader, gap
        leader, gap = leader.copy(), gap.copy()
        for r, ahead, behind in zip(rows, *self._around(others, s[rows]), strict=True):
            if ahead >= 0 and s[ahead] - s[r] - half[ahead] - half[r] < gap[r]:
                gap[r], leader[r] = s[ahead] - s[r] - half[ahead] - half[r], ahead
            if behind >= 0 and s[r] - s[behind] - half[r] - half[behind] < gap[behind]:
                gap[behind], leader[behind] = s[r] - s[behind] - half[r] - half[behind], r
        return leader, gap

    def _around(self, lanes: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the nearest vehicle ahead of and behind arc length ``s`` on ``lanes`` (-1: none)."""
        order = np.lexsort((self.s, self.lane))
        key = self.lane[order] * 1.0e4 + self.s[order]
        pos = np.searchsorted(key, lanes * 1.0e4 + s)
        ahead = order[np.minimum(pos, len(order) - 1)]
        behind = order[np.maximum(pos - 1, 0)]
        ahead = np.where((pos < len(order)) & (self.lane[ahead] == lanes), ahead, -1)
        behind = np.where((pos > 0) & (self.lane[behind] == lanes), behind, -1)
        return ahead, behind

    def _let_ego_in(self, leader: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """NPCs behind the ego in the lane it waits to merge into stop short of the slot beside it."""
        self.yielding = np.zeros(len(self.s), bool)
        if self.ego_merge_lane < 0:
            return leader, gap
        s, v, ego_s = self.s, self.v, self.ego_merge_s
        room = ego_s - s - 0.5 * (self.length + self.length[0]) - MERGE_ROOM_M
        yielding = (self.lane == self.ego_merge_lane) & (s < ego_s) & (s > ego_s - MERGE_COURTESY_M)
        yielding &= (room >= v**2 / (2.0 * self.p.b_comf)) & (room < gap)
        yielding[0] = False
        self.yielding = yielding
        return np.where(yielding, 0, leader), np.where(yielding, room, gap)

    def _diverging_leaders(
        self, tail: np.ndarray, first_id: np.ndarray, leader: np.ndarray, gap: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Also follows the rearmost vehicle on the *other* connectors of one's own road lane.

        Connectors from one lane diverge from a shared mouth: a car turning right slowly still blocks
        the straight path for its first length, although it is not on the follower's next lane.
        """
        town, s = self.town, self.s
        on_road = tail & ~town.is_connector[self.lane]
        to_end = town.length[self.lane] - s
        for k in range(self._succ.shape[1]):
            other = first_id[self._succ[self.lane, k]]
            valid = on_road & (other >= 0) & (self._succ[self.lane, k] != self.next_lane)
            o = np.maximum(other, 0)
            valid &= s[o] - 0.5 * self.length[o] < MOUTH_M  # its rear is still in the shared mouth
            g = to_end + s[o] - 0.5 * (self.length + self.length[o])
            closer = valid & (g < gap)
            gap, leader = np.where(closer, g, gap), np.where(closer, other, leader)
        return leader, gap

    def idm(self) -> np.ndarray:
        """(N+1,) m/s^2 IDM acceleration from the current gaps, with sudden stops braking hard."""
        acc = self._idm(self.v, self.lead_v, self.gap, np.maximum(self.desired_speed(), 0.1))
        return np.where(self.stop_timer > 0, -self.p.b_hard, acc)

    def _idm(self, v: np.ndarray, lead_v: np.ndarray, gap: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """IDM acceleration (m/s^2) at speed ``v`` behind a leader at ``lead_v``, ``gap`` metres ahead."""
        p = self.p
        s_star = p.min_gap_m + np.maximum(
            0.0, v * p.headway_s + v * (v - lead_v) / (2.0 * np.sqrt(p.a_max * p.b_comf))
        )
        acc = p.a_max * (1.0 - (v / v0) ** 4 - (s_star / np.maximum(gap, 0.1)) ** 2)
        return np.clip(acc, -p.b_hard, p.a_max)

    def change_lanes(self, dt: float) -> np.ndarray:
        """MOBIL lane changes of NPCs mid-block on multi-lane roads (module docstring); returns their rows.

        Uses the gaps of the last :meth:`update_leaders`; a vehicle that changes is at once in its new
        lane, with a lateral offset it drives off in ``lane_change_s``.
        """
        town, p = self.town, self.p
        self.change_cooldown = np.maximum(self.change_cooldown - dt, 0.0)
        step = np.sign(self.lat) * np.minimum(np.abs(self.lat), town.lane_width / p.lane_change_s * dt)
        self.lat -= step
        self.lat_rate = -step / dt
        if town.lanes_per_direction < 2:
            return np.zeros(0, np.int64)
        lane, s, v = self.lane, self.s, self.v
        rows = np.arange(len(lane))
        able = (rows > 0) & ~town.is_connector[lane] & ~self.admitted & (self.stop_timer <= 0) & (v > 1.0)
        able &= (self.change_cooldown <= 0) & (s > LANE_CHANGE_FROM_M) & ~self.yielding  # it lets the ego in
        able &= town.length[lane] - s > LANE_CHANGE_BEFORE_END_M
        own = self.idm()
        v0 = np.maximum(self.desired_speed(), 0.1)
        best_gain, best_lane = np.full(len(lane), -np.inf), np.full(len(lane), -1)
        for side in (0, 1):
            target = town.side_lanes[lane, side]
            cand = np.flatnonzero(able & (target >= 0))
            if len(cand) == 0:
                continue
            ahead, behind = self._around(target[cand], s[cand])
            half = 0.5 * self.length
            gap_ahead = np.where(ahead >= 0, s[ahead] - s[cand] - half[ahead] - half[cand], FAR_M)
            gap_ahead = np.minimum(gap_ahead, town.length[lane[cand]] - s[cand] - 1.0 - half[cand])
            v_ahead = np.where(ahead >= 0, v[ahead], 0.0)
            mine = self._idm(v[cand], v_ahead, gap_ahead, v0[cand])
            f = np.maximum(behind, 0)
            gap_behind = np.where(behind >= 0, s[cand] - s[f] - half[cand] - half[f], FAR_M)
            theirs = self._idm(v[f], v[cand], gap_behind, v0[f])
            gain = mine - own[cand] + p.politeness * np.where(behind >= 0, theirs - own[f], 0.0)
            safe = (gap_ahead > p.min_gap_m) & (gap_behind > p.min_gap_m)
            safe &= (behind < 0) | (theirs > -p.lane_change_safe_brake)
            ok = safe & (gain > p.lane_change_gain) & (gain > best_gain[cand])
            best_gain[cand[ok]], best_lane[cand[ok]] = gain[ok], target[cand][ok]
        movers = np.flatnonzero(best_lane >= 0)
        movers = movers[self._old_follower_safe(movers)]
        if len(movers):
            left = town.side_lanes[lane[movers], 0] == best_lane[movers]
            self.lat[movers] += np.where(left, 1.0, -1.0) * town.lane_width  # still where it was
            self.lane[movers] = best_lane[movers]
            self.next_lane[movers] = self._choose_next(self.lane[movers])
            self.change_cooldown[movers] = LANE_CHANGE_COOLDOWN_S
            self.lane_changes += len(movers)
        return movers

    def _old_follower_safe(self, movers: np.ndarray) -> np.ndarray:
        """(M,) True where the vehicle behind a mover in the lane it leaves has room for the rear it still
        shows there while it moves over (at least its standstill gap plus one second of closing)."""
        s = self.s
        behind = self._around(self.lane[movers], s[movers])[1]  # its own key sorts first: the one behind
        has = behind >= 0
        behind = np.maximum(behind, 0)
        gap = s[movers] - s[behind] - 0.5 * (self.length[movers] + self.length[behind])
        closing = np.maximum(self.v[behind] - self.v[movers], 0.0)
        return ~has | (gap > self.p.min_gap_m + closing * 1.0 + 2.0)

    def admit(self, lights: np.ndarray, clearing: np.ndarray, dt: float) -> None:
        """Grants junction entry to lane heads that may go (see the module docstring).

        Args:
            lights: (L,) signal state per lane (connectors: their movement's).
            clearing: (L,) True in the all-red clearance.
            dt: seconds since the last call (waiting time).
        """
        town, p = self.town, self.p
        lane, s, v = self.lane, self.s, self.v
        on_road = ~town.is_connector[lane]
        to_end = town.length[lane] - s
        signal = lights[self.next_lane]  # the movement's own signal
        ego = np.arange(len(lane)) == 0
        # A grant taken on green / yellow is given back when the movement turns red while the
        # vehicle is still before its line and can stop comfortably (it would run the red otherwise);
        # NPCs keep it through the all-red clearance, which exists to let them clear the junction.
        # The ego gives its grant back at yellow too (unless pulling away), as a driver stops for a
        # yellow it can stop for.
        late = self.admitted & on_road & (signal == RED) & (~clearing[self.next_lane] | ego)
        pulling_away = (v >= STANDING_MS) & (v <= YELLOW_REVOKE_MS)
        late |= self.admitted & on_road & ego & (signal == YELLOW) & ~pulling_away
        self.admitted &= ~(late & (to_end > v**2 / (2.0 * p.b_comf) + 0.5))
        heads = on_road & (self.leader_in_lane() < 0) & ~self.admitted
        heads[0] &= self.ego_on_route & self.ego_may_enter
        near = heads & (to_end < v**2 / (2.0 * p.b_comf) + 10.0)
        self.wait = np.where(near & (v < STANDING_MS), self.wait + dt, np.where(near, self.wait, 0.0))
        waited = self.wait >= 1.0
        # A left turner that has waited at the line may clear the junction in the all-red -- an NPC
        # habit the ego does not share: for it that is a red-light entry. Others at a red neither go
        # nor hold anyone up.
        near &= (signal != RED) | (clearing[self.next_lane] & waited & ~ego)
        ids = np.flatnonzero(near)
        if len(ids) == 0:
            return
        occupied = np.bincount(lane, minlength=town.n_lanes) > 0
        occupied[self.next_lane[self.admitted & on_road]] = True
        wanted = self.next_lane[ids]
        green = ids[signal[ids] == GREEN]  # the heads that may go now, whom others yield to
        claimants = ids[self.wait[ids] >= p.claim_s] if p.claim_s is not None else ids[:0]
        for k in ids[np.argsort(-town.priority[wanted], kind="stable")]:
            conn = self.next_lane[k]
            if self._claimed(k, conn, claimants):
                continue
            if signal[k] == YELLOW and to_end[k] > v[k] ** 2 / (2.0 * p.b_comf) and (ego[k] or not waited[k]):
                continue  # stop for the yellow -- unless it cannot, or (an NPC) it has waited at the line
            if (town.conflicts[conn] & occupied).any():
                continue
            exit_lane = self._succ[conn, 0]
            first = self._first_id[exit_lane]
            room = self.length[first] + self.length[k] + 2.0
            if first == 0 and not self.ego_on_route:
                room += HEAD_ON_M  # the ego faces it there: it would stop short of it inside the box
            if first >= 0 and v[first] < 2.0 and s[first] < room:
                continue  # the exit is jammed: do not block the box
            if self.wait[k] < p.deadlock_s and self._must_yield(k, conn, green):
                continue
            self.admitted[k] = True
            occupied[conn] = True

    def _claimed(self, k: int, conn: int, claimants: np.ndarray) -> bool:
        """True if another head has claimed a movement that conflicts with ``conn`` (and, when ``k`` is a
        claimant too, the other's movement has the higher priority)."""
        town = self.town
        others = claimants[claimants != k]
        theirs = self.next_lane[others]
        blocking = town.conflicts[conn, theirs] & (town.junction[theirs] == town.junction[conn])
        if k in claimants:
            blocking &= town.priority[theirs] > town.priority[conn]
        return bool(blocking.any())

    def _must_yield(self, k: int, conn: int, heads: np.ndarray) -> bool:
        """True if another head that may go at this junction has a conflicting, higher-priority movement."""
        town = self.town
        others = heads[heads != k]
        theirs = self.next_lane[others]
        same = town.junction[theirs] == town.junction[conn]
        return bool(
            (same & town.conflicts[conn, theirs] & (town.priority[theirs] > town.priority[conn])).any()
        )

    def leader_in_lane(self) -> np.ndarray:
        """(N+1,) row of the vehicle ahead in the same lane, -1 for the lane's head."""
        order = np.lexsort((self.s, self.lane))
        ls = self.lane[order]
        same = ls[1:] == ls[:-1]
        out = np.full(len(ls), -1)
        out[order[:-1][same]] = order[1:][same]
        return out

    def step(
        self, dt: float, lights: tuple[np.ndarray, np.ndarray], stop_gap: np.ndarray, drive_ego: bool = False
    ) -> None:
        """Advances the NPCs by ``dt`` seconds.

        Args:
            dt: seconds.
            lights: (signal state, all-red clearance) per lane, from ``Signals.states``.
            stop_gap: (N+1,) metres to a pedestrian ahead, FAR_M if none.
            drive_ego: also drive row 0 like an NPC (traffic-only runs); otherwise the world moves it.
        """
        self.change_lanes(dt)
        self.update_leaders(stop_gap)
        self.admit(*lights, dt)
        self.update_leaders(stop_gap)
        npc = slice(0 if drive_ego else 1, None)
        moving = self.v > 0.5
        start = moving & (self.stop_timer <= 0) & (self.rng.random(len(self.v)) < self.stop_rate * dt)
        start[0] &= drive_ego
        self.stop_timer = np.where(start, self.stop_s, self.stop_timer)
        # The stop timer only runs down once the NPC has come to a halt.
        self.stop_timer = np.where(self.v < 0.1, np.maximum(self.stop_timer - dt, 0.0), self.stop_timer)
        acc = self.idm()
        v_new = np.maximum(self.v + acc * dt, 0.0)
        self.s[npc] += (0.5 * (self.v + v_new) * dt)[npc]
        self.v[npc] = v_new[npc]
        self.stopped_for = np.where(np.abs(self.v) < 0.1, self.stopped_for + dt, 0.0)
        self._advance_lanes(drive_ego)

    def _advance_lanes(self, drive_ego: bool) -> None:
        """Moves NPCs past a lane end into their chosen next lane and draws the turn after it."""
        town = self.town
        over = np.flatnonzero(self.s > town.length[self.lane])
        over = over[over >= (0 if drive_ego else 1)]
        while len(over):
            self.s[over] -= town.length[self.lane[over]]
            self.lane[over] = self.next_lane[over]
            self.admitted[over] = False
            self.wait[over] = 0.0
            self.next_lane[over] = self._choose_next(self.lane[over])
            over = over[self.s[over] > town.length[self.lane[over]]]

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(N+1, 2) centre positions (metres) and (N+1,) headings of all rows, from the lane polylines
        and the lateral offset of a lane change in progress."""
        pos, head = self.town.polyline.pose(self.lane, self.s)
        if not self.lat.any():
            return pos, head
        right = np.stack([-np.sin(head), np.cos(head)], axis=1)
        # y down: moving right of the heading turns it clockwise (a positive heading change)
        return pos + right * self.lat[:, None], head + np.arctan2(self.lat_rate, np.maximum(self.v, 1.0))


def _successor_table(town: Town) -> tuple[np.ndarray, np.ndarray]:
    """(L, 3) successor ids padded with the first one, and (L,) successor counts."""
    width = max(len(s) for s in town.successors)
    table = np.zeros((town.n_lanes, width), np.int64)
    count = np.zeros(town.n_lanes, np.int64)
    for lane, succ in enumerate(town.successors):
        if not succ:
            raise ValueError(f"lane {lane} has no successor: the town has a dead end")
        table[lane] = succ + [succ[0]] * (width - len(succ))
        count[lane] = len(succ)
    return table, count
