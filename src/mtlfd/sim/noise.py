"""DART-style temporal noise on the executed controls (paper 4.2); the clean expert action stays the label.

Each episode draws its own onset rate from U[onset_rate]. While no event runs, one starts with
probability ``rate * dt`` per step; it lasts U[duration_s] seconds, hits one channel -- steer, or the
longitudinal pair (positive = extra throttle, negative = extra brake, added to the expert's pedals)
-- with a random sign and a peak drawn from U[steer_magnitude] or
U[pedal_magnitude], shaped as a half sine so it rises and recovers smoothly, like a driver's
distraction. The expert keeps acting on what it sees, so the data shows recoveries from the drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoiseParams:
    """Noise settings.

    Attributes:
        enabled: False gives executed == clean.
        onset_rate: (lo, hi) events per second; each episode draws its rate uniformly.
        duration_s: (lo, hi) seconds per event, drawn uniformly.
        steer_magnitude: (lo, hi) peak |steer| offset.
        pedal_magnitude: (lo, hi) peak throttle / brake offset.
        steer_share: probability that an event hits steer rather than the pedals.
    """

    enabled: bool = True
    onset_rate: tuple[float, float] = (0.05, 0.15)
    duration_s: tuple[float, float] = (0.5, 2.0)
    steer_magnitude: tuple[float, float] = (0.1, 0.35)
    pedal_magnitude: tuple[float, float] = (0.2, 0.5)
    steer_share: float = 0.5

    def __post_init__(self) -> None:
        for name in ("onset_rate", "duration_s", "steer_magnitude", "pedal_magnitude"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"noise.{name} must be a range 0 <= lo <= hi, got {(lo, hi)}")
        if not 0.0 <= self.steer_share <= 1.0:
            raise ValueError(f"noise.steer_share must be in [0, 1], got {self.steer_share}")


class DartNoise:
    """Stateful per-episode noise injector.

    Args:
        params: the settings.
        rng: the episode's noise generator (seeded per episode, separate from the world's).
    """

    def __init__(self, params: NoiseParams, rng: np.random.Generator) -> None:
        self.p, self.rng = params, rng
        self.rate = float(rng.uniform(*params.onset_rate))
        self._t = 0.0  # seconds into the running event
        self._duration = 0.0  # 0 = no event running
        self._offset = np.zeros(3)

    def __call__(self, clean: np.ndarray, dt: float) -> tuple[np.ndarray, bool]:
        """(executed controls (3,) float32, noise active) for one control step of ``dt`` seconds."""
        clean = np.asarray(clean, dtype=np.float32)
        if not self.p.enabled:
            return clean.copy(), False
        if self._duration == 0.0 and self.rng.random() < self.rate * dt:
            self._start()
        if self._duration == 0.0:
            return clean.copy(), False
        shape = math.sin(math.pi * min(self._t / self._duration, 1.0))
        executed = clean + (self._offset * shape).astype(np.float32)
        self._t += dt
        if self._t >= self._duration:
            self._duration = 0.0
        lo = np.array([-1.0, 0.0, 0.0], np.float32)
        return np.clip(executed, lo, 1.0).astype(np.float32), True

    def _start(self) -> None:
        p, rng = self.p, self.rng
        self._t, self._duration = 0.0, float(rng.uniform(*p.duration_s))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        self._offset = np.zeros(3)
        if rng.random() < p.steer_share:
            self._offset[0] = sign * rng.uniform(*p.steer_magnitude)
        else:
            self._offset[1 if sign > 0 else 2] = rng.uniform(*p.pedal_magnitude)
