"""``mtlfd-train`` / ``python train.py``: the Hydra entry point around :func:`mtlfd.training.train.train`.

Plugins are loaded at import, before ``@hydra.main`` composes, so their config groups (shipped through
the ConfigStore) are found; Hydra's joblib / submitit workers import this module too and get them.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from mtlfd.paths import config_dir
from mtlfd.training.train import load_components, train, validate_config

load_components()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Validates (bad input: one sentence, exit code 1), trains, returns the optimised metric."""
    try:
        validate_config(cfg)
    except (KeyError, ValueError, FileNotFoundError) as err:
        raise SystemExit(f"mtlfd-train: {err}") from None
    metric = cfg.get("optimized_metric")
    return train(cfg)["metrics"].get(metric) if metric else None


if __name__ == "__main__":
    main()
