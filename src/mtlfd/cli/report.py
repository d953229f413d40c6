"""``mtlfd-report``: a training multirun folder -> the paper's Figure 3 plots + a markdown table (Hydra).

    python train.py -m fusion=attention,concat aux=full,none seed=0,1,2 encoder=small_cnn ...
    mtlfd-report multirun=outputs/train/multiruns/<time>            # -> <multirun>/report/
    mtlfd-report multirun=... out_dir=docs/figures wandb=true

Closed-loop scores join the table for every job that ``mtlfd-evaluate checkpoint=<job>/checkpoints/...``
has scored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from mtlfd.eval.report import ReportError, write_report
from mtlfd.paths import config_dir


def report(cfg: DictConfig | dict[str, Any]) -> dict[str, Any]:
    """Writes the report of ``cfg.multirun`` into ``cfg.out_dir`` (default ``<multirun>/report``).

    Raises:
        ReportError: no ``multirun`` given, or a folder that is missing or holds no finished job.
    """
    plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    if not plain.get("multirun"):
        raise ReportError("pass the training multirun folder: mtlfd-report multirun=PATH")
    out = plain.get("out_dir") or Path(plain["multirun"]) / "report"
    return write_report(plain["multirun"], out, plain.get("columns"), wandb=bool(plain.get("wandb")))


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="report")
def main(cfg: DictConfig) -> None:
    """Builds the report and prints where it is (one sentence and exit code 1 on bad input)."""
    try:
        out = report(cfg)
    except ReportError as err:
        raise SystemExit(f"mtlfd-report: {err}") from None
    print(out["markdown"].read_text())
    for path in (*out["plots"], out["markdown"], out["json"]):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
