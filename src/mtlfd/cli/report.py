"""``mtlfd-report``: a training multirun folder -> the paper's Figure 3 plots + a markdown table (Hydra).

    python train.py -m fusion=attention,concat aux=full,none seed=0,1,2 encoder=small_cnn ...
    mtlfd-report multirun=outputs/train/multiruns/<time>            # -> <multirun>/report/
    mtlfd-report multirun=... out_dir=docs/figures wandb=true

Closed-loop scores join the table for every job that ``mtlfd-evaluate checkpoint=<job>/checkpoints/...``
has scored; the report states their benchmark version, and a folder whose closed-loop results were
scored on different versions is refused with one sentence (exit code 2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from mtlfd.cli.errors import hydra_cli


def report(cfg: DictConfig | dict[str, Any]) -> dict[str, Any]:
    """Writes the report of ``cfg.multirun`` into ``cfg.out_dir`` (default ``<multirun>/report``).

    Raises:
        ReportError: no ``multirun`` given, a folder that is missing or holds no finished job, or
            closed-loop results of different benchmark versions.
    """
    from mtlfd.eval.report import ReportError, write_report

    plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    if not plain.get("multirun"):
        raise ReportError("pass the training multirun folder: mtlfd-report multirun=PATH")
    out = plain.get("out_dir") or Path(plain["multirun"]) / "report"
    return write_report(plain["multirun"], out, plain.get("columns"), wandb=bool(plain.get("wandb")))


def task(cfg: DictConfig) -> None:
    """Builds the report and prints where it is (a ``ReportError`` is one sentence, exit code 2)."""
    out = report(cfg)
    print(out["markdown"].read_text())
    for path in (*out["plots"], out["markdown"], out["json"]):
        print(f"wrote {path}")


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-report multirun=PATH [overrides] [--debug]``)."""
    hydra_cli("mtlfd-report", "report", task, argv)


if __name__ == "__main__":
    main()
