"""DAgger's data: the aggregate dataset, its fixed validation set, and on-policy rollouts written into it.

Layout of a DAgger run folder::

    RUN/data/    the aggregate: iteration 0's demonstrations (linked, not copied) + every rollout
    RUN/val/     the demonstrations' last episodes (~``val_fraction`` of the frames), linked: one
                 fixed validation set, so val/control_mse is comparable across iterations

Both are ordinary datasets (card, ``episodes/ep_*``), so ``mtlfd-dataset info RUN/data`` covers
every source. Rollout episode ``j`` of iteration ``k`` is stored as index ``k * INDEX_STRIDE + j``
with seed ``seed_base + k * INDEX_STRIDE + j``; its attributes say ``source: dagger``, the iteration,
beta, the hash of the checkpoint that drove, how often the expert took over and the traffic it drove
in. Besides the schema's arrays a rollout holds :data:`POLICY_CONTROLS`, the policy's proposal at
every frame. Episodes are written atomically by :func:`mtlfd.data.store.write_episode`, so a killed
collection keeps every finished rollout and a rerun writes only the missing ones.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd import sources
from mtlfd.data import store

#: Episode indices of iteration k start at k * INDEX_STRIDE (iteration 0 keeps the demonstrations').
INDEX_STRIDE: int = 10_000
#: Card keys copied from the demonstrations' card: the aggregate is "made like" them.
_IDENTITY = ("sim", "base_seed", "annotators", "max_frames", "frame_rate_hz", "noise", "generator")
#: The extra array of a rollout episode: the policy's proposed (T, 3) steer/throttle/brake at every
#: frame, whoever drove (``executed`` holds it only where the policy drove). Not in ``schema.ARRAYS``:
#: the demonstrations have no policy; :func:`mtlfd.data.store.write_episode` stores extra arrays as is.
POLICY_CONTROLS: str = "policy_controls"

log = logging.getLogger(__name__)


def checkpoint_hash(path: str | Path) -> str:
    """The first 12 hex digits of the checkpoint file's SHA-256: which weights drove a rollout."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:12]


def _link_dataset(target: Path, source_card: Mapping[str, Any], episodes: Mapping[int, Path]) -> None:
    """Makes ``target`` a dataset made like ``source_card`` whose ``episodes`` are symlinks (idempotent)."""
    store.create_store(target, {k: source_card[k] for k in _IDENTITY if k in source_card})
    for folder in episodes.values():
        link = target / store.EPISODES / folder.name
        if not link.exists():
            tmp = link.with_name(f".{link.name}.{os.getpid()}")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(folder.resolve(), target_is_directory=True)
            os.replace(tmp, link)  # atomic: a kill never leaves half a link


def prepare(run: str | Path, demos: str | Path, val_fraction: float) -> tuple[Path, Path]:
    """Creates (or reopens) ``RUN/data`` and ``RUN/val`` from the demonstration dataset ``demos``.

    The last whole episodes covering at least ``val_fraction`` of the frames (at least one, never all)
    become the validation set; the others seed the aggregate.

    Returns:
        ``(data_dir, val_dir)``.

    Raises:
        DatasetError: if ``demos`` is not a readable dataset.
        ValueError: if it has fewer than two episodes (nothing left to train on after the split).
    """
    run, source = Path(run), store.DemoStore(demos)
    lengths = source.lengths()
    if len(lengths) < 2:
        raise ValueError(f"{demos} has {len(lengths)} episode(s); DAgger needs >= 2 (training + validation)")
    indices, total = list(lengths), sum(lengths.values())
    held, n_val = 0, 0
    while n_val < len(indices) - 1 and (n_val == 0 or held < val_fraction * total):
        n_val += 1
        held += lengths[indices[-n_val]]
    val_ids = set(indices[-n_val:])
    data_dir, val_dir = run / "data", run / "val"
    _link_dataset(data_dir, source.card, {i: p for i, p in source.episodes.items() if i not in val_ids})
    _link_dataset(val_dir, source.card, {i: p for i, p in source.episodes.items() if i in val_ids})
    for folder in (data_dir, val_dir):
        store.refresh_card(folder)
        store.update_card(folder, finished=True)
    return data_dir, val_dir


@dataclass(frozen=True)
class TrafficCell:
    """The traffic of one of the suite's traffic cells in its training town (``dagger.traffic_share``).

    Attributes:
        tier: the traffic tier's name (``regular``, ``paper``, ...).
        n_vehicles: NPC vehicles the tier puts there.
        n_pedestrians: pedestrians the tier puts there.
    """

    tier: str
    n_vehicles: int
    n_pedestrians: int

    def sim(self, base: Mapping[str, Any]) -> dict[str, Any]:
        """``base`` (the demonstrations' sim config) with this cell's traffic."""
        return {**base, "n_vehicles": self.n_vehicles, "n_pedestrians": self.n_pedestrians}


