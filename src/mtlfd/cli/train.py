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
import re
import traceback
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
    finished = (path / store.CARD).is_file() and (not generate or store.read_card(path).get("finished"))
    try:
        DemoDataModule.from_cfg(data)  # batch_size, history, val_fraction, num_workers, augment
    except store.DatasetError:
        if finished or not generate:
            raise  # else: the dataset is made by the run; its arguments were checked before the card
    if finished:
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

    from mtlfd.data.spec import DataSpec
    from mtlfd.models import build_network

    with torch.device("meta"):
        try:
            net = build_network(model)
        except AttributeError as err:  # a component without an attribute its contract asks for
            raise component_error(err, model) from err
        except RuntimeError as err:  # torch's word for an impossible layer (a negative width, say)
            raise ValueError(f"the network cannot be built from this config: {err}") from err
        camera = DataSpec.from_camera((sim.get("sensors") or {}).get("rgb") or {})
        if camera.height is None or camera.width is None:
            raise ValueError("sim.sensors.rgb needs a width and a height (px): the network is sized for them")
        frames = torch.zeros(2, int(model["history"]), 3, camera.height, camera.width)
        # an operator without a meta kernel: the shapes are then checked by the first step instead
        with contextlib.suppress(NotImplementedError):
            try:
                net(frames, torch.ones(2), torch.zeros(2, dtype=torch.long))
            except (AttributeError, RuntimeError) as err:
                raise component_error(err, model) from err


#: The attributes a model component must have, by kind (docs/plugins.md, "The contract of every
#: extension point"); the network reads them to size the layers after the component.
REQUIRED_ATTRIBUTES: dict[str, tuple[str, ...]] = {
    "encoder": ("in_channels", "out_dim"),
    "fusion": ("obs_dim", "control_dim"),
    "head": (),
}


def _components(model: Mapping[str, Any]) -> dict[str, tuple[str, Any]]:
    """``{label: (kind, factory)}`` of the network's registered components, e.g. ``"fusion 'film'"``."""
    from mtlfd.registries import ENCODERS, FUSIONS, HEADS

    nodes = [("encoder", ENCODERS, model.get("encoder"), ""), ("fusion", FUSIONS, model.get("fusion"), "")]
    nodes += [
        ("head", HEADS, node, f" (model.heads.{slot})") for slot, node in (model.get("heads") or {}).items()
    ]
    found = {}
    for kind, registry, node, where in nodes:
        key = node.get("type") if isinstance(node, Mapping) else node
        if isinstance(key, str) and key in registry:
            found[f"{kind} '{key}'{where}"] = (kind, registry.get(key))
    return found


def component_error(err: BaseException, model: Mapping[str, Any]) -> BaseException:
    """One sentence for a model component that breaks its contract, else ``err`` itself (a bug).

    Two breaks are recognised, both from the component's own code: a missing attribute that the
    network reads (a fusion without ``obs_dim``), and reading a tensor's value in ``forward``
    (``.item()``, a Python ``if`` on a tensor), which the meta-device preflight cannot do and which
    would stall every step on a GPU.
    """
    components = _components(model)
    missing = re.fullmatch(r"'(\w+)' object has no attribute '(\w+)'", str(err))
    if isinstance(err, AttributeError) and missing:
        for label, (kind, factory) in components.items():
            if getattr(factory, "__name__", None) == missing[1]:
                needs = ", ".join(REQUIRED_ATTRIBUTES[kind]) or "none"
                return ValueError(
                    f"{label} ({factory.__module__}.{missing[1]}) has no attribute '{missing[2]}', which "
                    f"the network reads; a {kind} sets these attributes in __init__: {needs} "
                    "(docs/plugins.md, the contract of every extension point)"
                )
    if isinstance(err, RuntimeError) and "meta" in str(err):
        files = {}
        for label, (_, factory) in components.items():
            with contextlib.suppress(TypeError, OSError):
                files.setdefault(str(Path(inspect.getsourcefile(factory) or "").resolve()), label)
        for frame in reversed(traceback.extract_tb(err.__traceback__)):
            label = files.get(str(Path(frame.filename).resolve()))
            if label:
                return ValueError(
                    f"{label} reads a tensor's value at {frame.filename}:{frame.lineno} "
                    f"({(frame.line or '').strip()}), which a model component must not do (no .item(), "
                    "no Python if on a tensor): mtlfd-train checks the network on meta tensors, which "
                    "hold no values"
                )
    return err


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
