"""Which DAgger iteration a run ships: the last one, or the one that drives best on a selection slice.

One more fine-tuning iteration can move a policy a long way in either direction: in the measured
``drive_cpu`` runs a single 1,800-step iteration took the tiny suite from 11/30 to 29/30, and another
from 28/30 to 18/30 (``docs/benchmark.md``, "Why the training seeds spread"). Shipping the last
iteration then ships whichever way the last step went. With ``dagger.select`` set, every iteration
from ``first`` on is scored closed-loop on *selection suites*, each a list of ``mtlfd-evaluate``
overrides whose seeds the final evaluation does not use, and the iteration with the most successes
over all of them is shipped (ties: the higher mean route completion, then the later iteration).

``dagger.select: null`` ships the last iteration. Either way the shipped checkpoint is copied to
``RUN/policy.ckpt`` and the choice, with every candidate's score, goes to ``RUN/selected.json``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

#: The Hydra config that selection suites are composed from (``mtlfd-evaluate``'s).
EVALUATE_CONFIG = "evaluate"


@dataclass(frozen=True)
class SelectConfig:
    """The ``dagger.select`` settings.

    Attributes:
        first: the first candidate iteration (earlier ones, still learning from expert-heavy rollouts,
            are not scored).
        suites: name -> ``mtlfd-evaluate`` overrides of one selection suite, e.g.
            ``{"tiny": ("suite=tiny", "suite.seeds=[0,1]")}``.
    """

    first: int
    suites: Mapping[str, tuple[str, ...]]

    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any] | None, iterations: int) -> SelectConfig | None:
        """Builds and checks ``dagger.select`` (``None``: ship the last iteration).

        Args:
            cfg: the ``dagger.select`` mapping, or ``None``.
            iterations: how many iterations the run has (``len(dagger.beta)``).

        Raises:
            ValueError: one sentence naming the key, the value and what is allowed.
        """
        if cfg is None:
            return None
        cfg = dict(cfg)
        unknown = sorted(set(cfg) - {"first", "suites"})
        if unknown:
            raise ValueError(f"unknown dagger.select settings {unknown}; valid: first, suites")
        first = int(cfg.get("first", 0))
        if not 0 <= first < iterations:
            raise ValueError(
                f"dagger.select.first={first} must name one of the run's iterations, 0 to {iterations - 1}"
            )
        suites = cfg.get("suites") or {}
        if not isinstance(suites, Mapping) or not suites:
            raise ValueError(
                "dagger.select.suites must map a name to a list of mtlfd-evaluate overrides, "
                "e.g. {tiny: [suite=tiny, 'suite.seeds=[0,1]']}"
            )
        for name, overrides in suites.items():
            if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides):
                raise ValueError(
                    f"dagger.select.suites.{name} must be a list of override strings, got {overrides!r}"
                )
        return cls(first=first, suites={str(k): tuple(v) for k, v in suites.items()})

    def candidates(self, iterations: int) -> range:
        """The iterations that are scored: ``first`` to the last."""
        return range(self.first, iterations)


def compose_suites(select: SelectConfig) -> dict[str, dict[str, Any]]:
    """Each selection suite's ``{"suite": ..., "sim": ...}``, composed as ``mtlfd-evaluate`` would.

    Inside a Hydra app (``mtlfd-dagger``) the app's config search path is used, so ``--config-dir``
    and plugins' config folders apply; elsewhere (tests, scripts) the package's config folder.

    Raises:
        hydra.errors.ConfigCompositionException / MissingConfigException: an unknown suite or key.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from mtlfd.paths import config_dir
    from mtlfd.plain import to_plain

    def one(overrides: Sequence[str]) -> dict[str, Any]:
        cfg = compose(EVALUATE_CONFIG, overrides=list(overrides))
        return {"suite": to_plain(cfg.suite), "sim": to_plain(cfg.sim)}

    if GlobalHydra.instance().is_initialized():
        return {name: one(overrides) for name, overrides in select.suites.items()}
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return {name: one(overrides) for name, overrides in select.suites.items()}


@dataclass(frozen=True)
class Candidate:
    """One iteration's score over all selection suites."""

    iteration: int
    successes: int
    episodes: int
    route_completion: float  # mean over the selection episodes


def score(iteration: int, results: Sequence[Mapping[str, Any]]) -> Candidate:
    """Pools the closed-loop results (``closed_loop.json`` contents) of one iteration's selection suites."""
    episodes = [e for r in results for e in r["episodes"]]
    n = len(episodes)
    return Candidate(
        iteration=iteration,
        successes=sum(int(bool(e["success"])) for e in episodes),
        episodes=n,
        route_completion=sum(float(e["route_completion"]) for e in episodes) / max(n, 1),
    )


def pick(candidates: Sequence[Candidate]) -> Candidate:
    """The candidate with the most successes; ties go to the higher route completion, then the later one.

    Raises:
        ValueError: no candidates.
    """
    if not candidates:
        raise ValueError("no iteration was scored for selection")
    return max(candidates, key=lambda c: (c.successes, c.route_completion, c.iteration))


def record(chosen: int, candidates: Sequence[Candidate], checkpoint: str, rule: str) -> dict[str, Any]:
    """The contents of ``RUN/selected.json``: the shipped iteration, its checkpoint, the rule and scores."""
    return {
        "iteration": chosen,
        "checkpoint": checkpoint,
        "rule": rule,
        "candidates": [asdict(c) for c in candidates],
    }
