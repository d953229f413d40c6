"""The DAgger loop: train, drive, let the expert label what the policy saw, aggregate, repeat.

Iteration 0 is behaviour cloning on the demonstrations (expert driving with DART noise). Iteration
``k >= 1`` rolls out iteration ``k-1``'s policy with ``beta[k]`` (see :mod:`mtlfd.dagger.actor`),
records every visited frame with the expert's clean action as its label into the aggregate, then
trains on the aggregate (fine-tuning iteration ``k-1``'s weights, or from scratch) and evaluates the
new policy closed-loop on the suite. After the last iteration the run ships one checkpoint as
``RUN/policy.ckpt``: the last iteration's, or with ``dagger.select`` the one that drives best on the
selection suites (:mod:`mtlfd.dagger.select`), and scores it on the suite.

Four options, all off by default, run DAgger as Learning by Cheating does (Chen et al., 2019;
``docs/dagger.md``, "LBC-style options"): LBC's beta schedule (``dagger.beta: lbc``,
:func:`lbc_beta`), collision tails left out of the aggregate (``dagger.drop_before_collision_s``),
sampling by policy-expert control disagreement (``dagger.disagreement_weight``,
:mod:`mtlfd.dagger.weights`) and a share of the rollouts driven in the suite's traffic
(``dagger.traffic_share``).

Every phase leaves its result on disk and is skipped when its result is there, so a killed run
continues where it stopped when the same command is run again on the same run folder:

* rollouts: finished episodes are kept, the missing ones are recorded (atomic episode writes);
* training: resumes from the iteration's ``last.ckpt`` (``ckpt_path=last``); done when ``summary.json``
  is written;
* evaluation and selection scores: done when their ``closed_loop.json`` is written.

The run folder holds ``iterations.csv`` / ``iterations.md`` / ``iterations.png`` (frames added, val
control MSE, closed-loop success and route completion per iteration), refreshed after every phase.
"""

from __future__ import annotations

import copy
import functools
import json
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from mtlfd.dagger import collect
from mtlfd.dagger import select as selection
from mtlfd.dagger.actor import Safety
from mtlfd.data.sampling import DISAGREEMENT

log = logging.getLogger(__name__)

#: Training modes: continue from the previous iteration's weights, or start over on the aggregate.
MODES: tuple[str, ...] = ("finetune", "retrain")
#: Which checkpoint of an iteration drives the next rollouts and is evaluated.
DRIVE_CHECKPOINTS: tuple[str, ...] = ("last", "best")
#: ``dagger.beta: lbc``: Learning by Cheating's schedule (:func:`lbc_beta`), for ``dagger.iterations``.
LBC_SCHEDULE: str = "lbc"
#: Settings read by :meth:`DaggerConfig.from_mapping` that are not kept (``iterations`` sizes the
#: ``lbc`` schedule, which then is ``beta``).
_INPUT_ONLY: frozenset[str] = frozenset({"iterations"})


def lbc_beta(iterations: int, decay: float = 0.95) -> tuple[float, ...]:
    """beta_k of Learning by Cheating's DAgger (Chen et al., 2019) for a run of ``iterations``.

    The schedule asked for is ``0.5 + 0.5 * (1 - 0.95**k)``. LBC's code
    (``training/train_image_phase2.py``, ``get_control``) computes exactly that, per rollout
    ``episode``, as the probability that a frame executes the *image policy's* control, the privileged
    teacher's otherwise (its docstring: "lim P(control=agent_control|episode) = 1"). Our beta is the
    *expert's* share, so the formula is taken as LBC uses it, the policy's share:
    beta_k = 1 - (0.5 + 0.5 * (1 - 0.95**k)) = 0.5 * 0.95**k, which falls from 0.475 at k = 1 towards
    0. Read as the expert's share, the formula would give the wheel back to the expert each
    iteration (beta -> 1), the reverse of both LBC and DAgger. Iteration 0 stays 1 (the
    demonstrations). LBC counts its rollouts from ``episode`` 0 (a policy share of 0.5); here ``k``
    is the DAgger iteration, so the first rollouts (k = 1) have a policy share of 0.525. Like LBC's,
    the coin is flipped per frame (:class:`mtlfd.dagger.actor.MixingActor`).

    Args:
        iterations: the run's iterations, iteration 0 included (``len(beta)``).
        decay: LBC's ``beta`` argument of ``get_control`` (0.95).

    Returns:
        ``iterations`` values, the first 1.0.
    """
    policy_share = [0.5 + 0.5 * (1.0 - decay**k) for k in range(1, iterations)]
    return (1.0, *(1.0 - p for p in policy_share))


