"""Closed-loop evaluation as a library call: drive a policy on a benchmark suite, score it, write results.

:func:`evaluate` is what ``mtlfd-evaluate`` runs (the CLI adds Hydra, plugin loading and the printed
table) and what the DAgger loop calls to score each iteration, so both read the same config keys and
write the same files. :func:`training_data_spec` and :func:`with_training_camera` put the env on the
camera a checkpoint or export was trained with.

Results go to ``out_dir`` as ``closed_loop.json`` + ``closed_loop.md``; when the checkpoint lies in a
training run folder (``<run>/checkpoints/*.ckpt``) a copy goes next to that run's metrics, where
``mtlfd-report`` finds it (``closed_loop_<mode>.json`` under ``intervention=gt|shuffle|zero``).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from mtlfd.data.spec import DataSpec
from mtlfd.plain import to_plain

#: The keys evaluation reads (the rest, e.g. ``paths`` and ``hydra``, is never resolved here).
KEYS = ("suite", "sim", "policy", "checkpoint", "export", "expert", "workers", "device", "precision", "video",
        "video_episodes", "video_format", "progress", "out_dir", "camera_from_checkpoint",
        "intervention")  # fmt: skip


def _plain(cfg: Mapping[str, Any] | DictConfig) -> dict[str, Any]:
    """The :data:`KEYS` of ``cfg`` as plain, resolved values (the rest, e.g. ``hydra``, is never read)."""
    return {key: to_plain(cfg[key]) for key in KEYS if key in cfg}


def policy_spec(cfg: Mapping[str, Any]) -> Any:
    """The :class:`~mtlfd.eval.runner.PolicySpec` that ``policy`` / ``checkpoint`` / ``export`` name
    (not yet built)."""
    from mtlfd.eval.runner import PolicySpec

    if cfg.get("checkpoint") and cfg.get("export"):
        raise ValueError("set checkpoint=PATH or export=PATH, not both")
    if cfg.get("export"):
        return PolicySpec("export", export=str(cfg["export"]), device=cfg["device"])
    if cfg.get("checkpoint"):
        return PolicySpec(
            "checkpoint",
            str(cfg["checkpoint"]),
            device=cfg["device"],
            precision=str(cfg["precision"]),
            intervention=str(cfg.get("intervention") or "none"),
        )
    if (cfg.get("intervention") or "none") != "none":
        raise ValueError(
            f"intervention={cfg['intervention']} feeds a network's control path: set checkpoint=PATH"
        )
    if cfg.get("policy", "expert") != "expert":
        raise ValueError(
            f"policy must be 'expert' or set checkpoint=PATH / export=PATH, got policy={cfg['policy']!r}"
        )
    # the sim config's expert when none is named, so the results name the expert that drove
    return PolicySpec("expert", expert=cfg.get("expert") or (cfg.get("sim") or {}).get("expert"))


def training_data_spec(policy: Any) -> DataSpec:
    """What a checkpoint or export :class:`~mtlfd.eval.runner.PolicySpec` was trained on (history,
    frame size, camera, labels), read without building the network."""
    from mtlfd.eval.policy import load_checkpoint, policy_runtime

    if policy.kind == "export":
        return policy_runtime("export").read_data_spec(policy.export)
    return DataSpec.from_dict(load_checkpoint(policy.checkpoint)["hyper_parameters"].get("data_spec"))


def with_training_camera(sim: Mapping[str, Any], spec: DataSpec) -> dict[str, Any]:
    """``sim`` with its front camera replaced by the one the policy's training data was recorded with.

    A policy only makes sense with the camera it learned from (size and field of view), so by default
    the evaluation drives with that camera rather than failing on a mismatch
    (``camera_from_checkpoint=false`` keeps the sim config's camera, and the policy's check then says so).

    Args:
        sim: the sim config.
        spec: what the policy was trained on (:func:`training_data_spec`).
    """
    camera = dict(spec.camera)
    camera.update({k: v for k, v in (("width", spec.width), ("height", spec.height)) if v is not None})
    if not camera:
        return dict(sim)
    sensors = dict(sim.get("sensors") or {})
    sensors["rgb"] = {**dict(sensors.get("rgb") or {}), **camera}
    return {**sim, "sensors": sensors}


def evaluate(cfg: Mapping[str, Any] | DictConfig) -> dict[str, Any]:
    """Builds the suite, checks the policy against the env, drives every episode and writes results.

    Every check (unknown suite, missing or incompatible checkpoint, bad worker count) runs before the
    first episode.

    Returns:
        The results dict of :func:`mtlfd.eval.runner.run_suite` plus ``paths`` (json, md, videos).
    """
    from mtlfd.eval import simlink
    from mtlfd.eval.runner import run_suite, write_results
    from mtlfd.registries import SUITES

    plain = _plain(cfg)
    spec = policy_spec(plain)
    if spec.kind == "expert" and not plain.get("video"):
        # the expert reads the privileged world, never the camera: skip rendering (several x faster)
        plain["sim"] = {**plain["sim"], "render": False}
    if spec.kind != "expert" and plain.get("camera_from_checkpoint", True):
        plain["sim"] = with_training_camera(plain["sim"], training_data_spec(spec))
    suite = SUITES.build(plain["suite"], sim=plain["sim"])
    if int(plain["workers"]) < 1:
        raise ValueError(f"workers must be >= 1, got {plain['workers']}")
    simlink.preflight(spec, suite)
    out = Path(plain["out_dir"])
    videos: list[Path] = []

    def save_video(result: Any) -> None:
        videos.extend(simlink.save_video(result, out / "videos", plain["video_format"]))

    results = run_suite(
        suite,
        spec,
        workers=int(plain["workers"]),
        video_episodes=int(plain["video_episodes"]) if plain.get("video") else 0,
        progress=bool(plain.get("progress", True)),
        on_result=save_video if plain.get("video") else None,
    )
    js, md = write_results(results, out)
    paths = {"json": js, "markdown": md, "videos": videos}
    run_dir = _training_run_dir(spec.checkpoint)
    if run_dir is not None:
        copy = run_dir / run_copy_name(spec.intervention)
        if covers(results, copy):
            shutil.copy(js, copy)
            paths["run_copy"] = copy
        else:
            print(f"kept {copy}: it scores episodes this evaluation did not drive (results: {js})")
    return {**results, "paths": paths}


def covers(results: Mapping[str, Any], previous: Path) -> bool:
    """Whether ``results`` may replace the run copy ``previous``: there is none, or ``results`` drove
    every episode it scored (a video of one episode does not replace a whole suite's score)."""
    if not previous.is_file():
        return True
    try:
        before = {row["id"] for row in json.loads(previous.read_text())["episodes"]}
    except (OSError, ValueError, KeyError, TypeError):
        return True  # unreadable: replace it
    return before <= {row["id"] for row in results["episodes"]}


def run_copy_name(intervention: str) -> str:
    """The name of the results' copy in the training run folder: ``closed_loop.json``, or
    ``closed_loop_<mode>.json`` under an intervention (so it never replaces the plain score)."""
    return "closed_loop.json" if intervention == "none" else f"closed_loop_{intervention}.json"


def _training_run_dir(checkpoint: str | None) -> Path | None:
    """The training run folder of ``<run>/checkpoints/x.ckpt`` (it has ``.hydra/``), else None."""
    if not checkpoint:
        return None
    run = Path(checkpoint).resolve().parent.parent
    return run if (run / ".hydra").is_dir() else None
