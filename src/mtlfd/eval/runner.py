"""The closed-loop runner: drives a policy through every episode of a suite and scores it.

Episodes are independent, so they run in parallel worker processes (``workers``); each worker builds
the policy once and re-registers the gymnasium envs (new processes may lose registrations, see
highway-env issue #648). Every episode is seeded from its :class:`~mtlfd.eval.suites.EpisodeSpec`,
torch is seeded per episode, and results are sorted by episode id, so the same suite, checkpoint and
seed give the same scores whatever the number of workers.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd import sources
from mtlfd.eval import simlink
from mtlfd.eval.metrics import EpisodeMetrics, aggregate, episode_row, format_interval
from mtlfd.eval.suites import BENCHMARK_VERSION, EpisodeSpec, Suite, timeout_s

#: Env seeds tried when looking for a route of the task's shape (straight routes are ~2% of random
#: one-goal routes in the default town; the short tiers run without traffic, so a try costs ~1 ms).
ROUTE_TRIES: int = 1000


@dataclass(frozen=True)
class PolicySpec:
    """A picklable description of the policy to drive, built inside each worker.

    Attributes:
        kind: ``"expert"`` (the privileged reference), ``"checkpoint"`` or ``"export"``.
        checkpoint: the Lightning checkpoint path when ``kind == "checkpoint"``.
        expert: the ``EXPERTS`` config when ``kind == "expert"`` (default: the sim config's expert).
        device: torch device for a checkpoint or export policy.
        precision: ``"32"`` or ``"bf16"`` (checkpoints; exports run in fp32).
        export: the ``mtlfd-export`` artifact folder when ``kind == "export"``.
        intervention: what feeds a checkpoint's control path: ``none`` (its own auxiliary
            predictions), ``gt``, ``shuffle`` or ``zero`` (:mod:`mtlfd.eval.intervention`).
    """

    kind: str = "expert"
    checkpoint: str | None = None
    expert: Mapping[str, Any] | None = None
    device: str = "cpu"
    precision: str = "32"
    export: str | None = None
    intervention: str = "none"

    def __post_init__(self) -> None:
        if self.kind not in ("expert", "checkpoint", "export"):
            raise ValueError(f"policy must be 'expert', a checkpoint or an export, got kind={self.kind!r}")
        if self.kind == "checkpoint" and not self.checkpoint:
            raise ValueError("a checkpoint policy needs checkpoint=PATH")
        if self.kind == "export" and not self.export:
            raise ValueError("an export policy needs export=PATH")
        if self.intervention == "none":
            return
        from mtlfd.eval.intervention import check_intervention

        check_intervention(self.intervention)
        if self.kind != "checkpoint":
            raise ValueError(
                f"intervention={self.intervention} feeds a network's control path: it needs checkpoint=PATH"
            )

    @property
    def label(self) -> str:
        """``expert`` (``expert (cautious)`` for another expert type), the checkpoint path or the
        export folder (labels results), with the intervention."""
        expert_type = (self.expert or {}).get("type", "rule_based")
        expert = "expert" if expert_type == "rule_based" else f"expert ({expert_type})"
        label = {"expert": expert, "checkpoint": str(self.checkpoint), "export": str(self.export)}[self.kind]
        return label if self.intervention == "none" else f"{label} [intervention={self.intervention}]"

    def build(self) -> Any:
        """The policy object (``reset(env)``, ``act(obs)``)."""
        from mtlfd.eval.policy import ExpertPolicy, Policy

        if self.kind == "expert":
            return ExpertPolicy(self.expert)
        if self.kind == "export":
            return Policy.from_export(self.export, device=self.device)
        policy = Policy.from_checkpoint(self.checkpoint, device=self.device, precision=self.precision)
        if self.intervention == "none":
            return policy
        from mtlfd.eval.intervention import InterventionPolicy

        return InterventionPolicy(policy, self.intervention)


@dataclass
class EpisodeResult:
    """One driven episode: its result row, and its overlay frames when video was asked for."""

    row: dict[str, Any]
    frames: list[np.ndarray] = field(default_factory=list)


def _route_reset(env: Any, spec: EpisodeSpec) -> tuple[dict[str, Any], dict[str, Any], int]:
    """Resets ``env`` to the first seed (from ``spec.env_seed`` on) whose route fits the task tier.

    Candidate seeds are probed with :func:`mtlfd.eval.simlink.route_turns_for_seed` (the route alone,
    no rendering), and the env is reset once, on the seed that fits.

    Raises:
        RuntimeError: when no fitting route shows up in :data:`ROUTE_TRIES` seeds (the town cannot
            host the task, e.g. a one-turn route in a town with no turn).
    """
    for seed in range(spec.env_seed, spec.env_seed + ROUTE_TRIES):
        if spec.task.accepts_any or spec.task.accepts(simlink.route_turns_for_seed(env, seed)):
            obs, info = env.reset(seed=seed)
            return obs, info, seed
    raise RuntimeError(
        f"{spec.id}: no route with {spec.task.min_turns}-{spec.task.max_turns} turns in {ROUTE_TRIES} "
        f"seeds from {spec.env_seed}; the town cannot host task '{spec.task.name}'"
    )


def run_episode(policy: Any, spec: EpisodeSpec, env: Any, video: bool = False) -> EpisodeResult:
    """Drives one episode to its end (goal, collision, off-road, stuck, or the task's time limit).

    Args:
        policy: an object with ``reset(env)`` and ``act(obs) -> (3,)`` controls.
        spec: the episode.
        env: a gymnasium env built from ``spec.sim`` (see :func:`mtlfd.eval.simlink.make_env`).
        video: render an overlay frame per step (see :mod:`mtlfd.overlay`).
    """
    import torch

    torch.manual_seed(spec.env_seed)
    obs, info, seed = _route_reset(env, spec)
    policy.reset(env)
    tracker = simlink.StepTracker(env, info)
    stand = simlink.StandTracker(env)
    overlay = simlink.Overlay(env, policy) if video else None
    metrics = EpisodeMetrics()
    result = EpisodeResult({})
    limit_s = timeout_s(simlink.route_length_m(env))
    reason = "timeout"
    while metrics.duration_s < limit_s - 1e-9:
        action = policy.act(obs)
        if overlay is not None:
            result.frames.append(overlay.frame(obs, info, action))
        obs, _, terminated, truncated, info = env.step(action)
        metrics.add(tracker.facts(info))
        stand.update()
        if terminated or truncated:
            reason = simlink.end_reason(info, terminated)
            break
    metrics.end_reason = reason
    meta = {**spec.meta(), "route_seed": seed, "route_m": simlink.route_length_m(env), "timeout_s": limit_s}
    result.row = {**episode_row(meta, metrics), **stand.facts(stuck=reason == "stuck")}
    return result


class _Worker:
    """Per-process state: one policy, one env per distinct sim config (towns are costly to build)."""

    policy: Any = None
    envs: dict[str, Any] = {}  # noqa: RUF012 - process-global cache by design


def _init_worker(policy_spec: PolicySpec) -> None:
    import torch

    torch.set_num_threads(1)
    simlink.register()
    from mtlfd.plugins import load_plugins

    load_plugins()  # a fresh worker process has no plugin, and a checkpoint may need one
    _Worker.policy = policy_spec.build()
    _Worker.envs = {}


def _env_for(spec: EpisodeSpec) -> Any:
    key = json.dumps(spec.sim, sort_keys=True, default=str)
    if key not in _Worker.envs:
        env = simlink.make_env(spec.sim)
        if hasattr(_Worker.policy, "check_env"):
            _Worker.policy.check_env(env)
        _Worker.envs[key] = env
    return _Worker.envs[key]


def _run_in_worker(spec: EpisodeSpec, video: bool) -> EpisodeResult:
    return run_episode(_Worker.policy, spec, _env_for(spec), video)


def _context() -> Any:
    """A forkserver context that pre-imports torch, the models and the sim once.

    Not fork: torch's and OpenCV's thread pools in this (possibly busy) process do not survive a fork
    reliably. Not spawn: every worker would import torch + torchvision again (~10 s each on a loaded
    2-core machine); the fork server imports them once and forks clean workers from itself.
    """
    sources.check_unchanged()
    context = get_context("forkserver")
    context.set_forkserver_preload(["mtlfd.eval.policy", "mtlfd.eval.simlink", "mtlfd.sim.env"])
    return context


def _results(
    suite: Suite, policy_spec: PolicySpec, workers: int, video_ids: set[str]
) -> Iterator[EpisodeResult]:
    """Yields episode results as they finish (in-process when ``workers <= 1``)."""
    if workers <= 1:
        _init_worker(policy_spec)
        for spec in suite.episodes:
            yield _run_in_worker(spec, spec.id in video_ids)
        return
    with ProcessPoolExecutor(
        workers, mp_context=_context(), initializer=_init_worker, initargs=(policy_spec,)
    ) as pool:
        futures = [pool.submit(_run_in_worker, spec, spec.id in video_ids) for spec in suite.episodes]
        for future in as_completed(futures):
            yield future.result()


def run_suite(
    suite: Suite,
    policy_spec: PolicySpec,
    workers: int = 1,
    video_episodes: int = 0,
    progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> dict[str, Any]:
    """Drives every episode of ``suite`` and aggregates the scores.

    Args:
        suite: the episodes.
        policy_spec: what drives.
        workers: parallel processes (1 = in this process).
        video_episodes: render overlay frames for the first this many episodes.
        progress: show a rich progress bar.
        on_result: called with each finished :class:`EpisodeResult` (e.g. to write its video).

    Returns:
        ``{"benchmark_version", "suite", "policy", "traffic": [the counts each (town, tier) resolved
        to], "episodes": [rows sorted by id], "aggregate": [...], "wall_s"}``.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    video_ids = {spec.id for spec in suite.episodes[:video_episodes]}
    start = time.perf_counter()
    rows = []
    with _progress(progress, len(suite), f"{suite.name} · {policy_spec.label}") as advance:
        for result in _results(suite, policy_spec, min(workers, len(suite)), video_ids):
            rows.append(result.row)
            if on_result is not None:
                on_result(result)
            advance(result.row)
    rows.sort(key=lambda r: r["id"])
    return {
        "benchmark_version": BENCHMARK_VERSION,
        "suite": suite.name,
        "policy": policy_spec.label,
        "traffic": [dict(row) for row in suite.traffic],
        "episodes": rows,
        "aggregate": aggregate(rows),
        "wall_s": time.perf_counter() - start,
    }


class _progress:
    """A rich progress bar (or nothing) whose ``advance(row)`` shows the running success rate."""

    def __init__(self, enabled: bool, total: int, title: str) -> None:
        self.enabled, self.total, self.title = enabled and total > 0, total, title
        self.successes = 0
        self.done = 0

    def __enter__(self) -> Callable[[Mapping[str, Any]], None]:
        if not self.enabled:
            return lambda row: None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
            TextColumn("{task.fields[status]}"),
        )  # fmt: skip
        self.bar.start()
        self.task = self.bar.add_task(self.title, total=self.total, status="")
        return self._advance

    def _advance(self, row: Mapping[str, Any]) -> None:
        self.done += 1
        self.successes += int(row["success"])
        status = f"success {self.successes}/{self.done} · last: {row['id']} ({row['end_reason']})"
        self.bar.update(self.task, advance=1, status=status)

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.bar.stop()


