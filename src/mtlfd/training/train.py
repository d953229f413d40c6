"""``train(cfg)``: validate a composed config, build data + module + Trainer from it, fit, report.

Called by ``python train.py`` (Hydra) and directly by tests and scripts with a composed config.
Everything that can be wrong in a config is checked by :func:`validate_config` before any data is
generated or any weight is allocated.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
import lightning.pytorch as pl
from omegaconf import DictConfig

from mtlfd.models.mtlfd import check_model_config
from mtlfd.plain import to_plain
from mtlfd.plugins import load_builtins, load_plugins
from mtlfd.training.losses import build_weights
from mtlfd.training.module import DEFAULT_OPTIMIZER, MTLfDModule, check_optim_config, resolve_heads

log = logging.getLogger(__name__)

#: ``ckpt_path=last`` resumes from this file under the run folder when it exists.
LAST_CHECKPOINT = "checkpoints/last.ckpt"


def load_components() -> None:
    """Registers the built-in model components and every plugin (idempotent). Training needs no
    simulator registries, so highway-env is not imported here (data generation imports it itself)."""
    load_builtins("models")
    load_plugins()


def resolve_checkpoint(ckpt_path: str | None, output_dir: Path) -> str | None:
    """The checkpoint to resume from: ``None``, ``"last"`` (the run folder's ``last.ckpt`` if any) or a path.

    Raises:
        FileNotFoundError: an explicit path that does not exist.
    """
    if not ckpt_path:
        return None
    if ckpt_path == "last":
        last = output_dir / LAST_CHECKPOINT
        if last.is_file():
            return str(last)
        log.info("ckpt_path=last: no %s yet, starting a fresh run", last)
        return None
    if not Path(ckpt_path).is_file():
        raise FileNotFoundError(f"ckpt_path {ckpt_path} does not exist; pass a .ckpt file or 'last'")
    return str(ckpt_path)


def _check_dataset(data: Mapping[str, Any]) -> None:
    """A missing dataset is generated from ``data.generate``; with ``data.generate=null`` it is an error."""
    path = data.get("path")
    if not path:
        raise ValueError("data.path is not set; point it at a dataset folder made by mtlfd-generate")
    if not data.get("generate") and not Path(path).exists():
        raise FileNotFoundError(
            f"dataset {path} does not exist and generation is disabled (data.generate=null); "
            "run mtlfd-generate first or give data.generate settings"
        )


def validate_config(cfg: Mapping[str, Any] | DictConfig, with_data: bool = True) -> dict[str, Any]:
    """Checks a composed train config; returns it as plain containers.

    Raises (one sentence each, before any work): ``RegistryError`` for an unknown encoder / fusion /
    head / aux preset (listing the valid names), ``ValueError`` for a negative loss weight, an
    encoder ``in_channels`` or a ``model.history`` that does not match ``data.history``, a bad
    optimiser setting,
    ``FileNotFoundError`` for a missing dataset (generation disabled) or resume checkpoint.
    """
    load_components()
    plain = to_plain(cfg)
    check_model_config(plain["model"])
    resolve_heads(plain["model"], build_weights(plain["aux"]))  # aux.speed vs model.heads.speed
    check_optim_config(plain.get("optimizer") or DEFAULT_OPTIMIZER, plain.get("scheduler"))
    data_history = (plain.get("data") or {}).get("history")
    if data_history is not None and int(data_history) != int(plain["model"]["history"]):
        raise ValueError(
            f"model.history={plain['model']['history']} does not match data.history={data_history}; "
            "leave model.history as ${data.history}"
        )
    _check_views(plain["model"]["encoder"], (plain.get("sim") or {}).get("sensors") or {})
    if with_data:
        _check_dataset(plain["data"])
    resolve_checkpoint(plain.get("ckpt_path"), Path(plain["paths"]["output_dir"]))
    if plain.get("init_weights") and not Path(plain["init_weights"]).is_file():
        raise FileNotFoundError(f"init_weights {plain['init_weights']} does not exist; pass a .ckpt file")
    return plain


def _check_views(encoder: Mapping[str, Any], sensors: Mapping[str, Any]) -> None:
    """Refuses ``encoder=split_views`` on a camera whose frames are one view (it would cut them in half).

    Raises:
        ValueError: ``split_views`` with a ``sim.sensors.rgb`` that is not a ``focus_camera``.
    """
    camera = (sensors.get("rgb") or {}).get("type", "front_camera")
    if encoder.get("type") == "split_views" and camera != "focus_camera":
        raise ValueError(
            f"encoder=split_views encodes the two views of a focus camera, but sim.sensors.rgb.type is "
            f"{camera}; add sim.sensors.rgb.type=focus_camera (docs/training.md, 'The focus view')"
        )


def load_initial_weights(module: pl.LightningModule, path: str | Path) -> None:
    """Starts ``module`` from the network weights of another run's checkpoint (fine-tuning, DAgger).

    Only the weights are taken (read with ``weights_only=True``), not the optimiser, the step counter
    or the schedule: the new run trains for its own ``max_steps`` from there.

    Raises:
        FileNotFoundError: the checkpoint does not exist.
        ValueError: its weights do not fit this model (another encoder, fusion or head).
    """
    import torch

    if not Path(path).is_file():
        raise FileNotFoundError(f"init_weights {path} does not exist; pass a .ckpt file")
    state = torch.load(path, map_location="cpu", weights_only=True)["state_dict"]
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise ValueError(f"init_weights {path} does not fit this model config ({first})") from None


def build_datamodule(data: Mapping[str, Any], sim: Mapping[str, Any]) -> pl.LightningDataModule:
    """Generates the dataset when it is missing or unfinished (``ensure_dataset``, unless
    ``data.generate`` is null), then wraps it in ``DemoDataModule``."""
    from mtlfd.data.datamodule import DemoDataModule
    from mtlfd.data.generate import ensure_dataset

    path = ensure_dataset(data, sim) if data.get("generate") else data["path"]
    return DemoDataModule.from_cfg({**data, "path": str(path)})


def _instantiate_all(group: Mapping[str, Any] | None) -> list[Any]:
    """Instantiates every ``_target_`` node of a callbacks / logger group (``null`` entries skipped)."""
    return [hydra.utils.instantiate(node) for node in (group or {}).values() if node and "_target_" in node]


def _finite_or_none(value: Any) -> float | None:
    """A metric as a float, ``None`` for NaN (e.g. an affordance never present in validation), so
    ``summary.json`` stays strict JSON."""
    number = float(value)
    return number if math.isfinite(number) else None


def _checkpoint_paths(output_dir: Path) -> dict[str, str | None]:
    paths = {
        "best_checkpoint": output_dir / "checkpoints/best.ckpt",
        "last_checkpoint": output_dir / LAST_CHECKPOINT,
    }
    return {key: str(path) if path.is_file() else None for key, path in paths.items()}


def train(
    cfg: Mapping[str, Any] | DictConfig, datamodule: pl.LightningDataModule | None = None
) -> dict[str, Any]:
    """Trains one model as configured and writes ``<paths.output_dir>/summary.json``.

    Args:
        cfg: a composed ``conf/train.yaml`` (``model``, ``aux``, ``optimizer``, ``scheduler``, ``data``,
            ``sim``, ``trainer``, ``callbacks``, ``logger``, ``paths.output_dir``, ``seed``, ``ckpt_path``).
        datamodule: use this instead of building one from ``cfg.data`` (tests, notebooks).

    Returns:
        ``metrics`` (the last logged values, floats; ``None`` for NaN), ``run_dir``, ``best_checkpoint``,
        ``last_checkpoint``, ``metrics_csv`` (``None`` where not written, e.g. ``debug=fdr``).
    """
    plain = validate_config(cfg, with_data=datamodule is None)
    output_dir = Path(plain["paths"]["output_dir"])
    output_dir.mkdir(parents=True, exist_ok=True)
    pl.seed_everything(int(plain.get("seed", 0)), workers=True)
    # the Trainer first: it checks precision / accelerator / strategy before any data is generated
    loggers = _instantiate_all(plain.get("logger"))
    trainer: pl.Trainer = hydra.utils.instantiate(
        plain["trainer"], callbacks=_instantiate_all(plain.get("callbacks")), logger=loggers or False
    )
    dm = datamodule or build_datamodule(plain["data"], plain.get("sim") or {})
    module = MTLfDModule(
        plain["model"],
        plain["aux"],
        plain.get("optimizer"),
        plain.get("scheduler"),
        dict(getattr(dm, "data_spec", {})),
    )
    if plain.get("init_weights") and not resolve_checkpoint(plain.get("ckpt_path"), output_dir):
        load_initial_weights(module, plain["init_weights"])
    trainer.fit(module, datamodule=dm, ckpt_path=resolve_checkpoint(plain.get("ckpt_path"), output_dir))
    csv_files = [str(lg.metrics_file) for lg in loggers if hasattr(lg, "metrics_file")]
    result = {
        "metrics": {k: _finite_or_none(v) for k, v in trainer.callback_metrics.items()},
        "run_dir": str(output_dir),
        **_checkpoint_paths(output_dir),
        "metrics_csv": next((f for f in csv_files if Path(f).is_file()), None),
        "global_step": trainer.global_step,
    }
    if trainer.is_global_zero:
        (output_dir / "summary.json").write_text(json.dumps(result, indent=2))
    return result
