"""Benchmark suites (the ``SUITES`` registry): fixed, seeded lists of closed-loop episodes.

A suite is modelled on the CARLA benchmarks driving papers report:

* **task tiers** (CoRL2017): ``straight`` (a route with no turn), ``one_turn`` (exactly one turn),
  ``navigation`` (any route, usually several turns) and ``navigation_dynamic`` (the same with traffic);
* **traffic tiers** (NoCrash): ``empty``, ``regular``, ``dense`` — NPC vehicles and pedestrians *per
  km of road*, NoCrash's Town01 figures, so that every town (tiny, default, held-out, a plugin's) gets
  the density the tier's name promises; plus ``paper``, the paper's fixed 120 / 140 (the density the
  default town's demonstrations are recorded at);
* **towns**: the training layout and held-out layouts (other town seeds).

A *cell* is a (task, traffic) pair. CoRL2017's first three tasks run without dynamic obstacles and
NoCrash drives navigation routes in the three traffic tiers, so the default cells are
``straight/empty, one_turn/empty, navigation/empty, navigation_dynamic/regular, navigation_dynamic/dense``
— both benchmarks in five cells. Every cell is driven in every town for every evaluation ``seed``,
``episodes`` times; each episode's env seed is a stable hash of its identity, so the same suite gives
the same episodes in any process on any machine.

Towns and traffic tiers are plain override mappings deep-merged into the sim config (a tier's
densities first become counts for the town), so a suite never needs to know the simulator's internals
beyond the keys it names.

Scores carry :data:`BENCHMARK_VERSION`; results of different versions are never compared
(:func:`require_one_version`).
"""

from __future__ import annotations

import copy
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mtlfd.registries import SUITES

#: The benchmark's version, written into every closed-loop result. Bump it whenever a change makes a
#: score incomparable with earlier ones (traffic tiers, time limits, success rules, episode seeds).
#: 1: CoRL2017's time limit, tiers as fixed counts (regular 120 / 140, dense 200 / 250 in the default
#: town). 2: NoCrash's time limit and per-km traffic tiers.
BENCHMARK_VERSION: int = 2

#: NoCrash's time limit (CARLA driving-benchmarks, as LBC's port uses it for every suite): the time to
#: drive the route at 5 km/h, plus a start-up allowance (s).
TIMEOUT_SPEED_MS: float = 5.0 / 3.6
TIMEOUT_SLACK_S: float = 20.0

#: Km of road in NoCrash's Town01, which carries 0 / 20 / 100 vehicles and 0 / 50 / 250 pedestrians
#: in its empty / regular / dense tiers (CARLA driving-benchmarks, ``carla100.py``).
NOCRASH_TOWN01_KM: float = 2.9

#: A tier's density keys -> the sim count each becomes in a town (``round(density * road km)``).
DENSITY_KEYS: dict[str, str] = {"vehicles_per_km": "n_vehicles", "pedestrians_per_km": "n_pedestrians"}

#: The built-in traffic tiers: name -> definition. ``vehicles_per_km`` / ``pedestrians_per_km`` scale
#: with each town's road length; any other key is a sim override (``n_vehicles`` / ``n_pedestrians``
#: are fixed counts). A suite config's ``traffic`` adds tiers or replaces these by name.
TRAFFIC_TIERS: dict[str, dict[str, Any]] = {
    "empty": {"vehicles_per_km": 0.0, "pedestrians_per_km": 0.0},
    "regular": {"vehicles_per_km": 20 / NOCRASH_TOWN01_KM, "pedestrians_per_km": 50 / NOCRASH_TOWN01_KM},
    "dense": {"vehicles_per_km": 100 / NOCRASH_TOWN01_KM, "pedestrians_per_km": 250 / NOCRASH_TOWN01_KM},
    "paper": {"n_vehicles": 120, "n_pedestrians": 140},
}