def markdown_table(results: Mapping[str, Any], keys: Sequence[str] | None = None) -> str:
    """The aggregate as a markdown table: one row per (task, traffic, town) + ``all``, mean [95% CI]
    (:func:`mtlfd.eval.metrics.aggregate`: rates' intervals stay inside [0, 1]), and the smallest
    success difference the row's episode count can detect
    (:func:`mtlfd.eval.metrics.min_detectable_difference`)."""
    keys = keys or (
        "success", "route_completion", "driving_score", "collision_vehicle", "collision_pedestrian",
        "collision_static", "red_light", "opposite_lane_time_frac", "sidewalk_time_frac",
        "infractions_per_km", "avg_speed_ms",
    )  # fmt: skip
    head = ["task", "traffic", "town", "seeds", "episodes", "detectable Δ success", *keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in results["aggregate"]:
        detectable = row.get("detectable_difference")
        cells = [
            str(row["task"]),
            str(row["traffic"]),
            str(row["town"]),
            str(row["n_seeds"]),
            str(row["n_episodes"]),
            "–" if detectable is None or not math.isfinite(detectable) else f"{detectable:.2f}",
        ]
        cells += [format_interval(row[key]) for key in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def traffic_table(results: Mapping[str, Any]) -> str:
    """The vehicles and pedestrians each (town, traffic tier) of the results resolved to, with the
    town's road length and spawn capacity (empty for results without the counts)."""
    rows = results.get("traffic") or []
    if not rows:
        return ""
    head = ["town", "traffic", "road km", "vehicles", "pedestrians", "vehicles / km", "pedestrians / km",
            "vehicle capacity"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        km = float(row["road_km"])
        per_km = [
            "–" if row[key] is None or km <= 0 else f"{int(row[key]) / km:.1f}"
            for key in ("n_vehicles", "n_pedestrians")
        ]
        cells = [row["town"], row["traffic"], f"{km:.2f}", str(row["n_vehicles"]), str(row["n_pedestrians"]),
                 *per_km, str(row["vehicle_capacity"])]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: Episode endings, in the order the endings table shows them.
END_REASONS: tuple[str, ...] = ("goal", "collision", "offroad", "stuck", "timeout")


def endings_table(results: Mapping[str, Any]) -> str:
    """How the episodes of each (task, traffic) end, with why the ``stuck`` ones stood.

    The last column counts each ``stuck_cause`` (:class:`mtlfd.eval.simlink.StandTracker`, the cause
    that held the final stand longest) with, in brackets, how many of those the expert would have
    driven on from; then how many of the stands spent a second or more at a green stop line with
    nothing in the way (the stall). ``unrecorded`` for results written before the causes were.
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in results["episodes"]:
        groups.setdefault((str(row["task"]), str(row["traffic"])), []).append(row)
    head = ["task", "traffic", *END_REASONS, "stuck: cause (expert would go)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (task, traffic), rows in sorted(groups.items()):
        counts = [str(sum(r["end_reason"] == reason for r in rows)) for reason in END_REASONS]
        stuck = _stuck_causes([r for r in rows if r["end_reason"] == "stuck"])
        lines.append("| " + " | ".join([task, traffic, *counts, stuck]) + " |")
    return "\n".join(lines) + "\n"


def _stuck_causes(stuck: Sequence[Mapping[str, Any]]) -> str:
    """``junction 5 (5), red_light 3 (0); 4 stood at a green line`` for a cell's stuck rows."""
    if not stuck:
        return "–"
    causes: dict[str, list[bool]] = {}
    for r in stuck:
        causes.setdefault(str(r.get("stuck_cause") or "unrecorded"), []).append(
            bool(r.get("stuck_expert_go"))
        )
    text = ", ".join(
        f"{cause} {len(go)}" + ("" if cause == "unrecorded" else f" ({sum(go)})")
        for cause, go in sorted(causes.items())
    )
    at_green = sum(float((r.get("stuck_cause_s") or {}).get("green_light", 0.0)) >= 1.0 for r in stuck)
    return text + (f"; {at_green} stood at a green line" if at_green else "")


def write_results(
    results: Mapping[str, Any], out_dir: str | Path, name: str = "closed_loop"
) -> tuple[Path, Path]:
    """Writes ``<name>.json`` (episodes + aggregate) and ``<name>.md`` (the table, how the episodes
    end, the resolved traffic counts and the benchmark version) into ``out_dir``."""
    from mtlfd.eval.suites import results_version

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / f"{name}.json", out / f"{name}.md"
    js.write_text(json.dumps(results, indent=2, default=_json_default))
    title = (
        f"# Closed loop: {results['policy']} on suite `{results['suite']}` "
        f"(benchmark v{results_version(results)})\n\n"
    )
    note = (
        f"\nmean [95% CI]: Wilson (success) or percentile bootstrap (other scores) over episodes; "
        f"{len(results['episodes'])} episodes, {results['wall_s']:.0f} s wall. detectable Δ success: the "
        "smallest success difference from another policy on as many episodes that a two-sided "
        "two-proportion test at 5% detects with 80% power, around the row's rate.\n"
    )
    traffic = traffic_table(results)
    counts = f"\n## Traffic per town\n\n{traffic}" if traffic else ""
    endings = f"\n## How the episodes end\n\n{endings_table(results)}"
    md.write_text(title + markdown_table(results) + note + endings + counts)
    return js, md


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