def traffic_cells(rows: Sequence[Mapping[str, Any]]) -> tuple[TrafficCell, ...]:
    """The traffic cells of a suite: its tiers that put any agent in its first town (the training layout).

    Args:
        rows: the suite's resolved traffic (:attr:`mtlfd.eval.suites.Suite.traffic`: per town and tier
            ``town``, ``traffic``, ``n_vehicles``, ``n_pedestrians``; a count is ``None`` where neither
            the tier nor the sim config sets it, so the simulator's default holds).
    """
    from mtlfd.sim.config import SimConfig

    def count(row: Mapping[str, Any], key: str) -> int:
        return int(getattr(SimConfig, key) if row[key] is None else row[key])

    if not rows:  # a suite built without mtlfd.eval.suites.build_suite resolves no traffic
        return ()
    cells = [
        TrafficCell(str(r["traffic"]), count(r, "n_vehicles"), count(r, "n_pedestrians"))
        for r in rows
        if r["town"] == rows[0]["town"]
    ]
    return tuple(c for c in cells if c.n_vehicles or c.n_pedestrians)


@dataclass(frozen=True)
class RolloutPlan:
    """The rollouts of one DAgger iteration.

    Attributes:
        iteration: k >= 1.
        beta: probability that a frame executes the expert's action.
        episodes: rollouts to record.
        checkpoint: the policy that drives.
        seed_base: rollout seeds are ``seed_base + index`` (kept apart from demonstration seeds).
        max_frames: cap on frames per rollout.
        safety: ``Safety`` settings as a mapping (``None``: no takeovers).
        drop_before_collision_s: seconds of a collision rollout's last frames left out (``None``: none).
        traffic: the traffic cells that the first ``traffic_episodes`` rollouts take in turn.
        traffic_episodes: how many of the rollouts drive in ``traffic``; the rest in the
            demonstrations' traffic.
    """

    iteration: int
    beta: float
    episodes: int
    checkpoint: str
    seed_base: int
    max_frames: int | None
    safety: Mapping[str, Any] | None
    drop_before_collision_s: float | None = None
    traffic: tuple[TrafficCell, ...] = ()
    traffic_episodes: int = 0

    def __post_init__(self) -> None:
        if self.traffic_episodes and not self.traffic:
            raise ValueError(f"{self.traffic_episodes} traffic rollouts need at least one traffic cell")

    def indices(self) -> list[int]:
        """The dataset indices of this iteration's rollouts."""
        return [self.iteration * INDEX_STRIDE + j for j in range(self.episodes)]

    def traffic_of(self, index: int) -> TrafficCell | None:
        """The traffic cell rollout ``index`` drives in; ``None``: the demonstrations' traffic."""
        j = index - self.iteration * INDEX_STRIDE
        return self.traffic[j % len(self.traffic)] if j < self.traffic_episodes else None


def iteration_episodes(root: str | Path, iteration: int) -> dict[int, Path]:
    """The complete episodes of ``iteration`` in the aggregate at ``root``."""
    lo, hi = iteration * INDEX_STRIDE, (iteration + 1) * INDEX_STRIDE
    return {i: p for i, p in store.complete_episodes(root).items() if lo <= i < hi}


class _Worker:
    """Per-process state: the policy, built once per worker from the checkpoint."""

    policy: Any = None


def _init_worker(checkpoint: str) -> None:
    import torch

    from mtlfd.data.generate import _init_worker as init_sim

    torch.set_num_threads(1)
    init_sim()
    from mtlfd.eval.policy import Policy

    _Worker.policy = Policy.from_checkpoint(checkpoint)


def record_rollout(
    root: str,
    sim_cfg: Mapping[str, Any],
    annotators: Mapping[str, Any] | None,
    plan: RolloutPlan,
    index: int,
    digest: str,
) -> int:
    """Drives rollout ``index`` with the worker's policy, labels it with the expert and writes it.

    With ``plan.drop_before_collision_s`` set, a rollout that ends in a collision is written without
    its last ``round(drop_before_collision_s * sim.record_hz)`` frames (its attribute
    ``dropped_before_collision`` says how many; 0 for other rollouts). A rollout that would keep no
    frame is not written at all, so a resumed collection records it again (with the same result).

    Returns:
        Its frame count as written (0: not written).
    """
    from mtlfd.dagger.actor import MixingActor, Safety
    from mtlfd.data.generate import record_episode
    from mtlfd.sim.config import SimConfig

    if _Worker.policy is None:
        _init_worker(plan.checkpoint)
    seed = plan.seed_base + index
    traffic = plan.traffic_of(index)
    sim = sim_cfg if traffic is None else traffic.sim(sim_cfg)
    safety = Safety(**plan.safety) if plan.safety is not None else None
    actor = MixingActor(_Worker.policy, plan.beta, safety, rng_seed=plan.iteration)
    arrays, attrs = record_episode(sim, seed, plan.max_frames, annotators, actor=actor)
    arrays[POLICY_CONTROLS] = np.stack(actor.proposals)
    attrs.update(
        source="dagger",
        iteration=plan.iteration,
        beta=plan.beta,
        checkpoint_sha256=digest,
        index=index,
        traffic=None if traffic is None else asdict(traffic),
        **actor.stats,
    )
    if plan.drop_before_collision_s is not None:
        collided = attrs["done_reason"] == "collision"
        frames = (
            round(plan.drop_before_collision_s * SimConfig.from_mapping(sim).record_hz) if collided else 0
        )
        arrays, attrs = drop_last(arrays, attrs, frames)
    if len(arrays["speed"]) == 0:
        log.info("rollout %d (seed %d) left no frame before its collision; not written", index, seed)
        return 0
    store.write_episode(root, index, arrays, attrs)
    return len(arrays["speed"])