@dataclass(frozen=True)
class Task:
    """A CoRL2017 task tier: which routes qualify.

    Attributes:
        name: the tier's name.
        min_turns / max_turns: the number of left/right turns a qualifying route has (inclusive).
        n_goals: goal points the route visits (``None`` = the sim config's); one leg for the short tiers.
    """

    name: str
    min_turns: int
    max_turns: int
    n_goals: int | None = None

    def accepts(self, turns: int) -> bool:
        """True when a route with ``turns`` left/right turns belongs to this tier."""
        return self.min_turns <= turns <= self.max_turns

    @property
    def accepts_any(self) -> bool:
        """True for tiers that take whatever route the planner draws (navigation)."""
        return self.min_turns <= 0 and self.max_turns >= ANY_TURNS


def timeout_s(route_length_m: float) -> float:
    """Simulated seconds a policy gets for a route (NoCrash: the route at 5 km/h, + 20 s)."""
    return TIMEOUT_SLACK_S + route_length_m / TIMEOUT_SPEED_MS


#: "Any number of turns" (navigation tiers).
ANY_TURNS: int = 99

#: The CoRL2017 tiers.
TASKS: dict[str, Task] = {
    "straight": Task("straight", 0, 0, n_goals=1),
    "one_turn": Task("one_turn", 1, 1, n_goals=1),
    "navigation": Task("navigation", 0, ANY_TURNS),
    "navigation_dynamic": Task("navigation_dynamic", 0, ANY_TURNS),
}

