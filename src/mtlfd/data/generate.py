"""The generation driver: expert episodes from the simulator, annotated, written atomically, resumable.

Episode ``i`` is driven with seed ``base_seed + i`` and stored as ``episodes/ep_<i>``. Shard ``k`` of
``n`` owns the indices ``i % n == k``, so machines pointed at one shared folder (or at separate folders
merged later with ``mtlfd-dataset merge``) never write the same episode. A run that is killed at any
moment leaves only complete episodes plus a ``.partial/`` folder; rerunning the same command deletes
that shard's partials, skips the finished indices and continues to the target.

This module does not import torch: generation workers only need the simulator and numpy.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import multiprocessing
import time
from collections.abc import Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd import sources
from mtlfd.data import store
from mtlfd.data.annotators import build_annotators
from mtlfd.data.schema import ARRAYS
from mtlfd.plain import to_plain

#: Bumped when the generation procedure changes what an episode contains for a given seed.
GENERATOR_VERSION: str = "1"
#: StepRecord fields that become dataset arrays (the annotators add the rest, e.g. ``primitives``).
RECORD_FIELDS: tuple[str, ...] = tuple(k for k in ARRAYS if k != "primitives")


@dataclass(frozen=True)
class Plan:
    """What one generation run must produce (validated before any simulation).

    Generation stops at whichever target is reached first; at least one must be given.

    Attributes:
        episodes: target number of episodes over all shards (``None`` = no episode limit).
        frames: target number of recorded frames over all shards (``None`` = no frame limit).
        base_seed: episode ``i`` uses seed ``base_seed + i``.
        max_frames: cap on frames per episode (``None`` = until the simulator ends it).
        workers: simulator processes on this machine.
        shard: this run's shard, in ``[0, num_shards)``.
        num_shards: how many runs share the index space.
    """

    episodes: int | None = None
    frames: int | None = None
    base_seed: int = 0
    max_frames: int | None = None
    workers: int = 1
    shard: int = 0
    num_shards: int = 1

    def __post_init__(self) -> None:
        if self.episodes is None and self.frames is None:
            raise ValueError("give a generation target: episodes=N and/or frames=N")
        for name in ("episodes", "frames"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ValueError(f"the generation target {name} must be > 0 or null, got {value}")
        if self.max_frames is not None and self.max_frames <= 0:
            raise ValueError(f"max_frames must be > 0 or null, got {self.max_frames}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not 0 <= self.shard < self.num_shards:
            raise ValueError(f"shard must be in [0, num_shards={self.num_shards}), got {self.shard}")

    def indices(self) -> Iterator[int]:
        """This shard's episode indices in order (bounded for an episode target, unbounded for frames)."""
        stop = self.episodes
        i = self.shard
        while stop is None or i < stop:
            yield i
            i += self.num_shards

    def shard_frame_target(self) -> int | None:
        """Frames this shard must reach (its share of ``frames``, rounded up)."""
        return None if self.frames is None else math.ceil(self.frames / self.num_shards)


