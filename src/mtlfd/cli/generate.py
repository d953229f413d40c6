"""``mtlfd-generate``: expert demonstrations into a zarr dataset (Hydra, ``conf/generate.yaml``).

Resumable and shardable: rerun the same command after a crash, or launch ``-m shard=0,1,...`` with a
Hydra launcher (joblib locally, submitit on SLURM) so several processes or machines fill one folder.
Bad settings end with one sentence and exit code 2 before any episode is simulated
(:mod:`mtlfd.cli.errors`); plugins (e.g. annotators) are loaded in :func:`main` and in every job
and worker, never at import.
"""

from __future__ import annotations

from typing import Any

from mtlfd.cli.errors import checking, hydra_cli


def preflight(cfg: Any) -> tuple[Any, dict[str, Any]]:
    """Checks the plan, the sim config and the annotators; returns ``(plan, resolved sim config)``."""
    from omegaconf import OmegaConf

    from mtlfd.data.annotators import build_annotators
    from mtlfd.data.generate import Plan, resolve_sim_config

    with checking():
        plan = Plan(
            episodes=cfg.episodes,
            frames=cfg.frames,
            base_seed=cfg.base_seed,
            max_frames=cfg.max_frames,
            workers=cfg.workers,
            shard=cfg.shard,
            num_shards=cfg.num_shards,
        )
    with checking("sim"):
        sim = resolve_sim_config(OmegaConf.to_container(cfg.sim, resolve=True))
    with checking("annotators"):
        annotators = cfg.annotators
        build_annotators(OmegaConf.to_container(annotators, resolve=True) if annotators is not None else None)
    return plan, sim  # the target folder is checked by generate() before the first episode


def task(cfg: Any) -> None:
    """One Hydra job: preflight, then generate (or resume) and print the counts."""
    from mtlfd.data.generate import generate

    plan, _ = preflight(cfg)
    card = generate(cfg.path, cfg.sim, plan, cfg.annotators, progress=cfg.progress)
    print(f"{cfg.path}: {card['episodes']} episodes, {card['frames']} frames")


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-generate [overrides] [--debug]``)."""
    hydra_cli("mtlfd-generate", "generate", task, argv)


if __name__ == "__main__":
    main()