def check_demo_camera(demos: str | Path, sim: Mapping[str, Any]) -> None:
    """Refuses demonstrations recorded with another camera than the one the rollouts will render.

    A finished dataset at ``data.path`` is used as it is, so a changed ``sim.sensors.rgb`` (e.g. the
    focus camera) would otherwise train on the old frames and then drive with the new ones.

    Raises:
        ValueError: the frame size, camera type or field of view differ, in one sentence.
    """
    from mtlfd.data.spec import DataSpec
    from mtlfd.data.store import DemoStore, read_card

    camera = dict(((sim.get("sensors") or {}).get("rgb")) or {})
    recorded_camera = dict(((read_card(demos).get("sim") or {}).get("sensors") or {}).get("rgb") or {})
    height, width = DemoStore(demos).image_shape()
    recorded = DataSpec(height=int(height), width=int(width), camera=recorded_camera)
    given = DataSpec.from_camera(camera)
    problem = recorded.mismatch(given, f"data.path {demos}", "sim.sensors.rgb", made="was recorded")
    if problem:
        raise ValueError(f"{problem}; point data.path at a new folder to record demonstrations with it")


@dataclass(frozen=True)
class DaggerConfig:
    """The ``dagger:`` settings, checked before any work.

    Attributes:
        beta: beta_k per iteration; ``beta[0]`` must be 1 (iteration 0 is the demonstrations), so the
            run has ``len(beta)`` iterations.
        steps: optimiser steps per iteration (one value for all, or one per iteration).
        episodes: rollouts recorded per iteration k >= 1.
        max_frames: cap on frames per rollout.
        seed_base: rollout seeds start here (apart from demonstration and evaluation seeds).
        mode: ``finetune`` or ``retrain``.
        drive: ``last`` or ``best``: the checkpoint that drives and is scored.
        workers: parallel rollout / evaluation processes.
        safety: takeover rules (``None`` = the policy drives until the env ends the episode).
        evaluate: score every iteration closed-loop on the suite (else only the shipped one).
        start: a trained checkpoint used as iteration 0's policy instead of training one.
        select: which iteration to ship (``None``: the last; see :mod:`mtlfd.dagger.select`).
        drop_before_collision_s: in a rollout that ends in a collision, the frames of its last that
            many seconds are not added to the aggregate (LBC drops them: no expert label recovers
            from them); ``None`` keeps every frame.
        disagreement_weight: ``w``: a rollout frame is drawn for training with weight
            ``1 + w * d``, ``d`` the largest ``|policy - expert|`` over the controls of
            ``disagreement_on`` (:mod:`mtlfd.dagger.weights`); ``None``: no such weighting.
        disagreement_on: the controls whose disagreement counts (of ``names.CONTROLS``).
        traffic_share: the share of each iteration's rollouts driven in the traffic of the suite's
            traffic cells (:func:`mtlfd.dagger.collect.traffic_cells`); ``None``: every rollout drives
            in the demonstrations' traffic.
    """

    beta: tuple[float, ...]
    steps: tuple[int, ...]
    episodes: int
    max_frames: int | None
    seed_base: int
    mode: str
    drive: str
    workers: int
    safety: Safety | None
    evaluate: bool = True
    start: str | None = None
    select: selection.SelectConfig | None = None
    drop_before_collision_s: float | None = None
    disagreement_weight: float | None = None
    disagreement_on: tuple[str, ...] = ("brake",)
    traffic_share: float | None = None

    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any]) -> DaggerConfig:
        """Builds and checks the config.

        Raises:
            ValueError: one sentence naming the key, the value and what is allowed.
        """
        cfg = dict(cfg)
        known = set(cls.__dataclass_fields__) | _INPUT_ONLY
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ValueError(f"unknown dagger settings {unknown}; valid: {', '.join(sorted(known))}")
        beta = _beta(cfg["beta"], cfg.get("iterations"))
        steps = tuple(int(s) for s in _as_list(cfg["steps"]))
        if len(steps) == 1:
            steps = steps * len(beta)
        if len(steps) != len(beta) or any(s < 1 for s in steps):
            raise ValueError(
                f"dagger.steps={list(steps)} must be one value >= 1 or one per iteration ({len(beta)})"
            )
        for key, allowed in (("mode", MODES), ("drive", DRIVE_CHECKPOINTS)):
            if cfg[key] not in allowed:
                raise ValueError(f"dagger.{key}={cfg[key]!r} is not one of {', '.join(allowed)}")
        for key in ("episodes", "workers"):
            if int(cfg[key]) < 1:
                raise ValueError(f"dagger.{key} must be >= 1, got {cfg[key]}")
        if cfg.get("max_frames") is not None and int(cfg["max_frames"]) < 1:
            raise ValueError(f"dagger.max_frames must be >= 1 or null, got {cfg['max_frames']}")
        safety = cfg.get("safety")
        start = cfg.get("start")
        if start and not Path(start).is_file():
            raise FileNotFoundError(f"dagger.start={start} does not exist; pass a .ckpt file or null")
        return cls(
            beta=beta,
            steps=steps,
            episodes=int(cfg["episodes"]),
            max_frames=None if cfg.get("max_frames") is None else int(cfg["max_frames"]),
            seed_base=int(cfg["seed_base"]),
            mode=str(cfg["mode"]),
            drive=str(cfg["drive"]),
            workers=int(cfg["workers"]),
            safety=None if safety is None else Safety(**dict(safety)),
            evaluate=bool(cfg.get("evaluate", True)),
            start=str(start) if start else None,
            select=selection.SelectConfig.from_mapping(cfg.get("select"), len(beta)),
            drop_before_collision_s=_optional_number(
                cfg, "drop_before_collision_s", ">= 0", lambda v: v >= 0
            ),
            disagreement_weight=_optional_number(cfg, "disagreement_weight", "> 0", lambda v: v > 0),
            disagreement_on=_disagreement_on(cfg.get("disagreement_on", ["brake"])),
            traffic_share=_optional_number(cfg, "traffic_share", "in [0, 1]", lambda v: 0 <= v <= 1),
        )


