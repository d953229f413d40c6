"""Episode-level annotators; the built-in one derives the 8 action primitives from controls and lane state.

An annotator is an :data:`mtlfd.registries.ANNOTATORS` entry built from ``{"type": name, **kwargs}``.
It has a ``key`` (the dataset array it writes) and ``inputs`` (the arrays it reads), and is called
once per finished episode with that episode's arrays (time first) and the recording rate in
frames/s; it returns a ``(T, ...)`` array. Working on the
whole episode lets a rule look a little into the future (a centred window), which a per-step
annotator inside the simulator cannot. A user label is one more registered class; see
``docs/labels.md``.

Primitive rules (all thresholds are constructor arguments; ``docs/labels.md`` has a worked example).
Every rule reads the **clean** expert action and the route / manoeuvre context, never the noisy
executed motion, so a noise swerve is not a turn and an overtake pull-out is not a turn either:

* every pedal / steer signal is averaged over a centred window of ``window_s`` seconds (clipped at
  episode ends);
* ``net = throttle - brake`` of the clean expert controls (the kinematic model has no drag, so
  cruising needs zero throttle and ``net`` is the commanded acceleration sign);
* **halt**: speed < ``halt_speed`` m/s and not speeding up;
* **speed_up**: ``net`` > ``pedal``;
* **slow_down**: ``net`` < -``pedal`` while still moving (speed >= ``halt_speed``);
* **turn_left / turn_right**: the route takes a left / right junction connector within the window
  (``in_junction`` with ``command`` left / right) and the mean clean steer is < -``turn_steer`` /
  > ``turn_steer`` (+ = right);
* **cut_out**: the expert's manoeuvre (``manoeuvre``, see ``mtlfd.sim.expert``) is leaving its lane
  for the opposite one and the ego is not yet settled there (opposite-lane fraction <
  ``settled``); **cut_in**: the manoeuvre is returning to its own lane;
* **do_nothing**: none of the seven others (cruising), so every frame has at least one label.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mtlfd.names import AFFORDANCES, COMMANDS, MANOEUVRES, PRIMITIVES
from mtlfd.registries import ANNOTATORS

_OPPOSITE = AFFORDANCES.index("opposite_lane_fraction")
_OUT, _BACK = MANOEUVRES.index("out"), MANOEUVRES.index("back")


def centred_mean(values: np.ndarray, half: int) -> np.ndarray:
    """Mean of ``values`` over ``[t - half, t + half]`` for every t, the window clipped at both ends."""
    values = np.asarray(values, dtype=np.float64)
    csum = np.concatenate([[0.0], np.cumsum(values)])
    idx = np.arange(len(values))
    lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, len(values))
    return (csum[hi] - csum[lo]) / (hi - lo)


def centred_max(values: np.ndarray, half: int) -> np.ndarray:
    """Maximum of ``values`` over ``[t - half, t + half]`` for every t, the window clipped at both ends."""
    values = np.asarray(values, dtype=np.float64)
    padded = np.pad(values, half, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(axis=1)


@ANNOTATORS.register("primitives")
class PrimitiveAnnotator:
    """Labels every frame with the 8 action primitives (multi-label) by the rules of the module docstring.

    Args:
        window_s: width of the centred window, seconds (0.8 s ~ 5 frames at 6 fps).
        halt_speed: below this speed (m/s) the car counts as halted.
        pedal: |throttle - brake| above this counts as speeding up / slowing down.
        turn_steer: |mean clean steer| above this counts as a turn where the route turns (a 13 m
            left turn needs ~0.6, a 10 m right turn ~0.8).
        settled: opposite-lane fraction from which a cut out is over (the ego is in the other lane).
    """

    key = "primitives"
    inputs = ("controls", "speed", "command", "in_junction", "manoeuvre", "affordances")

    def __init__(
        self,
        window_s: float = 0.8,
        halt_speed: float = 0.5,
        pedal: float = 0.1,
        turn_steer: float = 0.15,
        settled: float = 0.9,
    ) -> None:
        settings = dict(window_s=window_s, halt_speed=halt_speed, pedal=pedal, turn_steer=turn_steer)
        for name, value in {**settings, "settled": settled}.items():
            if value < 0:
                raise ValueError(f"primitive annotator {name} must be >= 0, got {value}")
            setattr(self, name, float(value))

    def __call__(self, arrays: Mapping[str, np.ndarray], fps: float) -> np.ndarray:
        """Returns (T, 8) bool primitives for one episode recorded at ``fps`` frames per second."""
        if fps <= 0:
            raise ValueError(f"recording rate must be > 0 frames/s, got {fps}")
        half = max(1, round(self.window_s * fps / 2))
        controls = np.asarray(arrays["controls"], dtype=np.float64)
        net = centred_mean(controls[:, 1] - controls[:, 2], half)
        steer = centred_mean(controls[:, 0], half)
        speed = centred_mean(arrays["speed"], half)
        junction = np.asarray(arrays["in_junction"], dtype=bool)
        command = np.asarray(arrays["command"])
        manoeuvre = np.asarray(arrays["manoeuvre"])
        opposite = np.asarray(arrays["affordances"], dtype=np.float64)[:, _OPPOSITE]

        out = np.zeros((len(net), len(PRIMITIVES)), dtype=bool)
        col = {name: i for i, name in enumerate(PRIMITIVES)}
        out[:, col["speed_up"]] = net > self.pedal
        out[:, col["halt"]] = (speed < self.halt_speed) & ~out[:, col["speed_up"]]
        out[:, col["slow_down"]] = (net < -self.pedal) & (speed >= self.halt_speed)
        for name, sign in (("left", -1.0), ("right", 1.0)):
            turning = centred_max(junction & (command == COMMANDS.index(name)), half) > 0
            out[:, col[f"turn_{name}"]] = turning & (sign * steer > self.turn_steer)
        out[:, col["cut_out"]] = (manoeuvre == _OUT) & (opposite < self.settled)
        out[:, col["cut_in"]] = manoeuvre == _BACK
        out[:, col["do_nothing"]] = ~out.any(axis=1)
        return out


def build_annotators(cfg: Mapping[str, Mapping] | None) -> dict[str, object]:
    """Builds the annotators named in ``cfg`` (``{name: kwargs}``; ``None`` = just ``primitives``).

    Raises:
        RegistryError: for an unknown annotator name, listing the valid ones.
        ValueError: annotators without ``primitives`` (the schema's array every dataset holds), or an
            option an annotator does not take.
    """
    cfg = {"primitives": {}} if cfg is None else cfg
    for name, kwargs in cfg.items():  # unknown names and options first: a typo of "primitives" too
        ANNOTATORS.check({"type": name, **dict(kwargs or {})})
    if "primitives" not in cfg:
        raise ValueError(
            f"annotators {sorted(cfg)} lack 'primitives', which every dataset holds (the 8 action "
            "primitives the network learns); add it beside yours, e.g. {primitives: {}, ...}"
        )
    return {name: ANNOTATORS.build({"type": name, **dict(kwargs or {})}) for name, kwargs in cfg.items()}
