"""``mtlfd-generate``: expert demonstrations into a zarr dataset (Hydra, ``conf/generate.yaml``).

Resumable and shardable: rerun the same command after a crash, or launch ``-m shard=0,1,...`` with a
Hydra launcher (joblib locally, submitit on SLURM) so several processes or machines fill one folder.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mtlfd.paths import config_dir
from mtlfd.plugins import load_plugins

load_plugins()  # plugin annotators and config groups must exist before Hydra composes


def run(cfg: DictConfig) -> dict:
    """Generates the dataset described by a composed ``generate`` config; returns the card."""
    from mtlfd.data.generate import Plan, generate

    plan = Plan(
        episodes=cfg.episodes,
        frames=cfg.frames,
        base_seed=cfg.base_seed,
        max_frames=cfg.max_frames,
        workers=cfg.workers,
        shard=cfg.shard,
        num_shards=cfg.num_shards,
    )
    return generate(cfg.path, cfg.sim, plan, cfg.annotators, progress=cfg.progress)


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="generate")
def main(cfg: DictConfig) -> None:
    """Entry point; bad settings or an incompatible dataset end with one sentence and exit code 1."""
    from mtlfd.data.store import DatasetError
    from mtlfd.registry import RegistryError

    try:
        card = run(cfg)
    except (DatasetError, RegistryError, ValueError) as err:
        raise SystemExit(f"mtlfd-generate: {err}") from None
    print(f"{cfg.path}: {card['episodes']} episodes, {card['frames']} frames")


if __name__ == "__main__":
    main()
