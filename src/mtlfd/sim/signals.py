"""Traffic-signal controllers: one cycle clock per junction, fixed-time or vehicle-actuated.

A signalled junction runs two phases (east-west, then north-south); each is ``left_s`` of protected
turns, ``green_s`` for all movements, ``yellow_s`` and ``all_red_s`` (``Town.states_at`` turns a
clock into lamp states). Fixed-time control just lets the clock run. Actuated control (the default)
reads the approaches the way induction loops do -- a *call* is a vehicle not yet admitted within
``demand_m`` of a stop line -- and bends the clock:

* the protected-turn interval is skipped when no turning vehicle calls for it;
* green *rests* (the clock stops) while the crossing phase has no call, so a lone car is not stopped
  by an empty cross street;
* green *gaps out* (jumps to yellow) after ``min_green_s`` once its own approaches are empty and
  the crossing phase calls; ``green_s`` stays the maximum green, so the crossing phase is never
  starved.

With fixed-time signals the NPCs queue at red lights in front of empty crossing streets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtlfd.sim.town import STRAIGHT, Town


@dataclass(frozen=True)
class LightParams:
    """Signal timing (s) and control mode.

    Attributes:
        left_s: protected turns opening each phase; green_s: (maximum) green for all movements.
        yellow_s, all_red_s: change and clearance intervals.
        actuated: vehicle-actuated control (see the module docstring); False = fixed-time.
        min_green_s: green a phase keeps before it may gap out (actuated only).
        demand_m: metres before a stop line within which a waiting or approaching vehicle calls.
    """

    left_s: float = 3.0
    green_s: float = 15.0
    yellow_s: float = 3.0
    all_red_s: float = 2.0
    actuated: bool = True
    min_green_s: float = 3.0
    demand_m: float = 30.0

    @property
    def period(self) -> float:
        """Seconds of one phase (a full cycle is two)."""
        return self.left_s + self.green_s + self.yellow_s + self.all_red_s

    def validate(self) -> None:
        """Raises ValueError on impossible timings."""
        if min(self.left_s, self.yellow_s, self.all_red_s, self.min_green_s, self.demand_m) < 0:
            raise ValueError("lights: left_s, yellow_s, all_red_s, min_green_s and demand_m must be >= 0")
        if not self.green_s > 0 or self.min_green_s > self.green_s:
            raise ValueError(
                f"lights: need 0 < min_green_s <= green_s, got {self.min_green_s} and {self.green_s}"
            )


class Signals:
    """The cycle clocks of a town's junctions (seconds into their two-phase cycle).

    Args:
        town: the town (its junctions' ``phase_offset`` start the clocks).
        params: timing and mode.
    """

    def __init__(self, town: Town, params: LightParams) -> None:
        self.town, self.p = town, params
        self.clock = np.array([j.phase_offset for j in town.junctions], float) % (2 * params.period)
        signalled = np.array([j.signalled for j in town.junctions])
        self._roads = np.flatnonzero(~town.is_connector & signalled[town.junction])
        self._parity = town.arm % 2  # a road lane's arm at the junction it feeds

    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """(L,) lamp state per lane and (L,) all-red clearance flags, as ``Town.light_states``."""
        p = self.p
        lane_clock = self.clock[self.town.junction]
        return self.town.states_at(lane_clock, p.green_s, p.yellow_s, p.all_red_s, p.left_s)

    def advance(
        self, dt: float, lane: np.ndarray, s: np.ndarray, admitted: np.ndarray, next_lane: np.ndarray
    ) -> None:
        """Runs the clocks ``dt`` seconds on, bent by the vehicles' calls when actuated.

        Args:
            dt: seconds.
            lane, s, admitted, next_lane: (N,) every vehicle's lane, metres along it, junction
                admission and next lane (the traffic rows, ego included).
        """
        p = self.p
        step = np.full(len(self.clock), dt)
        if p.actuated:
            calls, turn_calls = self._calls(lane, s, admitted, next_lane)
            phase, within = np.divmod(self.clock, p.period)
            phase = phase.astype(np.int64)
            rows = np.arange(len(self.clock))
            own, other = calls[rows, phase], calls[rows, 1 - phase]
            skip_turns = (within < p.left_s) & ~turn_calls[rows, phase]
            in_green = (within >= p.left_s) & (within < p.left_s + p.green_s)
            gap_out = in_green & (within >= p.left_s + p.min_green_s) & other & ~own
            rest = in_green & ~other
            target = np.where(skip_turns, p.left_s, np.where(gap_out, p.left_s + p.green_s, within))
            step = np.where(rest, 0.0, target - within + step * ~(skip_turns | gap_out))
        self.clock = (self.clock + step) % (2 * p.period)

    def _calls(self, lane, s, admitted, next_lane) -> tuple[np.ndarray, np.ndarray]:
        """(J, 2) any call per junction and phase, and (J, 2) calls by turning vehicles."""
        town = self.town
        on = np.isin(lane, self._roads) & ~admitted
        on &= town.length[lane] - s < self.p.demand_m
        j, q = town.junction[lane[on]], self._parity[lane[on]]
        calls = np.zeros((len(self.clock), 2), bool)
        turns = np.zeros_like(calls)
        calls[j, q] = True
        turning = town.turn[next_lane[on]] != STRAIGHT
        turns[j[turning], q[turning]] = True
        return calls, turns