def drop_last(
    arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any], frames: int
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The episode without its last ``frames`` frames (all of them if it is shorter).

    The attributes record ``dropped_before_collision`` and count the kept frames only:
    ``policy_frames``, ``expert_frames`` and ``noise_fraction`` (takeovers stay as they happened).
    """
    total = len(arrays["speed"])
    keep = max(total - frames, 0)
    kept = {key: value[:keep] for key, value in arrays.items()}
    policy = int(np.count_nonzero(kept["noise"]))
    counts = {
        "dropped_before_collision": total - keep,
        "policy_frames": policy,
        "expert_frames": keep - policy,
        "noise_fraction": policy / keep if keep else 0.0,
    }
    return kept, {**attrs, **counts}


def collect(root: str | Path, plan: RolloutPlan, workers: int = 1, progress: bool = True) -> dict[str, int]:
    """Records the missing rollouts of ``plan`` into the aggregate at ``root`` (resumable).

    Args:
        root: the aggregate dataset (``RUN/data``).
        plan: what to record.
        workers: parallel simulator + policy processes.
        progress: show a progress bar (episodes).

    Returns:
        ``{"episodes": recorded now, "frames": recorded now}``.
    """
    from tqdm.auto import tqdm

    root = Path(root)
    card = store.read_card(root)
    sim_cfg, annotators = card["sim"], card.get("annotators")
    store.discard_partials(root)
    done = iteration_episodes(root, plan.iteration)
    todo = [i for i in plan.indices() if i not in done]
    digest = checkpoint_hash(plan.checkpoint)
    counts = {"episodes": 0, "frames": 0}
    bar = tqdm(
        total=plan.episodes,
        initial=plan.episodes - len(todo),
        unit="episode",
        desc=f"dagger rollouts k={plan.iteration} beta={plan.beta:g}",
        disable=not progress,
        dynamic_ncols=True,
    )

    def finished(frames: int) -> None:
        counts["episodes"] += 1
        counts["frames"] += frames
        bar.update(1)
        bar.set_postfix(frames=counts["frames"])

    with bar:
        if workers <= 1 or len(todo) <= 1:
            for index in todo:
                finished(record_rollout(str(root), sim_cfg, annotators, plan, index, digest))
        else:
            for frames in _pool(str(root), sim_cfg, annotators, plan, todo, digest, workers):
                finished(frames)
    store.refresh_card(root)
    return counts


def _pool(
    root: str,
    sim_cfg: Mapping[str, Any],
    annotators: Mapping[str, Any] | None,
    plan: RolloutPlan,
    todo: list[int],
    digest: str,
    workers: int,
) -> Iterator[int]:
    """Runs the rollouts in ``workers`` forkserver processes (torch imported once, as in evaluation)."""
    sources.check_unchanged()
    context = get_context("forkserver")
    context.set_forkserver_preload(["mtlfd.eval.policy", "mtlfd.sim.rollout"])
    with ProcessPoolExecutor(
        min(workers, len(todo)), mp_context=context, initializer=_init_worker, initargs=(plan.checkpoint,)
    ) as pool:
        pending = iter(todo)
        running: set[Future] = set()
        while True:
            while len(running) < workers and (index := next(pending, None)) is not None:
                running.add(pool.submit(record_rollout, root, sim_cfg, annotators, plan, index, digest))
            if not running:
                return
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()


def source_statistics(root: str | Path) -> list[dict[str, Any]]:
    """Episodes, frames and policy share per (source, iteration) of a dataset (demos: iteration 0)."""
    demos = store.DemoStore(root)
    rows: dict[tuple[str, int], dict[str, Any]] = {}
    for index in demos.episodes:
        attrs = demos.attrs(index)
        key = (str(attrs.get("source", "expert")), int(attrs.get("iteration", 0)))
        row = rows.setdefault(
            key,
            {"source": key[0], "iteration": key[1], "beta": attrs.get("beta", 1.0), "episodes": 0,
             "frames": 0, "policy_frames": 0, "takeovers": 0},
        )  # fmt: skip
        row["episodes"] += 1
        row["frames"] += int(attrs["frames"])
        row["policy_frames"] += int(attrs.get("policy_frames", 0))
        row["takeovers"] += int(attrs.get("takeovers", 0))
    return [rows[k] for k in sorted(rows, key=lambda k: (k[1], k[0]))]


def policy_fraction(rows: list[Mapping[str, Any]]) -> float:
    """Share of frames in ``rows`` on which the policy, not the expert, was driving."""
    frames = sum(r["frames"] for r in rows)
    return float(np.divide(sum(r["policy_frames"] for r in rows), max(frames, 1)))
