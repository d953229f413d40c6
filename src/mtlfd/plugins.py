"""Plugin loading: built-ins, ``plugins/<name>/`` folders and the ``mtlfd.plugins`` entry-point group.

One contract for both kinds of plugin: a plugin is a Python package whose import registers its
components in :mod:`mtlfd.registries`, and which may ship config option files under
``<package>/conf/<group>/<option>.yaml``. Those files are stored in Hydra's ConfigStore (the way
Hydra's own launcher plugins ship their groups), so ``python train.py encoder=<option>`` and ``-m``
sweeps find them without editing ``conf/``. Loading twice is harmless.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType

from mtlfd.paths import plugin_dirs
from mtlfd.registries import BUILTIN_MODULES

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "mtlfd.plugins"
_loaded: dict[str, ModuleType] = {}


def load_builtins(*parts: str) -> None:
    """Imports the modules that register built-in components (``parts`` of BUILTIN_MODULES; all if none)."""
    for part in parts or tuple(BUILTIN_MODULES):
        for module in BUILTIN_MODULES[part]:
            importlib.import_module(module)


def _import_folder_plugin(path: Path) -> ModuleType:
    """Imports ``path`` (a package folder) as module ``mtlfd_plugin_<name>``."""
    name = f"mtlfd_plugin_{path.name}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, path / "__init__.py", submodule_search_locations=[str(path)]
    )
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import plugin folder {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception:
        del sys.modules[name]
        raise
    return module


def store_plugin_configs(conf_dir: Path, provider: str) -> list[str]:
    """Stores every ``<conf_dir>/<group>/<option>.yaml`` in Hydra's ConfigStore; returns ``group/option``s."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    store = ConfigStore.instance()
    stored = []
    for file in sorted(conf_dir.glob("*/*.yaml")):
        group, option = file.parent.name, file.stem
        store.store(group=group, name=option, node=OmegaConf.load(file), provider=provider)
        stored.append(f"{group}/{option}")
    return stored


def _register_module_configs(module: ModuleType, provider: str) -> None:
    """Ships the configs found next to a plugin module (``<package>/conf``)."""
    location = getattr(module, "__file__", None)
    if location:
        conf = Path(location).parent / "conf"
        if conf.is_dir():
            store_plugin_configs(conf, provider)


def load_plugins() -> dict[str, ModuleType]:
    """Imports folder plugins and entry-point plugins once; returns them by name."""
    for folder in plugin_dirs():
        for path in sorted(p for p in folder.iterdir() if (p / "__init__.py").is_file()):
            if path.name in _loaded:
                continue
            _loaded[path.name] = _import_folder_plugin(path)
            _register_module_configs(_loaded[path.name], provider=f"plugin:{path.name}")
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _loaded:
            continue
        _loaded[ep.name] = importlib.import_module(ep.value.split(":")[0])
        _register_module_configs(_loaded[ep.name], provider=f"plugin:{ep.name}")
    return dict(_loaded)


def load_all() -> dict[str, ModuleType]:
    """Built-ins first (so plugins may subclass them), then plugins."""
    load_builtins()
    return load_plugins()
