"""The one spelling of every label, command and control (dataset keys, heads, metrics, docs, plots).

Orders are part of the dataset schema: index ``i`` of an affordance vector is ``AFFORDANCES[i]``.
"""

from __future__ import annotations

#: The 13 visual affordances of the paper's Table 1, in order. Metres and m/s; see docs/labels.md.
PAPER_AFFORDANCES: tuple[str, ...] = (
    "lead_distance",
    "lead_speed",
    "oncoming_distance",
    "oncoming_speed",
    "opposite_lane_fraction",
    "sidewalk_fraction",
    "intersection_distance",
    "left_turn_distance",
    "right_turn_distance",
    "ped_approaching_lon",
    "ped_approaching_lat",
    "ped_departing_lon",
    "ped_departing_lat",
)

#: Beyond the paper: the labels that stopping and going need (docs/labels.md, "Stop-and-go labels").
#: The state of the signal for the movement the route takes at the next signalled junction (one-hot:
#: ``light_arrow`` = green by a turn arrow while the ball is not), the distance to its stop line,
#: closing speed and inverse time-to-collision to the lead, CAL's hazard-stop flag, the distance to
#: the nearest vehicle in (or entering) the next junction on another approach, and whether the lead is
#: a car to pass rather than to wait behind (it stands or crawls mid-block, nothing holding it).
STOP_GO_AFFORDANCES: tuple[str, ...] = (
    "light_red",
    "light_yellow",
    "light_green",
    "light_arrow",
    "stop_line_distance",
    "lead_closing_speed",
    "lead_inverse_ttc",
    "hazard_stop",
    "junction_conflict_distance",
    "lead_passable",
)

#: Every affordance a dataset stores, in order: the paper's 13, then the stop-and-go labels.
AFFORDANCES: tuple[str, ...] = PAPER_AFFORDANCES + STOP_GO_AFFORDANCES

#: Label sets a model trains on (``model.labels``): the rest are predicted but neither supervised nor
#: read by the control path. ``paper`` is the paper's Table 1.
LABEL_SETS: dict[str, tuple[str, ...]] = {"paper": PAPER_AFFORDANCES, "stop_go": AFFORDANCES}

#: Affordances that are 0/1 flags (light states, hazard stop, a lead to pass).
FLAG_AFFORDANCES: tuple[str, ...] = (
    "light_red",
    "light_yellow",
    "light_green",
    "light_arrow",
    "hazard_stop",
    "lead_passable",
)
#: Cap of ``lead_inverse_ttc`` (1/s): a time-to-collision under 0.5 s is "now".
INVERSE_TTC_CAP: float = 2.0

#: The 8 action primitives (multi-label), in order.
PRIMITIVES: tuple[str, ...] = (
    "do_nothing",
    "speed_up",
    "slow_down",
    "halt",
    "turn_left",
    "turn_right",
    "cut_out",
    "cut_in",
)

#: High-level route commands; the integer code is the index.
COMMANDS: tuple[str, ...] = ("follow", "left", "right", "straight")

#: Codes of the ``manoeuvre`` label: the expert's lane manoeuvre when it chose the frame's controls
#: (keep its lane; out = leaving it for the opposite lane or passing there; back = returning).
MANOEUVRES: tuple[str, ...] = ("keep", "out", "back")

#: Codes of the ``stop_reason`` label: why the ego stands still (< 0.5 m/s). All but ``unseen`` are
#: causes the front camera shows (``mtlfd.sim.affordances.stop_reason`` has the rules).
STOP_REASONS: tuple[str, ...] = ("moving", "vehicle", "pedestrian", "red_light", "junction", "unseen")

#: Continuous controls: steer in [-1, 1] (positive = right), throttle and brake in [0, 1].
CONTROLS: tuple[str, ...] = ("steer", "throttle", "brake")
#: Columns of the steer, the throttle and the brake in a control vector.
STEER, THROTTLE, BRAKE = (CONTROLS.index(c) for c in ("steer", "throttle", "brake"))

#: Caps used to fill "nothing there" entries and to scale regressions (metres / m/s).
DISTANCE_CAP_M: float = 50.0
SPEED_CAP_MS: float = 20.0


def affordance_scales() -> tuple[float, ...]:
    """Per-affordance divisor that maps raw units to roughly [-1, 1] for regression losses.

    Distances (``*_distance``, ``ped_*``) are divided by :data:`DISTANCE_CAP_M`, speeds by
    :data:`SPEED_CAP_MS`; fractions, flags and the inverse time-to-collision (1/s, capped at
    :data:`INVERSE_TTC_CAP`) are already about unit size.
    """
    scales = []
    for name in AFFORDANCES:
        if name.endswith("_speed"):
            scales.append(SPEED_CAP_MS)
        elif name.endswith("_fraction") or name in FLAG_AFFORDANCES or name == "lead_inverse_ttc":
            scales.append(1.0)
        else:
            scales.append(DISTANCE_CAP_M)
    return tuple(scales)