DEFAULT_CELLS: tuple[tuple[str, str], ...] = (
    ("straight", "empty"),
    ("one_turn", "empty"),
    ("navigation", "empty"),
    ("navigation_dynamic", "regular"),
    ("navigation_dynamic", "dense"),
)


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a suite: where, what, with how much traffic, and its env seed.

    Attributes:
        suite: the suite's name.
        town: the town's label (``train`` / ``heldout``).
        task: a :class:`Task`.
        traffic: the traffic tier's name.
        seed: the evaluation seed (the unit the confidence interval is taken over).
        index: the episode's index within its (town, cell, seed).
        env_seed: the seed passed to ``env.reset``.
        sim: the complete sim config of this episode (base + town + traffic overrides).
    """

    suite: str
    town: str
    task: Task
    traffic: str
    seed: int
    index: int
    env_seed: int
    sim: Mapping[str, Any] = field(repr=False)

    @property
    def id(self) -> str:
        """A readable unique name, e.g. ``tiny/train/straight/empty/s0/e1``."""
        return f"{self.suite}/{self.town}/{self.task.name}/{self.traffic}/s{self.seed}/e{self.index}"

    def meta(self) -> dict[str, Any]:
        """The identity fields of a result row."""
        return {
            "id": self.id,
            "suite": self.suite,
            "town": self.town,
            "task": self.task.name,
            "traffic": self.traffic,
            "seed": self.seed,
            "index": self.index,
            "env_seed": self.env_seed,
        }


@dataclass(frozen=True)
class Suite:
    """A named, ordered list of episodes.

    Attributes:
        name: the suite's name.
        episodes: the episodes, in order.
        traffic: per (town, traffic tier) driven, the counts the tier resolved to there
            (:func:`resolve_tier`: ``town``, ``traffic``, ``road_km``, ``n_vehicles``,
            ``n_pedestrians``, ``vehicle_capacity``); empty for a suite built without
            :func:`build_suite`.
    """

    name: str
    episodes: tuple[EpisodeSpec, ...]
    traffic: tuple[Mapping[str, Any], ...] = ()

    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def episodes_per_cell(self) -> dict[tuple[str, str, str], int]:
        """(task, traffic, town) -> episodes driven there (what a cell's success rate is taken over)."""
        counts: dict[tuple[str, str, str], int] = {}
        for spec in self.episodes:
            key = (spec.task.name, spec.traffic, spec.town)
            counts[key] = counts.get(key, 0) + 1
        return counts


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated recursively by ``override`` (nested mappings merge; anything else replaces)."""
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def env_seed_for(name: str, seed: int) -> int:
    """A stable 31-bit seed from an episode's identity (crc32 never changes across Python processes)."""
    return (zlib.crc32(name.encode()) ^ (seed * 0x9E3779B1)) & 0x7FFFFFFF


def resolve_tier(name: str, definition: Mapping[str, Any], road_km: float) -> dict[str, Any]:
    """The sim overrides of traffic tier ``name`` in a town with ``road_km`` km of road.

    Each density key (:data:`DENSITY_KEYS`) becomes its count, rounded half up (NoCrash's regular
    tier, 6.9 vehicles per km, puts 22 vehicles on the default town's 3.16 km and 3 on the tiny town's
    0.40 km); every other key passes through as a sim override.

    Raises:
        ValueError: for a negative (or non-finite) density or count, or a tier giving both a density
            and the count it becomes.
    """
    out = {key: copy.deepcopy(value) for key, value in definition.items() if key not in DENSITY_KEYS}
    for key, count in DENSITY_KEYS.items():
        if key not in definition:
            continue
        if count in definition:
            raise ValueError(f"traffic tier '{name}' sets both {key} and {count}; give one of them")
        density = float(definition[key])
        if not (math.isfinite(density) and density >= 0.0):
            raise ValueError(f"traffic tier '{name}': {key} must be a density >= 0, got {definition[key]}")
        out[count] = math.floor(density * road_km + 0.5)
    for count in DENSITY_KEYS.values():
        if count in out and int(out[count]) < 0:
            raise ValueError(f"traffic tier '{name}': {count} must be >= 0, got {out[count]}")
    return out


def build_suite(
    name: str,
    sim: Mapping[str, Any],
    towns: Mapping[str, Mapping[str, Any]],
    traffic: Mapping[str, Mapping[str, Any]] | None = None,
    cells: Sequence[Sequence[str]] = DEFAULT_CELLS,
    seeds: Sequence[int] = (0, 1, 2),
    episodes: int = 2,
    sim_overrides: Mapping[str, Any] | None = None,
) -> Suite:
    """Expands a suite definition into its episodes.

    Every (town, traffic tier) a cell drives is resolved and checked here, before any episode runs:
    the tier's densities become counts for that town's road length, and the counts must fit the
    town's spawn capacity.

    Args:
        name: the suite's name (labels results).
        sim: the base sim config (``conf/sim/<name>.yaml`` as a mapping).
        towns: town label -> sim overrides (e.g. ``{"train": {}, "heldout": {"town": {"seed": 1}}}``).
        traffic: traffic tier -> definition (:func:`resolve_tier`), added to or replacing the built-in
            :data:`TRAFFIC_TIERS` by name.
        cells: (task, traffic) pairs to drive; tasks from :data:`TASKS`.
        seeds: evaluation seeds (>= 3 for a confidence interval worth reading).
        episodes: episodes per (town, cell, seed).
        sim_overrides: applied to every episode first (e.g. lift the env's time limit, since the
            task's NoCrash time limit governs).

    Raises:
        ValueError: for an unknown task or traffic tier, a bad tier definition, a tier with more
            vehicles than a town holds, no towns, no seeds or a non-positive count.
    """
    if not towns or not seeds or episodes < 1:
        raise ValueError(
            f"suite '{name}' needs at least one town, one seed and episodes >= 1 "
            f"(got towns={list(towns)}, seeds={list(seeds)}, episodes={episodes})"
        )
    tiers = {**TRAFFIC_TIERS, **(traffic or {})}
    for task_name, tier in cells:
        if task_name not in TASKS:
            raise ValueError(f"suite '{name}': unknown task '{task_name}'; valid tasks: {', '.join(TASKS)}")
        if tier not in tiers:
            raise ValueError(f"suite '{name}': unknown traffic tier '{tier}'; defined: {', '.join(tiers)}")
    sim = deep_merge(sim, sim_overrides or {})
    resolved: dict[tuple[str, str], dict[str, Any]] = {}
    counts = []
    for town, town_overrides in towns.items():
        for tier in dict.fromkeys(tier for _, tier in cells):
            overrides, row = _resolve_in_town(name, town, tier, tiers[tier], deep_merge(sim, town_overrides))
            resolved[town, tier] = overrides
            counts.append(row)
    specs = []
    for task_name, tier in cells:
        task = TASKS[task_name]
        goals = {} if task.n_goals is None else {"n_goals": task.n_goals}
        for town, town_overrides in towns.items():
            episode_sim = deep_merge(deep_merge(deep_merge(sim, town_overrides), resolved[town, tier]), goals)
            for seed in seeds:
                for index in range(episodes):
                    ident = f"{name}/{town}/{task_name}/{tier}/e{index}"
                    specs.append(
                        EpisodeSpec(
                            name,
                            town,
                            task,
                            tier,
                            int(seed),
                            index,
                            env_seed_for(ident, int(seed)),
                            episode_sim,
                        )
                    )
    return Suite(name, tuple(specs), tuple(counts))


def _resolve_in_town(
    suite: str, town: str, tier: str, definition: Mapping[str, Any], town_sim: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(sim overrides, counts row) of ``tier`` in ``town``; raises when its vehicles overfill the town."""
    from mtlfd.eval.simlink import town_of

    layout = town_of(town_sim)
    try:
        overrides = resolve_tier(tier, definition, layout.road_length_km)
    except ValueError as error:
        raise ValueError(f"suite '{suite}': {error}") from None
    merged = deep_merge(town_sim, overrides)
    row = {
        "town": town,
        "traffic": tier,
        "road_km": round(layout.road_length_km, 3),
        "n_vehicles": merged.get("n_vehicles"),
        "n_pedestrians": merged.get("n_pedestrians"),
        "vehicle_capacity": layout.vehicle_capacity,
    }
    if row["n_vehicles"] is not None and int(row["n_vehicles"]) > layout.vehicle_capacity:
        raise ValueError(
            f"suite '{suite}': traffic tier '{tier}' puts {row['n_vehicles']} vehicles in town '{town}' "
            f"({layout.road_length_km:.2f} km of road), which holds at most {layout.vehicle_capacity}; "
            "lower the tier's vehicles_per_km / n_vehicles or use a larger town"
        )
    return overrides, row


def results_version(results: Mapping[str, Any]) -> int:
    """The benchmark version a closed-loop result was scored on (results without the field: 1)."""
    return int(results.get("benchmark_version", 1))


def require_one_version(versions: Mapping[str, int]) -> int:
    """The one benchmark version of results about to be compared (label -> version).

    Raises:
        ValueError: when they were scored on different versions (their scores mean different
            things: other traffic, time limits or rules), naming which result is on which version.
    """
    if not versions:
        return BENCHMARK_VERSION
    by_version: dict[int, list[str]] = {}
    for label, version in versions.items():
        by_version.setdefault(int(version), []).append(label)
    if len(by_version) > 1:
        listed = "; ".join(f"v{v}: {', '.join(labels)}" for v, labels in sorted(by_version.items()))
        raise ValueError(
            f"cannot compare closed-loop results of different benchmark versions ({listed}); re-score "
            f"them on one version (this code scores v{BENCHMARK_VERSION}) with mtlfd-evaluate"
        )
    return next(iter(by_version))


@SUITES.register(name="tiny")
def tiny(sim: Mapping[str, Any], **kwargs: Any) -> Suite:
    """A few short episodes in the tiny town (tests, quickstart): see ``conf/suite/tiny.yaml``."""
    return build_suite("tiny", sim, **kwargs)


@SUITES.register(name="town")
def town(sim: Mapping[str, Any], **kwargs: Any) -> Suite:
    """The full benchmark: CoRL2017 tasks x NoCrash traffic in the training and held-out towns."""
    return build_suite("town", sim, **kwargs)


@SUITES.register(name="nocrash")
def nocrash(sim: Mapping[str, Any], **kwargs: Any) -> Suite:
    """NoCrash only: navigation routes in empty, regular and dense traffic (cells from the config)."""
    return build_suite("nocrash", sim, **kwargs)


@SUITES.register(name="town_full")
def town_full(sim: Mapping[str, Any], **kwargs: Any) -> Suite:
    """The town suite sized for power: enough episodes per cell that a 0.15 success difference in one
    cell is detectable (``conf/suite/town_full.yaml``), in the training town and two held-out layouts."""
    return build_suite("town_full", sim, **kwargs)