def _disagreement_on(value: Any) -> tuple[str, ...]:
    """``dagger.disagreement_on`` as a tuple of control names, checked."""
    from mtlfd.dagger.weights import control_columns

    controls = tuple(str(c) for c in _as_list(value))
    control_columns(controls)
    return controls


def _beta(value: Any, iterations: Any) -> tuple[float, ...]:
    """``dagger.beta`` as one value per iteration: a list (or one value) as given, or ``lbc``
    expanded to ``dagger.iterations`` values.

    Raises:
        ValueError: one sentence naming the key, the value and what is allowed.
    """
    if isinstance(value, str):
        if value != LBC_SCHEDULE:
            raise ValueError(f"dagger.beta={value!r} must be a list of values in [0, 1] or '{LBC_SCHEDULE}'")
        if iterations is None or int(iterations) < 1:
            raise ValueError(
                f"dagger.beta={LBC_SCHEDULE} needs dagger.iterations >= 1 (iteration 0 included), "
                f"got {iterations}"
            )
        return lbc_beta(int(iterations))
    beta = tuple(float(b) for b in _as_list(value))
    if not beta or any(not 0.0 <= b <= 1.0 for b in beta):
        raise ValueError(f"dagger.beta={list(beta)} must be a non-empty list of values in [0, 1]")
    if beta[0] != 1.0:
        raise ValueError(f"dagger.beta[0]={beta[0]} must be 1.0: iteration 0 is the expert's demonstrations")
    if iterations is not None and int(iterations) != len(beta):
        raise ValueError(
            f"dagger.iterations={iterations} disagrees with the {len(beta)} values of dagger.beta; "
            f"set it to null or use dagger.beta={LBC_SCHEDULE}"
        )
    return beta


def _optional_number(
    cfg: Mapping[str, Any], key: str, allowed: str, ok: Callable[[float], bool]
) -> float | None:
    """``dagger.<key>`` as a float, ``None`` when unset or null.

    Raises:
        ValueError: ``dagger.<key> must be <allowed> or null, got <value>`` (also for NaN and non-numbers).
    """
    value = cfg.get(key)
    if value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and ok(number)):
        raise ValueError(f"dagger.{key} must be {allowed} or null, got {value}")
    return number


def _as_list(value: Any) -> list[Any]:
    """A scalar setting as a one-element list (``dagger.steps=600``), a list as it is."""
    return list(value) if isinstance(value, list | tuple) else [value]


