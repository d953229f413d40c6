"""Episode-level annotators; the built-in one derives the 8 action primitives from controls and lane state.

An annotator is an :data:`mtlfd.registries.ANNOTATORS` entry built from ``{"type": name, **kwargs}``.
It has a ``key`` (the dataset array it writes) and ``inputs`` (the arrays it reads), and is called
once per finished episode with that episode's arrays (time first) and the recording rate in
frames/s; it returns a ``(T, ...)`` array. Working on the
whole episode lets a rule look a little into the future (a centred window), which a per-step
annotator inside the simulator cannot. A user label is one more registered class; see
``docs/labels.md``.

Primitive rules (all thresholds are constructor arguments; ``docs/labels.md`` has a worked example):

* every signal is averaged over a centred window of ``window_s`` seconds (clipped at episode ends);
* ``net = throttle - brake`` of the clean expert controls (the kinematic model has no drag, so
  cruising needs zero throttle and ``net`` is the commanded acceleration sign);
* **halt**: speed < ``halt_speed`` m/s and not speeding up;
* **speed_up**: ``net`` > ``pedal``;
* **slow_down**: ``net`` < -``pedal`` while still moving (speed >= ``halt_speed``);
* **turn_left / turn_right**: mean yaw rate < -``turn_yaw_rate`` / > ``turn_yaw_rate`` rad/s (+ = right);
* **cut_out**: the fraction of the ego in the opposite lane rises by more than ``lane_change``
  across the window, or the ego drifts left (mean lateral speed from the lane offset, + right) faster
  than ``drift`` m/s while at least ``min_overlap`` of it is in the opposite lane; **cut_in** is the
  mirror (fraction falls / drifts right). Offset jumps > 1 m between frames are a change of reference
  lane and are ignored. No cut within ``junction_margin_s`` of a junction: leaving a turn the car
  swings briefly over the centre line, which is a wide turn, not a lane change;
* **do_nothing**: none of the seven others (cruising), so every frame has at least one label.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.registries import ANNOTATORS

_OPPOSITE = AFFORDANCES.index("opposite_lane_fraction")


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


def centred_change(values: np.ndarray, half: int) -> np.ndarray:
    """``values[t + half] - values[t - half]`` for every t, indices clipped at the episode ends."""
    values = np.asarray(values, dtype=np.float64)
    idx = np.arange(len(values))
    return values[np.minimum(idx + half, len(values) - 1)] - values[np.maximum(idx - half, 0)]


def lateral_speed(lane_offset: np.ndarray, fps: float, jump_m: float = 1.0) -> np.ndarray:
    """Per-frame lateral speed in m/s (+ right) from the lane offset.

    A step larger than ``jump_m`` between two frames is the offset's reference lane changing (the
    offset is measured from the current lane's centre), not motion, so it counts as zero.
    """
    step = np.diff(np.asarray(lane_offset, dtype=np.float64), prepend=float(lane_offset[0]))
    step[np.abs(step) > jump_m] = 0.0
    return step * fps


@ANNOTATORS.register("primitives")
class PrimitiveAnnotator:
    """Labels every frame with the 8 action primitives (multi-label) by the rules of the module docstring.

    Args:
        window_s: width of the centred window, seconds (0.8 s ~ 5 frames at 6 fps).
        halt_speed: below this speed (m/s) the car counts as halted.
        pedal: |throttle - brake| above this counts as speeding up / slowing down.
        turn_yaw_rate: |yaw rate| above this (rad/s) counts as a turn; a lane change stays below it.
        lane_change: change of the opposite-lane fraction across the window that counts as a cut.
        drift: lateral speed (m/s) towards / away from the opposite lane that counts as a cut
            while the ego overlaps it by at least ``min_overlap``.
        min_overlap: opposite-lane fraction (within the window) that makes a drift a cut.
        junction_margin_s: seconds around a junction frame in which no cut is labelled.
    """

    key = "primitives"
    inputs = ("controls", "speed", "yaw_rate", "lane_offset", "affordances", "in_junction")

    def __init__(
        self,
        window_s: float = 0.8,
        halt_speed: float = 0.5,
        pedal: float = 0.1,
        turn_yaw_rate: float = 0.15,
        lane_change: float = 0.1,
        drift: float = 0.4,
        min_overlap: float = 0.1,
        junction_margin_s: float = 1.0,
    ) -> None:
        settings = dict(window_s=window_s, halt_speed=halt_speed, pedal=pedal, turn_yaw_rate=turn_yaw_rate)
        settings.update(lane_change=lane_change, drift=drift, min_overlap=min_overlap)
        settings.update(junction_margin_s=junction_margin_s)
        for name, value in settings.items():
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
        speed = centred_mean(arrays["speed"], half)
        yaw = centred_mean(arrays["yaw_rate"], half)
        opposite = np.asarray(arrays["affordances"], dtype=np.float64)[:, _OPPOSITE]
        entering = centred_change(opposite, half)
        lateral = centred_mean(lateral_speed(arrays["lane_offset"], fps), half)
        overlapping = centred_max(opposite, half) >= self.min_overlap
        margin = half + round(self.junction_margin_s * fps)
        away = centred_max(np.asarray(arrays["in_junction"], dtype=np.float64), margin) == 0.0

        out = np.zeros((len(net), len(PRIMITIVES)), dtype=bool)
        col = {name: i for i, name in enumerate(PRIMITIVES)}
        out[:, col["speed_up"]] = net > self.pedal
        out[:, col["halt"]] = (speed < self.halt_speed) & ~out[:, col["speed_up"]]
        out[:, col["slow_down"]] = (net < -self.pedal) & (speed >= self.halt_speed)
        out[:, col["turn_left"]] = yaw < -self.turn_yaw_rate
        out[:, col["turn_right"]] = yaw > self.turn_yaw_rate
        out[:, col["cut_out"]] = away & (
            (entering > self.lane_change) | (overlapping & (lateral < -self.drift))
        )
        out[:, col["cut_in"]] = away & (
            (entering < -self.lane_change) | (overlapping & (lateral > self.drift))
        )
        out[:, col["do_nothing"]] = ~out.any(axis=1)
        return out


def build_annotators(cfg: Mapping[str, Mapping] | None) -> dict[str, object]:
    """Builds the annotators named in ``cfg`` (``{name: kwargs}``; ``None`` = just ``primitives``).

    Raises:
        RegistryError: for an unknown annotator name, listing the valid ones.
    """
    cfg = {"primitives": {}} if cfg is None else cfg
    return {name: ANNOTATORS.build({"type": name, **dict(kwargs or {})}) for name, kwargs in cfg.items()}
