"""``mtlfd-train`` / ``python train.py``: the Hydra entry point around :func:`mtlfd.training.train.train`.

Everything a config can get wrong is checked by :func:`preflight` before any data is generated or
any weight is allocated, and reported as one sentence with exit code 2 (``--debug`` or
``HYDRA_FULL_ERROR=1`` for the trace; see :mod:`mtlfd.cli.errors`). Plugins are loaded in
:func:`main` and at the start of every job, never at import.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mtlfd.cli.errors import checking, hydra_cli


def check_data(data: Mapping[str, Any]) -> None:
    """The data config: the DataModule's own argument checks, and a ``data.path`` that is a dataset.

    A missing dataset is fine when ``data.generate`` will make it; an existing folder must be a
    dataset (or, with generation on, empty), so a mistyped path fails now, not after generating. The
    labels of a finished dataset are read and checked finite (frames are decoded at setup).
    """
    from mtlfd.data import store
    from mtlfd.data.datamodule import DemoDataModule

    path = Path(str(data["path"]))
    generate = bool(data.get("generate"))
    if path.exists() and (not generate or (path / store.CARD).exists()):
        store.read_card(path)
    elif path.is_dir() and any(path.iterdir()) and not (path / "zarr.json").is_file():
        raise store.DatasetError(
            f"data.path={path} exists and is not an mtlfd dataset; pick an empty or new folder"
        )
    valid = [p for p in inspect.signature(DemoDataModule.__init__).parameters if p != "self"]
    unknown = sorted(set(data) - {*valid, "generate"})
    if unknown:
        raise ValueError(f"unknown data keys {unknown}; valid: {', '.join([*valid, 'generate'])}")
    try:
        DemoDataModule.from_cfg(data)  # batch_size, history, val_fraction, num_workers, augment
    except store.DatasetError:
        if not generate:
            raise  # else: the dataset is made by the run; its arguments were checked before the card
    if (path / store.CARD).is_file() and (not generate or store.read_card(path).get("finished")):
        from mtlfd.data.windows import load_labels

        load_labels(store.DemoStore(path))  # labels are small: a NaN fails now, not in the first step


def check_trainer(trainer: Mapping[str, Any]) -> None:
    """Unknown Trainer keys, and the values Lightning checks at construction (accelerator, precision)."""
    import hydra
    import lightning.pytorch as pl

    valid = set(inspect.signature(pl.Trainer.__init__).parameters) - {"self"}
    unknown = sorted(set(trainer) - valid - {"_target_"})
    if unknown:
        raise ValueError(f"unknown trainer keys {unknown}; see lightning.pytorch.Trainer's arguments")
    quiet = logging.getLogger("lightning.pytorch")  # its "GPU available: ..." lines come with the real run
    level = quiet.level
    quiet.setLevel(logging.WARNING)
    try:
        hydra.utils.instantiate(dict(trainer), logger=False, callbacks=[], enable_model_summary=False)
    finally:
        quiet.setLevel(level)


def check_model(model: Mapping[str, Any], sim: Mapping[str, Any]) -> None:
    """Builds the network on the meta device (no memory, no time), so every component's arguments are
    checked, then runs it on meta tensors of the camera's size to check the shapes."""
    import torch

    from mtlfd.models import build_network

    with torch.device("meta"):
        try:
            net = build_network(model)
        except RuntimeError as err:  # torch's word for an impossible layer (a negative width, say)
            raise ValueError(f"the network cannot be built from this config: {err}") from err
        camera = (sim.get("sensors") or {}).get("rgb") or {}
        frames = torch.zeros(
            2, int(model["history"]), 3, int(camera.get("height", 36)), int(camera.get("width", 64))
        )
        # an operator without a meta kernel: the shapes are then checked by the first step instead
        with contextlib.suppress(NotImplementedError):
            net(frames, torch.ones(2), torch.zeros(2, dtype=torch.long))


def preflight(cfg: Any) -> dict[str, Any]:
    """Every check of a composed train config (model, losses, optimiser, data, sim, trainer, resume).

    Returns:
        The config as plain containers.

    Raises:
        UserError: one sentence naming the key, the value and what is allowed.
    """
    from mtlfd.training.train import load_components, validate_config

    load_components()
    with checking():
        plain = validate_config(cfg)  # registries, loss weights, optim, history, dataset, ckpt_path
    with checking("data"):
        check_data(plain["data"])
    if plain["data"].get("generate"):
        from mtlfd.sim.config import SimConfig

        with checking("sim"):
            SimConfig.from_mapping(plain.get("sim") or {})
    with checking("trainer"):
        check_trainer(plain["trainer"])
    with checking("model"):
        check_model(plain["model"], plain.get("sim") or {})
    return plain


def task(cfg: Any) -> float | None:
    """One Hydra job: preflight, train, return the optimised metric (for sweepers)."""
    from mtlfd.training.train import train

    preflight(cfg)
    metric = cfg.get("optimized_metric")
    return train(cfg)["metrics"].get(metric) if metric else None


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-train [overrides] [--debug]``)."""
    hydra_cli("mtlfd-train", "train", task, argv)


if __name__ == "__main__":
    main()
