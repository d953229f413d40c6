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

One weight is continuous rather than an event: ``disagreement: w`` (:data:`DISAGREEMENT`) gives a
window ``1 + w * d``, ``d`` in [0, 1] being how far the policy's controls at its current frame were
from the expert's (``dagger.disagreement_on``). No dataset holds ``d``: DAgger adds it to the
training labels of its aggregate (``dagger.disagreement_weight``, :mod:`mtlfd.dagger.weights`), 0
on the demonstrations. With events set too, a window takes the larger of the two weights.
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

#: The continuous weight's key in ``data.sampling`` and in the labels: per-frame policy-expert
#: control disagreement in [0, 1] (:func:`mtlfd.dagger.weights.disagreement`), which only DAgger's
#: aggregate carries.
DISAGREEMENT: str = "disagreement"


def check_sampling(sampling: Mapping[str, float] | None) -> None:
    """Checks a ``data.sampling`` mapping.

    Raises:
        ValueError: an unknown event (listing the valid ones) or a weight that is not > 0.
    """
    for event, weight in (sampling or {}).items():
        if event not in EVENTS and event != DISAGREEMENT:
            raise ValueError(
                f"data.sampling: unknown event '{event}'; valid: {', '.join(EVENTS)}, {DISAGREEMENT}"
            )
        if not float(weight) > 0:
            raise ValueError(f"data.sampling.{event}={weight} must be > 0")


def window_weights(
    labels: Mapping[str, np.ndarray], ends: np.ndarray, sampling: Mapping[str, float] | None
) -> np.ndarray:
    """Sampling weight of each window (by its current frame ``ends[i]``), for a WeightedRandomSampler.

    Args:
        labels: per-frame label arrays (``speed``, ``controls``, ``primitives``, ...; with
            :data:`DISAGREEMENT` in ``sampling``, that array too).
        ends: current-frame index of every window.
        sampling: ``{event: weight}``; ``None`` or empty gives uniform weights.

    Returns:
        (len(ends),) float64 weights, each >= 1 (1 = no event, no disagreement).

    Raises:
        ValueError: see :func:`check_sampling`; or :data:`DISAGREEMENT` asked of labels without it.
    """
    check_sampling(sampling)
    weights = np.ones(len(ends), np.float64)
    if not sampling or len(ends) == 0:
        return weights
    if DISAGREEMENT in sampling and DISAGREEMENT not in labels:
        raise ValueError(
            f"data.sampling.{DISAGREEMENT} needs the policy's controls of every frame, which only DAgger's "
            "aggregate carries; set dagger.disagreement_weight instead"
        )
    current = {key: np.asarray(value)[ends] for key, value in labels.items()}
    for event, weight in sampling.items():
        if event == DISAGREEMENT:
            weights = np.maximum(weights, 1.0 + float(weight) * np.abs(current[DISAGREEMENT]))
        else:
            weights = np.where(EVENTS[event](current), np.maximum(weights, float(weight)), weights)
    return weights


def event_rates(labels: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Fraction of frames showing each event (what oversampling corrects; reported by DAgger)."""
    return {event: float(np.mean(rule(labels))) for event, rule in EVENTS.items()}
