"""``mtlfd-export``: a trained checkpoint -> a deployable policy artifact (ONNX or TorchScript + spec.json).

    mtlfd-export checkpoint=outputs/train/runs/<time>/checkpoints/best.ckpt
    mtlfd-export checkpoint=... format=torchscript out_dir=deploy/town_policy

The artifact is checked against the checkpoint before the command returns (``spec.json``'s
``check``); ``mtlfd-evaluate export=<folder>`` drives it, ``docs/deploy.md`` explains its interface.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from mtlfd.paths import config_dir
from mtlfd.plugins import load_builtins, load_plugins


def default_out_dir(checkpoint: str | Path, fmt: str) -> Path:
    """``<checkpoint folder>/export/<checkpoint name>_<format>``."""
    checkpoint = Path(checkpoint)
    return checkpoint.parent / "export" / f"{checkpoint.stem}_{fmt}"


def export(cfg: Mapping[str, Any] | DictConfig) -> Path:
    """Exports ``cfg.checkpoint`` in ``cfg.format`` to ``cfg.out_dir``; returns the spec.json path.

    Raises:
        ValueError: no checkpoint given, or an unknown format (before anything is read).
        CheckpointError: see :func:`mtlfd.deploy.export.export_checkpoint`.
    """
    from mtlfd.deploy.export import check_format, export_checkpoint

    plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    fmt = check_format(str(plain.get("format")))
    if not plain.get("checkpoint"):
        raise ValueError("pass the checkpoint to export: mtlfd-export checkpoint=PATH")
    load_builtins("models")
    load_plugins()
    out = plain.get("out_dir") or default_out_dir(plain["checkpoint"], fmt)
    return export_checkpoint(plain["checkpoint"], out, fmt)


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="export")
def main(cfg: DictConfig) -> None:
    """Exports and prints where the artifact is (one sentence and exit code 1 on bad input)."""
    try:
        spec = export(cfg)
    except (KeyError, ValueError, RuntimeError) as err:  # CheckpointError is a ValueError
        raise SystemExit(f"mtlfd-export: {err.args[0] if err.args else err}") from None
    print(f"exported {cfg.checkpoint} -> {spec.parent} (spec: {spec})")


if __name__ == "__main__":
    main()
