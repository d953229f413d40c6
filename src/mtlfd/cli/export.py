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

from omegaconf import DictConfig, OmegaConf

from mtlfd.cli.errors import checking, hydra_cli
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


def task(cfg: DictConfig) -> None:
    """Exports and prints where the artifact is (bad input: one sentence, exit code 2)."""
    with checking():
        spec = export(cfg)
    print(f"exported {cfg.checkpoint} -> {spec.parent} (spec: {spec})")


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-export checkpoint=PATH format=onnx|torchscript [--debug]``)."""
    hydra_cli("mtlfd-export", "export", task, argv)


if __name__ == "__main__":
    main()
