"""Closed-loop driving metrics: per-step facts -> per-episode scores -> mean and 95% CI over seeds.

The scores follow the CARLA benchmarks driving papers report:

* **success** (NoCrash's rule): the final goal was reached within the time limit and nothing was hit
  on the way. A collision of any kind fails the episode (the env also ends it there); a red light run
  is counted and penalised in the driving score but does not fail it. The time limit is the suite's
  (:func:`mtlfd.eval.suites.timeout_s`).
* **route completion** in [0, 1]: the fraction of the planned route driven (from the env).
* **collisions** with vehicles / pedestrians / static objects (counts).
* **time in the opposite lane / on the sidewalk**: the true ``opposite_lane_fraction`` and
  ``sidewalk_fraction`` affordances integrated over time, as seconds and as a fraction of the episode.
* **infractions per km**: collisions + red lights run + sidewalk entries + opposite-lane entries,
  divided by the distance driven (CoRL2017 reports "km between infractions"; we report the inverse so
  that a policy that never moves is not rewarded with an infinite distance).
* **driving score** (CARLA leaderboard): ``route_completion * prod(penalty ** count)``, with the
  leaderboard's coefficients for collisions and red lights and 0.8 per sidewalk entry (our stand-in
  for the leaderboard's "outside route lanes" rule). Opposite-lane driving is reported but not
  penalised: the demonstrator overtakes through the opposite lane on purpose.
* **average speed** in m/s over the episode.

Each aggregated cell also says how small a success difference its episode count can detect
(:func:`min_detectable_difference`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

#: Leaderboard-style multiplicative penalty per infraction (CARLA leaderboard 1.0 coefficients).
PENALTIES: dict[str, float] = {
    "collision_pedestrian": 0.50,
    "collision_vehicle": 0.60,
    "collision_static": 0.65,
    "red_light": 0.70,
    "sidewalk_entry": 0.80,
}

COLLISION_KINDS: tuple[str, ...] = ("vehicle", "pedestrian", "static")

#: A frame counts as "in" the opposite lane / on the sidewalk when that fraction of the ego exceeds this.
ENTRY_THRESHOLD: float = 0.5

#: The per-episode scores that are aggregated (the keys of :meth:`EpisodeMetrics.scores`).
SCORE_KEYS: tuple[str, ...] = (
    "success",
    "route_completion",
    "driving_score",
    "infraction_penalty",
    "collision_vehicle",
    "collision_pedestrian",
    "collision_static",
    "red_light",
    "sidewalk_entry",
    "opposite_lane_entry",
    "opposite_lane_time_frac",
    "sidewalk_time_frac",
    "infractions_per_km",
    "avg_speed_ms",
    "distance_m",
    "duration_s",
)


@dataclass(frozen=True)
class StepFacts:
    """What one env step tells the benchmark (translated from the env's ``info`` by the runner).

    Attributes:
        dt: simulated seconds covered by the step.
        speed: ego speed after the step, m/s.
        distance: metres driven during the step.
        opposite_lane_fraction: fraction of the ego's footprint in the opposite lane, [0, 1].
        sidewalk_fraction: fraction of the ego's footprint on the sidewalk, [0, 1].
        collision: ``"vehicle"``, ``"pedestrian"``, ``"static"`` or ``None``.
        red_light: True when the ego crossed a stop line on red during the step.
        route_completion: fraction of the route driven so far, [0, 1].
        goal_reached: True when the final goal was reached during the step.
    """

    dt: float
    speed: float
    distance: float
    opposite_lane_fraction: float = 0.0
    sidewalk_fraction: float = 0.0
    collision: str | None = None
    red_light: bool = False
    route_completion: float = 0.0
    goal_reached: bool = False


@dataclass
class EpisodeMetrics:
    """Accumulates :class:`StepFacts` of one episode; :meth:`scores` gives its metrics."""

    duration_s: float = 0.0
    distance_m: float = 0.0
    opposite_lane_s: float = 0.0
    sidewalk_s: float = 0.0
    route_completion: float = 0.0
    goal_reached: bool = False
    end_reason: str = ""
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_COUNT_KEYS, 0))
    _in_opposite: bool = False
    _on_sidewalk: bool = False

    def add(self, facts: StepFacts) -> None:
        """Adds one step."""
        if facts.dt <= 0:
            raise ValueError(f"a step must cover a positive time, got dt={facts.dt} s")
        self.duration_s += facts.dt
        self.distance_m += max(facts.distance, 0.0)
        self.opposite_lane_s += facts.dt * float(np.clip(facts.opposite_lane_fraction, 0.0, 1.0))
        self.sidewalk_s += facts.dt * float(np.clip(facts.sidewalk_fraction, 0.0, 1.0))
        self.route_completion = max(self.route_completion, float(np.clip(facts.route_completion, 0, 1)))
        self.goal_reached = self.goal_reached or facts.goal_reached
        if facts.collision is not None:
            if facts.collision not in COLLISION_KINDS:
                raise ValueError(f"unknown collision kind '{facts.collision}'; valid: {COLLISION_KINDS}")
            self.counts[f"collision_{facts.collision}"] += 1
        self.counts["red_light"] += int(facts.red_light)
        # entries are rising edges, so a long stretch in the opposite lane is one infraction, not many
        in_opposite = facts.opposite_lane_fraction > ENTRY_THRESHOLD
        on_sidewalk = facts.sidewalk_fraction > ENTRY_THRESHOLD
        self.counts["opposite_lane_entry"] += int(in_opposite and not self._in_opposite)
        self.counts["sidewalk_entry"] += int(on_sidewalk and not self._on_sidewalk)
        self._in_opposite, self._on_sidewalk = in_opposite, on_sidewalk

    @property
    def collisions(self) -> int:
        """Collisions of any kind."""
        return sum(self.counts[f"collision_{kind}"] for kind in COLLISION_KINDS)

    def infraction_penalty(self) -> float:
        """The product of the leaderboard penalties, one factor per infraction, in (0, 1]."""
        return float(math.prod(coef ** self.counts[key] for key, coef in PENALTIES.items()))

    def scores(self) -> dict[str, float]:
        """The episode's metrics (keys :data:`SCORE_KEYS`)."""
        success = self.goal_reached and self.collisions == 0
        route = 1.0 if success else self.route_completion
        infractions = sum(self.counts.values())
        km = self.distance_m / 1000.0
        duration = max(self.duration_s, 1e-9)
        return {
            "success": float(success),
            "route_completion": route,
            "driving_score": route * self.infraction_penalty(),
            "infraction_penalty": self.infraction_penalty(),
            **{key: float(value) for key, value in self.counts.items()},
            "opposite_lane_time_frac": self.opposite_lane_s / duration,
            "sidewalk_time_frac": self.sidewalk_s / duration,
            # no distance driven: infractions are charged against a nominal 1 m so that they still count
            "infractions_per_km": infractions / max(km, 1e-3),
            "avg_speed_ms": self.distance_m / duration,
            "distance_m": self.distance_m,
            "duration_s": self.duration_s,
        }


_COUNT_KEYS: tuple[str, ...] = (
    "collision_vehicle",
    "collision_pedestrian",
    "collision_static",
    "red_light",
    "sidewalk_entry",
    "opposite_lane_entry",
)

# Two-sided 95% Student-t quantiles t_{0.975, df} for df = 1..30 (beyond that the normal 1.96 is
# within 2%). A table keeps scipy out of the dependencies.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t_quantile_975(df: int) -> float:
    """The 97.5% quantile of Student's t with ``df`` degrees of freedom (two-sided 95% CI)."""
    if df < 1:
        raise ValueError(f"a confidence interval needs at least 2 samples (df >= 1), got df={df}")
    return _T975[df - 1] if df <= len(_T975) else 1.96


def mean_ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and 95% CI half-width (Student t) of ``values``; half-width is NaN for one value."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("cannot aggregate an empty list of values")
    if x.size == 1:
        return float(x[0]), float("nan")
    half = t_quantile_975(x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


#: Scores that are 0/1 outcomes per episode: their interval is Wilson's over episodes.
BINARY_KEYS: tuple[str, ...] = ("success",)
#: Scores in [0, 1] per episode, shown as rates (their interval, like every non-binary score's, is a
#: percentile bootstrap over episodes: :func:`episode_interval`).
BOUNDED_KEYS: tuple[str, ...] = (
    "route_completion",
    "driving_score",
    "infraction_penalty",
    "opposite_lane_time_frac",
    "sidewalk_time_frac",
)
_Z975 = 1.959964


def wilson_interval(successes: float, n: int) -> tuple[float, float]:
    """95% Wilson score interval of a proportion ``successes / n``; always inside [0, 1].

    Unlike a normal or Student-t interval it stays sensible at 0/n and n/n and for small n (it is
    what a rate over a few dozen episodes needs). ``(nan, nan)`` for ``n == 0``.
    """
    if n <= 0:
        return float("nan"), float("nan")
    p, z2 = successes / n, _Z975**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = _Z975 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


#: Test settings of :func:`min_detectable_difference`: two-sided 5% level, 80% power.
DETECT_ALPHA: float = 0.05
DETECT_POWER: float = 0.80


def min_detectable_difference(
    rate: float, n: int, alpha: float = DETECT_ALPHA, power: float = DETECT_POWER
) -> float:
    """The smallest success-rate difference between two policies, each driven ``n`` episodes of a
    cell, that a two-sided two-proportion z-test at level ``alpha`` detects with ``power``, around
    the observed ``rate``.

    The test: H0 ``p1 = p2`` against ``p1 - p2 = d``, equal ``n`` per policy, normal approximation
    without continuity correction (Fleiss, Levin & Paik, *Statistical Methods for Rates and
    Proportions*, 3rd ed., eq. 4.14)::

        n = (z_{1-alpha/2} * sqrt(2 * pbar * (1 - pbar)) + z_power * sqrt(p1 * q1 + p2 * q2))**2 / d**2

    with ``p1 = max(rate, 1 - rate)``, ``p2 = p1 - d`` (the direction a rate near 0 or 1 can move;
    by symmetry the same for ``1 - rate``) and ``pbar = (p1 + p2) / 2``, solved for ``d`` by
    bisection. At 0.05 / 0.80 a cell of 170 episodes detects 0.15 at a rate of 0.5 and 0.11 at 0.9;
    the 3 to 6 episodes of a small suite's cell detect 0.7 or more at a rate of 1, and nothing at 0.5.

    Returns:
        ``d`` in (0, 1]; ``inf`` when no difference up to ``p1`` is detectable, NaN for ``n == 0``.
    """
    if n <= 0:
        return float("nan")
    z_alpha, z_power = NormalDist().inv_cdf(1 - alpha / 2), NormalDist().inv_cdf(power)
    p1 = max(float(rate), 1.0 - float(rate))

    def detected(d: float) -> bool:
        p2, pbar = p1 - d, p1 - d / 2
        spread = z_alpha * math.sqrt(2 * pbar * (1 - pbar)) + z_power * math.sqrt(
            p1 * (1 - p1) + p2 * (1 - p2)
        )
        return math.sqrt(n) * d >= spread

    if not detected(p1):
        return math.inf
    low, high = 0.0, p1
    for _ in range(50):
        mid = (low + high) / 2
        low, high = (low, mid) if detected(mid) else (mid, high)
    return high


def bootstrap_interval(values: Sequence[float], resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean of ``values`` (resampled with replacement).

    The bounds are means of resamples, so they never leave the values' range: a [0, 1] score keeps a
    [0, 1] interval. Deterministic for a given ``seed``; ``(nan, nan)`` for no values.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    return float(low), float(high)


def episode_interval(key: str, values: Sequence[float]) -> tuple[float, float]:
    """The 95% interval shown for score ``key`` over its per-episode ``values``: Wilson's for 0/1
    outcomes (:data:`BINARY_KEYS`), a percentile bootstrap for every other score. Both stay inside
    the values' range, so rates stay in [0, 1] and counts or speeds non-negative."""
    if key in BINARY_KEYS:
        return wilson_interval(sum(values), len(values))
    return bootstrap_interval(values)


def paired_difference(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Paired differences ``a_i - b_i`` (e.g. two variants on the same seeds): mean, 95% t-interval
    (``low``, ``high``; NaN for one pair), ``n`` and the sign count (``negative``, ``positive``).

    Raises:
        ValueError: for sequences of different lengths or no pairs.
    """
    if len(a) != len(b):
        raise ValueError(f"paired values need equal lengths, got {len(a)} and {len(b)}")
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    mean, half = mean_ci95(d)
    return {
        "mean": mean,
        "low": mean - half,
        "high": mean + half,
        "n": int(d.size),
        "negative": int((d < 0).sum()),
        "positive": int((d > 0).sum()),
    }


def aggregate(
    episodes: Iterable[Mapping[str, object]], group_by: Sequence[str] = ("task", "traffic", "town")
) -> list[dict[str, object]]:
    """Mean and 95% CI, per group of episodes and over all of them.

    Each episode row holds its ``seed``, the ``group_by`` keys and the :data:`SCORE_KEYS`. Episodes are
    first averaged within a seed, then the per-seed means are averaged; ``ci95`` is the t-interval
    half-width over seeds (the seeds are the independent repetitions). ``low`` / ``high`` are the
    interval to show: Wilson over episodes for 0/1 outcomes (:data:`BINARY_KEYS`) and a percentile
    bootstrap over episodes for every other score. Both stay inside the values' range: a [0, 1]
    score keeps a [0, 1] interval and a count or a speed a non-negative one, where a t-interval over
    a few seeds gives nonsense such as 0.667 ± 1.434 or a collision rate of 0.2 [-0.355, 0.755].

    Returns:
        One row per group (plus a final ``"all"`` row): the group keys, ``n_seeds``, ``n_episodes``,
        ``detectable_difference`` (:func:`min_detectable_difference` at the group's success rate and
        episode count) and ``{metric: {"mean": m, "ci95": h, "low": l, "high": u}}`` for every score.
    """
    rows = list(episodes)
    if not rows:
        raise ValueError("no episodes to aggregate")
    groups: dict[tuple[object, ...], list[Mapping[str, object]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in group_by), []).append(row)
    out = [
        {**dict(zip(group_by, key, strict=True)), **_seed_stats(members)}
        for key, members in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0])))
    ]
    out.append({**dict.fromkeys(group_by, "all"), **_seed_stats(rows)})
    return out


def _seed_stats(rows: Sequence[Mapping[str, object]]) -> dict[str, object]:
    """Per-seed means of every score, then mean + CI over seeds."""
    by_seed: dict[object, list[Mapping[str, object]]] = {}
    for row in rows:
        by_seed.setdefault(row["seed"], []).append(row)
    stats: dict[str, object] = {"n_seeds": len(by_seed), "n_episodes": len(rows)}
    rate = float(np.mean([float(r["success"]) for r in rows]))
    stats["detectable_difference"] = min_detectable_difference(rate, len(rows))
    for key in SCORE_KEYS:
        per_seed = [float(np.mean([float(r[key]) for r in members])) for members in by_seed.values()]
        mean, half = mean_ci95(per_seed)
        low, high = episode_interval(key, [float(r[key]) for r in rows])
        stats[key] = {"mean": mean, "ci95": half, "low": low, "high": high}
    return stats


def format_interval(stat: Mapping[str, float], digits: int = 3) -> str:
    """``mean [low, high]`` of an :func:`aggregate` entry (just the mean when the interval is NaN)."""
    mean, low, high = stat["mean"], stat.get("low", float("nan")), stat.get("high", float("nan"))
    if math.isnan(low) or math.isnan(high):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def episode_row(meta: Mapping[str, object], metrics: EpisodeMetrics) -> dict[str, object]:
    """One JSON-ready row: the episode's identity (``meta``), its end reason and its scores."""
    return {**meta, "end_reason": metrics.end_reason, **metrics.scores()}


__all__ = [
    "BINARY_KEYS",
    "BOUNDED_KEYS",
    "COLLISION_KINDS",
    "PENALTIES",
    "SCORE_KEYS",
    "EpisodeMetrics",
    "StepFacts",
    "aggregate",
    "bootstrap_interval",
    "episode_interval",
    "episode_row",
    "format_interval",
    "mean_ci95",
    "min_detectable_difference",
    "paired_difference",
    "t_quantile_975",
    "wilson_interval",
]