def traffic_share_cells(share: float | None, suite: Any) -> tuple[collect.TrafficCell, ...]:
    """The cells of ``suite`` that ``dagger.traffic_share`` rollouts drive in, checked before any work.

    Raises:
        ValueError: a share is set but the suite drives no traffic in its training town.
    """
    cells = collect.traffic_cells(suite.traffic)
    if share is not None and not cells:
        raise ValueError(
            f"dagger.traffic_share={share} needs a suite cell with traffic, but "
            f"suite '{suite.name}' drives none in its training town"
        )
    return cells


class DaggerRun:
    """One DAgger run in a folder (see the module docstring for what lies where).

    Args:
        cfg: the composed ``conf/dagger.yaml`` (a train config plus ``dagger`` and ``suite``).
        run_dir: the run folder; rerunning on the same folder resumes.
        progress: show progress bars.
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path, progress: bool = True) -> None:
        self.cfg = cfg
        self.run = Path(run_dir)
        self.progress = progress
        self.settings = DaggerConfig.from_mapping(OmegaConf.to_container(cfg.dagger, resolve=True))
        self.rows: list[dict[str, Any]] = []
        self.traffic = () if self.settings.traffic_share is None else self._traffic_cells()

    def _traffic_cells(self) -> tuple[collect.TrafficCell, ...]:
        """The suite's traffic cells that ``dagger.traffic_share`` drives in (:func:`traffic_share_cells`)."""
        from mtlfd.registries import SUITES

        suite = SUITES.build(
            OmegaConf.to_container(self.cfg.suite, resolve=True),
            sim=OmegaConf.to_container(self.cfg.sim, resolve=True),
        )
        return traffic_share_cells(self.settings.traffic_share, suite)

    # ---- paths ------------------------------------------------------------------------------------
    def iteration_dir(self, k: int) -> Path:
        """``RUN/iter_<k>``."""
        return self.run / f"iter_{k}"

    def checkpoint(self, k: int) -> Path:
        """The checkpoint of iteration ``k`` that drives and is scored (``dagger.drive`` / ``start``)."""
        if k == 0 and self.settings.start:
            return Path(self.settings.start)
        return self.iteration_dir(k) / "train" / "checkpoints" / f"{self.settings.drive}.ckpt"

    # ---- phases -----------------------------------------------------------------------------------
    def prepare(self) -> tuple[Path, Path]:
        """Makes sure the demonstrations exist (generating them from ``data.generate``) and links them."""
        from mtlfd.data.generate import ensure_dataset

        data = OmegaConf.to_container(self.cfg.data, resolve=True)
        sim = OmegaConf.to_container(self.cfg.sim, resolve=True)
        demos = ensure_dataset(data, sim, progress=self.progress) if data.get("generate") else data["path"]
        check_demo_camera(demos, sim)
        return collect.prepare(self.run, demos, float(data["val_fraction"]))

    def plan(self, k: int) -> collect.RolloutPlan:
        """What iteration ``k``'s rollouts are: iteration ``k-1``'s policy drives with ``beta[k]``; the
        first ``round(traffic_share * episodes)`` drive in the suite's traffic cells."""
        s = self.settings
        return collect.RolloutPlan(
            iteration=k,
            beta=s.beta[k],
            episodes=s.episodes,
            checkpoint=str(self.checkpoint(k - 1)),
            seed_base=s.seed_base,
            max_frames=s.max_frames,
            safety=None if s.safety is None else vars(s.safety),
            drop_before_collision_s=s.drop_before_collision_s,
            traffic=self.traffic,
            traffic_episodes=0 if s.traffic_share is None else math.floor(s.traffic_share * s.episodes + 0.5),
        )

    def rollouts(self, k: int, data_dir: Path) -> None:
        """Records iteration ``k``'s rollouts with iteration ``k-1``'s policy (skips finished ones)."""
        collect.collect(data_dir, self.plan(k), workers=self.settings.workers, progress=self.progress)

    def train_cfg(self, k: int, data_dir: Path, val_dir: Path) -> DictConfig:
        """The train config of iteration ``k``: the aggregate, the fixed validation set, its own folder
        (and from k = 1, with ``dagger.disagreement_weight``, the disagreement in ``data.sampling``)."""
        s = self.settings
        cfg = copy.deepcopy(self.cfg)
        OmegaConf.set_struct(cfg, False)
        for key in ("dagger", "suite"):  # not training settings (and they interpolate data.generate)
            cfg.pop(key, None)
        out = self.iteration_dir(k) / "train"
        cfg.paths.output_dir = str(out)
        cfg.data.path, cfg.data.val_path, cfg.data.generate = str(data_dir), str(val_dir), None
        if k > 0 and s.disagreement_weight is not None:  # iteration 0 has no rollouts to weigh
            cfg.data.sampling = {**(cfg.data.sampling or {}), DISAGREEMENT: s.disagreement_weight}
        cfg.trainer.max_steps = s.steps[k]
        cfg.trainer.val_check_interval = min(int(cfg.trainer.val_check_interval), s.steps[k])
        cfg.ckpt_path = "last"
        finetune = k > 0 and s.mode == "finetune"
        cfg.init_weights = str(self.checkpoint(k - 1)) if finetune else None
        cfg.seed = int(cfg.seed) + k
        return cfg

    def train(self, k: int, data_dir: Path, val_dir: Path) -> dict[str, Any]:
        """Trains iteration ``k`` (resuming a killed one); returns its ``summary.json``."""
        from mtlfd.dagger.weights import AggregateDataModule
        from mtlfd.training.train import train

        if k == 0 and self.settings.start:
            return {"last_checkpoint": self.settings.start}
        summary = self.iteration_dir(k) / "train" / "summary.json"
        if not summary.is_file():
            cfg = self.train_cfg(k, data_dir, val_dir)
            datamodule = None  # train() builds the stock one from cfg.data
            if DISAGREEMENT in (cfg.data.get("sampling") or {}):
                datamodule = AggregateDataModule.from_cfg(
                    OmegaConf.to_container(cfg.data, resolve=True),
                    disagreement_on=self.settings.disagreement_on,
                )
            train(cfg, datamodule=datamodule)
        return json.loads(summary.read_text())

    def evaluate(self, k: int | None) -> dict[str, Any]:
        """Scores iteration ``k``'s policy (``None``: the expert) on the suite (kept in closed_loop.json)."""
        suite = {
            "suite": OmegaConf.to_container(self.cfg.suite, resolve=True),
            "sim": OmegaConf.to_container(self.cfg.sim, resolve=True),
        }
        return self._closed_loop(k, suite, self.run / ("expert_eval" if k is None else f"iter_{k}/eval"))

    @functools.cached_property
    def selection_suites(self) -> dict[str, dict[str, Any]]:
        """The composed selection suites (name -> ``{"suite", "sim"}``; empty without ``dagger.select``)."""
        select = self.settings.select
        return {} if select is None else selection.compose_suites(select)

    def score_for_selection(self, k: int) -> selection.Candidate:
        """Scores iteration ``k`` on every selection suite (``RUN/iter_k/select/<name>/``), pooled."""
        results = [
            self._closed_loop(k, suite, self.iteration_dir(k) / "select" / name)
            for name, suite in self.selection_suites.items()
        ]
        return selection.score(k, results)

    def ship(self) -> int:
        """Picks the iteration to ship, copies its checkpoint to ``RUN/policy.ckpt`` and writes
        ``RUN/selected.json``; returns the iteration."""
        import shutil

        s, last = self.settings, len(self.settings.beta) - 1
        if s.select is None:
            chosen, candidates, rule = last, [], "the last iteration (dagger.select is null)"
        else:
            candidates = [self.score_for_selection(k) for k in s.select.candidates(last + 1)]
            chosen = selection.pick(candidates).iteration
            rule = (
                "the most successes on the selection suites "
                f"({', '.join(s.select.suites)}), then route completion, then the later iteration"
            )
        source, shipped = self.checkpoint(chosen), self.run / "policy.ckpt"
        partial = shipped.with_suffix(".ckpt.partial")
        shutil.copyfile(source, partial)
        partial.replace(shipped)  # atomic: a kill never leaves half a policy.ckpt
        record = selection.record(chosen, candidates, str(source), rule)
        (self.run / "selected.json").write_text(json.dumps(record, indent=2) + "\n")
        return chosen

    def _closed_loop(self, k: int | None, suite: Mapping[str, Any], out: Path) -> dict[str, Any]:
        """Scores iteration ``k``'s policy (``None``: the expert) on ``suite`` (``{"suite", "sim"}``)
        into ``out/closed_loop.json``, or reads it when it is there."""
        from mtlfd.eval.evaluate import evaluate

        result = out / "closed_loop.json"
        if not result.is_file():
            evaluate(
                {
                    **suite,
                    "policy": "expert",
                    "checkpoint": None if k is None else str(self.checkpoint(k)),
                    "expert": None,
                    "workers": self.settings.workers,
                    "device": "cpu",
                    "precision": "32",
                    "video": False,
                    "progress": self.progress,
                    "out_dir": str(out),
                    "camera_from_checkpoint": True,
                }
            )
        return json.loads(result.read_text())

    # ---- the loop ---------------------------------------------------------------------------------
    def __call__(self) -> list[dict[str, Any]]:
        """Runs (or resumes) every iteration; returns the per-iteration rows."""
        from mtlfd.dagger.report import write_table

        data_dir, val_dir = self.prepare()
        expert = self.evaluate(None)
        s, last = self.settings, len(self.settings.beta) - 1
        for k in range(last + 1):
            if k > 0:
                self.rollouts(k, data_dir)
            summary = self.train(k, data_dir, val_dir)
            if s.evaluate:
                self.evaluate(k)
            if s.select is not None and k >= s.select.first:
                self.score_for_selection(k)
            self.rows = self._rows(data_dir, k)
            write_table(self.rows, self.run, expert)
            log.info("dagger iteration %d done: %s", k, summary.get("last_checkpoint"))
        shipped = self.ship()
        self.evaluate(shipped)
        self.rows = self._rows(data_dir, last, shipped)
        write_table(self.rows, self.run, expert)
        log.info("dagger ships iteration %d: %s", shipped, self.run / "policy.ckpt")
        return self.rows

    def _found(self, upto: int, relative: str) -> dict[int, dict[str, Any]]:
        """``{k: parsed RUN/iter_k/<relative>}`` for the iterations up to ``upto`` where that file exists."""
        paths = {k: self.iteration_dir(k) / relative for k in range(upto + 1)}
        return {k: json.loads(p.read_text()) for k, p in paths.items() if p.is_file()}

    def _selection_scores(self, upto: int) -> dict[int, selection.Candidate]:
        """The pooled selection scores of the iterations up to ``upto`` whose every suite is scored."""
        if self.settings.select is None:
            return {}
        names = list(self.settings.select.suites)
        scores = {}
        for k in range(upto + 1):
            found = [self.iteration_dir(k) / "select" / name / "closed_loop.json" for name in names]
            if all(p.is_file() for p in found):
                scores[k] = selection.score(k, [json.loads(p.read_text()) for p in found])
        return scores

    def _rows(self, data_dir: Path, upto: int, shipped: int | None = None) -> list[dict[str, Any]]:
        """One row per iteration up to ``upto``: data added, training, selection and closed-loop scores,
        and whether it is the shipped iteration."""
        summaries, closed = (
            self._found(upto, "train/summary.json"),
            self._found(upto, "eval/closed_loop.json"),
        )
        sources = collect.source_statistics(data_dir)
        selected = self._selection_scores(upto)
        rows, total = [], 0
        for k in range(upto + 1):
            added = [r for r in sources if r["iteration"] == k]
            frames = sum(r["frames"] for r in added)
            total += frames
            row: dict[str, Any] = {
                "iteration": k,
                "beta": self.settings.beta[k],
                "episodes_added": sum(r["episodes"] for r in added),
                "frames_added": frames,
                "frames_total": total,
                "policy_fraction": collect.policy_fraction(added),
                "takeovers": sum(r["takeovers"] for r in added),
                "steps": 0 if (k == 0 and self.settings.start) else self.settings.steps[k],
                "val_control_mse": (summaries.get(k, {}).get("metrics") or {}).get("val/control_mse"),
                "selection_successes": selected[k].successes if k in selected else None,
                "selection_episodes": selected[k].episodes if k in selected else None,
                "shipped": k == shipped,
            }
            row.update(closed_scores(closed.get(k)))
            rows.append(row)
        return rows


def closed_scores(results: Mapping[str, Any] | None) -> dict[str, Any]:
    """Success (count, rate), route completion and driving score of a closed-loop result (NaN if none)."""
    if results is None:
        nan = math.nan
        return {"success": nan, "successes": 0, "episodes": 0, "route_completion": nan, "driving_score": nan}
    episodes = results["episodes"]
    n = len(episodes)
    wins = sum(int(bool(e["success"])) for e in episodes)
    return {
        "benchmark_version": results.get("benchmark_version", 1),
        "success": wins / n if n else math.nan,
        "successes": wins,
        "episodes": n,
        "route_completion": sum(float(e["route_completion"]) for e in episodes) / max(n, 1),
        "driving_score": sum(float(e["driving_score"]) for e in episodes) / max(n, 1),
    }
