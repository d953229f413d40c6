"""Oversampling of rare training events, against behaviour cloning's imbalance.

Driving data is mostly cruising: pulling away from standstill, turning and halting are a few percent
of the frames, yet they are where a cloned policy fails (the car never starts, or misses the turn;
Codevilla et al., 2019). ``data.sampling`` gives each event a weight; a training window is drawn with
probability proportional to the largest weight among the events its current frame shows (1 when it
shows none), so ``{start: 4}`` makes a start-up frame four times as likely as a cruising one.

Events are read from the current frame's labels, never from anything the camera cannot justify:

======== ==================================================================================
start    the expert pulls away: speed < 0.5 m/s and throttle > 0.2
turn     the ``turn_left`` or ``turn_right`` primitive
halt     the ``halt`` primitive
brake    the expert brakes: brake > 0.1
======== ==================================================================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from mtlfd.names import BRAKE, PRIMITIVES, THROTTLE


def _primitive(*names: str) -> Callable[[Mapping[str, np.ndarray]], np.ndarray]:
    cols = [PRIMITIVES.index(n) for n in names]
    return lambda labels: (np.asarray(labels["primitives"])[:, cols] > 0.5).any(axis=1)


#: Event name -> per-frame boolean from the label arrays.
EVENTS: dict[str, Callable[[Mapping[str, np.ndarray]], np.ndarray]] = {
    "start": lambda labels: (
        (np.asarray(labels["speed"]) < 0.5) & (np.asarray(labels["controls"])[:, THROTTLE] > 0.2)
    ),
    "turn": _primitive("turn_left", "turn_right"),
    "halt": _primitive("halt"),
    "brake": lambda labels: np.asarray(labels["controls"])[:, BRAKE] > 0.1,
}


def check_sampling(sampling: Mapping[str, float] | None) -> None:
    """Checks a ``data.sampling`` mapping.

    Raises:
        ValueError: an unknown event (listing the valid ones) or a weight that is not > 0.
    """
    for event, weight in (sampling or {}).items():
        if event not in EVENTS:
            raise ValueError(f"data.sampling: unknown event '{event}'; valid: {', '.join(EVENTS)}")
        if not float(weight) > 0:
            raise ValueError(f"data.sampling.{event}={weight} must be > 0")


def window_weights(
    labels: Mapping[str, np.ndarray], ends: np.ndarray, sampling: Mapping[str, float] | None
) -> np.ndarray:
    """Sampling weight of each window (by its current frame ``ends[i]``), for a WeightedRandomSampler.

    Args:
        labels: per-frame label arrays (``speed``, ``controls``, ``primitives``, ...).
        ends: current-frame index of every window.
        sampling: ``{event: weight}``; ``None`` or empty gives uniform weights.

    Returns:
        (len(ends),) float64 weights, each >= 1 (1 = no event).

    Raises:
        ValueError: see :func:`check_sampling`.
    """
    check_sampling(sampling)
    weights = np.ones(len(ends), np.float64)
    if not sampling or len(ends) == 0:
        return weights
    current = {key: np.asarray(value)[ends] for key, value in labels.items()}
    for event, weight in sampling.items():
        weights = np.where(EVENTS[event](current), np.maximum(weights, float(weight)), weights)
    return weights


def event_rates(labels: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Fraction of frames showing each event (what oversampling corrects; reported by DAgger)."""
    return {event: float(np.mean(rule(labels))) for event, rule in EVENTS.items()}