def resolve_sim_config(sim_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The simulator config with every default filled in, as JSON-plain data (what the card records).

    Validating it here also makes a bad sim config fail with the simulator's one sentence before any
    dataset folder is touched.
    """
    from mtlfd.sim.config import SimConfig

    resolved = dataclasses.asdict(SimConfig.from_mapping(sim_cfg))
    return json.loads(json.dumps(resolved))  # tuples -> lists, so a re-read card compares equal


def frame_rate(times: np.ndarray) -> float:
    """Recording rate in frames/s from the per-frame simulated time (median step, robust to one glitch)."""
    steps = np.diff(np.asarray(times, dtype=np.float64))
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if len(steps) else 0.0


def stack_records(records: list[Any]) -> dict[str, np.ndarray]:
    """Turns a list of StepRecords into time-first arrays, one per :data:`RECORD_FIELDS` entry."""
    if not records:
        raise ValueError("the simulator yielded no frames for this episode")
    return {
        key: np.stack([np.asarray(getattr(r, key), dtype=ARRAYS[key].dtype) for r in records])
        for key in RECORD_FIELDS
    }


def record_episode(
    sim_cfg: Mapping[str, Any],
    seed: int,
    max_frames: int | None,
    annotators: Mapping[str, Any] | None,
    actor: Any = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Drives one episode labelled by the expert and annotates it.

    This is the one recording path: expert demonstrations (``actor=None``: DART noise on the expert)
    and DAgger rollouts (an actor that lets the policy drive) both go through it, so their episodes
    share the schema and the annotators.

    Args:
        sim_cfg: the simulator config.
        seed: the episode seed.
        max_frames: cap on recorded frames (``None`` = until the simulator ends the episode).
        annotators: ``{name: kwargs}`` of ANNOTATORS entries.
        actor: a :class:`mtlfd.sim.rollout.Actor` deciding what is executed (default: DART noise).

    Returns:
        ``(arrays, attrs)``: the episode arrays (schema.ARRAYS plus annotator outputs) and metadata.
    """
    from mtlfd.sim.rollout import demonstrate

    start = time.perf_counter()
    records = list(demonstrate(sim_cfg, seed, max_frames=max_frames, actor=actor))
    arrays = stack_records(records)
    fps = frame_rate(arrays["time"])
    for name, annotator in build_annotators(annotators).items():
        missing = [k for k in getattr(annotator, "inputs", ()) if k not in arrays]
        if missing:
            raise ValueError(f"annotator '{name}' needs arrays {missing}, which the episode lacks")
        arrays[annotator.key] = annotator(arrays, fps)
    attrs = {
        "seed": int(seed),
        "done_reason": records[-1].done_reason,
        "frame_rate_hz": fps,
        "noise_fraction": float(arrays["noise"].mean()),
        "wall_s": round(time.perf_counter() - start, 3),
        "generator_version": GENERATOR_VERSION,
    }
    return arrays, attrs


def _init_worker() -> None:
    """Loads built-ins, plugins and the gym envs: spawned workers start bare (HighwayEnv #648)."""
    from mtlfd.plugins import load_builtins, load_plugins

    load_builtins("sim")
    importlib.import_module("mtlfd.data.annotators")
    load_plugins()
    try:
        env = importlib.import_module("mtlfd.sim.env")
    except ImportError:  # the env module is optional for the rollout API
        return
    register = getattr(env, "register_envs", None)
    if register is not None:
        register()


def _episode_job(
    root: str, sim_cfg: dict, index: int, seed: int, max_frames: int | None, annotators: dict | None
) -> int:
    """Records and writes episode ``index``; returns its frame count (runs inside a worker)."""
    arrays, attrs = record_episode(sim_cfg, seed, max_frames, annotators)
    store.write_episode(root, index, arrays, {**attrs, "index": index})
    return len(arrays["speed"])


@dataclass
class _Run:
    """The state of one generation run: what to make, what is done, and the progress bar."""

    root: Path
    sim_cfg: dict
    plan: Plan
    annotators: dict | None
    frames: int
    episodes: int
    bar: Any = None

    def wanted(self) -> bool:
        target = self.plan.shard_frame_target()
        return target is None or self.frames < target

    def args(self, index: int) -> tuple:
        p = self.plan
        return (str(self.root), self.sim_cfg, index, p.base_seed + index, p.max_frames, self.annotators)

    def finished(self, frames: int) -> None:
        self.frames, self.episodes = self.frames + frames, self.episodes + 1
        self.bar.update(frames)
        self.bar.set_postfix(episodes=self.episodes)

    def inline(self, todo: Iterator[int]) -> None:
        """One episode after another in this process (workers=1: no spawn cost, easy to debug)."""
        for index in todo:
            if not self.wanted():
                return
            self.finished(_episode_job(*self.args(index)))

    def pool(self, todo: Iterator[int]) -> None:
        """``plan.workers`` spawned processes, each writing its own episodes.

        A frame target may overshoot by up to ``workers - 1`` episodes: those already running when
        the target is reached are finished and kept.
        """
        sources.check_unchanged()
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(self.plan.workers, mp_context=context, initializer=_init_worker) as pool:
            running: set[Future] = set()
            while True:
                while len(running) < self.plan.workers and self.wanted():
                    index = next(todo, None)
                    if index is None:
                        break
                    running.add(pool.submit(_episode_job, *self.args(index)))
                if not running:
                    return
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    self.finished(future.result())


def _progress(plan: Plan, done_frames: int, done_episodes: int, enabled: bool) -> Any:
    """A tqdm bar counting frames (its rate is the frames/s), with the episode count beside it."""
    from tqdm.auto import tqdm

    total = plan.shard_frame_target()
    return tqdm(
        total=total,
        initial=done_frames,
        unit="frame",
        desc=f"generate shard {plan.shard}/{plan.num_shards}",
        disable=not enabled,
        postfix={"episodes": done_episodes},
        dynamic_ncols=True,
    )


def generate(
    root: str | Path,
    sim_cfg: Mapping[str, Any],
    plan: Plan,
    annotators: Mapping[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Generates (or resumes) a dataset at ``root`` until ``plan``'s target is met; returns the card.

    Args:
        root: dataset folder (created if missing).
        sim_cfg: the simulator config (``conf/sim/*.yaml``), recorded in the card.
        plan: targets, seeds, workers and shard.
        annotators: ``{name: kwargs}`` of ANNOTATORS entries (``None`` = primitives only).
        progress: show a progress bar with frames/s.

    Raises:
        DatasetError: if ``root`` holds a dataset made with another sim config, seed or annotators.
    """
    root = Path(root)
    _init_worker()
    sim_cfg, annotators = resolve_sim_config(to_plain(sim_cfg)), to_plain(annotators)
    build_annotators(annotators)  # unknown annotator names fail here, before any simulation
    store.create_store(
        root,
        {
            "sim": sim_cfg,
            "base_seed": plan.base_seed,
            "annotators": annotators,
            "max_frames": plan.max_frames,
            "frame_rate_hz": sim_cfg["record_hz"],
            "noise": sim_cfg["noise"],
            "generator": {"package": "mtlfd", "version": GENERATOR_VERSION, "expert": sim_cfg["expert"]},
        },
    )
    store.update_card(root, finished=False)
    store.discard_partials(root, plan.shard, plan.num_shards)
    done = {i: p for i, p in store.complete_episodes(root).items() if i % plan.num_shards == plan.shard}
    done_frames = sum(store.DemoStore(root).lengths()[i] for i in done) if done else 0
    run = _Run(root, sim_cfg, plan, annotators, done_frames, len(done))
    todo = (i for i in plan.indices() if i not in done)
    with _progress(plan, done_frames, len(done), progress) as run.bar:
        (run.inline if plan.workers == 1 else run.pool)(todo)
    store.refresh_card(root)
    # "finished" tells ensure_dataset the target was reached; a sharded run cannot know the others'.
    return store.update_card(root, finished=plan.num_shards == 1)


def plan_from_cfg(cfg: Mapping[str, Any]) -> Plan:
    """A :class:`Plan` from a ``generate:`` config mapping (unknown keys are an error)."""
    fields = set(Plan.__dataclass_fields__)
    unknown = sorted(set(cfg) - fields - {"annotators"})
    if unknown:
        raise ValueError(f"unknown generate settings {unknown}; valid: {', '.join(sorted(fields))}")
    return Plan(**{k: v for k, v in cfg.items() if k in fields})


def ensure_dataset(data_cfg: Mapping[str, Any], sim_cfg: Mapping[str, Any], progress: bool = True) -> Path:
    """Returns ``data_cfg.path``, generating it first (``data_cfg.generate``) unless it is finished.

    ``train.py`` calls this, so a fresh clone trains without a separate generation step. A dataset
    whose card says ``finished`` is used as it is; a missing or half-made one is generated / resumed.
    """
    root = Path(data_cfg["path"])
    try:
        if store.read_card(root).get("finished") and store.complete_episodes(root):
            return root
    except store.DatasetError:
        pass
    gen = dict(to_plain(data_cfg.get("generate") or {}))
    generate(root, sim_cfg, plan_from_cfg(gen), gen.get("annotators"), progress=progress)
    return root
