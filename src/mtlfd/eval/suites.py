"""Benchmark suites (the ``SUITES`` registry): fixed, seeded lists of closed-loop episodes.

A suite is modelled on the CARLA benchmarks driving papers report:

* **task tiers** (CoRL2017): ``straight`` (a route with no turn), ``one_turn`` (exactly one turn),
  ``navigation`` (any route, usually several turns) and ``navigation_dynamic`` (the same with traffic);
* **traffic tiers** (NoCrash): ``empty``, ``regular``, ``dense`` — NPC vehicle and pedestrian counts;
* **towns**: the training layout and a held-out layout (another town seed).

A *cell* is a (task, traffic) pair. CoRL2017's first three tasks run without dynamic obstacles and
NoCrash drives navigation routes in the three traffic tiers, so the default cells are
``straight/empty, one_turn/empty, navigation/empty, navigation_dynamic/regular, navigation_dynamic/dense``
— both benchmarks in five cells. Every cell is driven in every town for every evaluation ``seed``,
``episodes`` times; each episode's env seed is a stable hash of its identity, so the same suite gives
the same episodes in any process on any machine.

Towns and traffic tiers are plain override mappings deep-merged into the sim config, so a suite
never needs to know the simulator's internals beyond the keys it names.
"""

from __future__ import annotations

import copy
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mtlfd.registries import SUITES

#: CoRL2017's time limit: the time to drive the route at 10 km/h, plus a start-up allowance (s).
TIMEOUT_SPEED_MS: float = 10.0 / 3.6
TIMEOUT_SLACK_S: float = 10.0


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
    """Simulated seconds a policy gets for a route (CoRL2017: the route at 10 km/h, + slack)."""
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
    """A named, ordered list of episodes."""

    name: str
    episodes: tuple[EpisodeSpec, ...]

    def __len__(self) -> int:
        return len(self.episodes)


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


def build_suite(
    name: str,
    sim: Mapping[str, Any],
    towns: Mapping[str, Mapping[str, Any]],
    traffic: Mapping[str, Mapping[str, Any]],
    cells: Sequence[Sequence[str]] = DEFAULT_CELLS,
    seeds: Sequence[int] = (0, 1, 2),
    episodes: int = 2,
    sim_overrides: Mapping[str, Any] | None = None,
) -> Suite:
    """Expands a suite definition into its episodes.

    Args:
        name: the suite's name (labels results).
        sim: the base sim config (``conf/sim/<name>.yaml`` as a mapping).
        towns: town label -> sim overrides (e.g. ``{"train": {}, "heldout": {"town": {"seed": 1001}}}``).
        traffic: traffic tier -> sim overrides (NPC / pedestrian counts).
        cells: (task, traffic) pairs to drive; tasks from :data:`TASKS`.
        seeds: evaluation seeds (>= 3 for a confidence interval worth reading).
        episodes: episodes per (town, cell, seed).
        sim_overrides: applied to every episode first (e.g. lift the env's time limit, since the
            task's CoRL2017 time limit governs).

    Raises:
        ValueError: for an unknown task or traffic tier, no towns, no seeds or a non-positive count.
    """
    if not towns or not seeds or episodes < 1:
        raise ValueError(
            f"suite '{name}' needs at least one town, one seed and episodes >= 1 "
            f"(got towns={list(towns)}, seeds={list(seeds)}, episodes={episodes})"
        )
    specs = []
    sim = deep_merge(sim, sim_overrides or {})
    for task_name, tier in cells:
        if task_name not in TASKS:
            raise ValueError(f"suite '{name}': unknown task '{task_name}'; valid tasks: {', '.join(TASKS)}")
        if tier not in traffic:
            raise ValueError(f"suite '{name}': unknown traffic tier '{tier}'; defined: {', '.join(traffic)}")
        task = TASKS[task_name]
        goals = {} if task.n_goals is None else {"n_goals": task.n_goals}
        for town, town_overrides in towns.items():
            episode_sim = deep_merge(deep_merge(deep_merge(sim, town_overrides), traffic[tier]), goals)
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
    return Suite(name, tuple(specs))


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
