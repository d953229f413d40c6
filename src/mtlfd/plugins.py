"""Plugin loading: built-ins, ``plugins/<name>/`` folders and the ``mtlfd.plugins`` entry-point group.

One contract for both kinds of plugin: a plugin is a Python package whose import registers its
components in :mod:`mtlfd.registries`, and which may ship config option files under
``<package>/conf/<group>/<option>.yaml``. Those files are stored in Hydra's ConfigStore (the way
Hydra's own launcher plugins ship their groups), so ``python train.py encoder=<option>`` and ``-m``
sweeps find them without editing ``conf/``. Loading twice is harmless.

Plugins are loaded by each command's ``main()`` and at the start of every worker process, never at
``import mtlfd``: one broken plugin then breaks only the commands that load it, and ``--help`` stays
fast. A plugin that fails to load raises :class:`PluginError`, one sentence naming the plugin's file
(and line); so does an option file whose name is not the registry key it selects.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
import traceback
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from types import ModuleType

from mtlfd.paths import plugin_dirs
from mtlfd.registries import BUILTIN_MODULES, CONFIG_GROUPS

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "mtlfd.plugins"
_loaded: dict[str, ModuleType] = {}


class PluginError(RuntimeError):
    """A plugin that cannot be loaded; the message names the plugin's file."""


def _where(err: BaseException, root: Path | None) -> str:
    """``file:line`` of the innermost traceback frame inside ``root`` (the plugin), else ``""``."""
    frames = traceback.extract_tb(err.__traceback__)
    inside = [f for f in frames if root is not None and Path(f.filename).resolve().is_relative_to(root)]
    return f"{inside[-1].filename}:{inside[-1].lineno}" if inside else ""


def _failure(err: BaseException, origin: str, root: Path | None) -> PluginError:
    """A one-sentence PluginError for ``err`` raised while importing the plugin at ``origin``."""
    where = _where(err, root) or origin
    detail = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    return PluginError(f"plugin {where} failed to load: {type(err).__name__}: {detail}")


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
    except Exception as err:
        del sys.modules[name]
        raise _failure(err, str(path / "__init__.py"), path.resolve()) from err
    return module


def _import_entry_point(ep: EntryPoint) -> ModuleType:
    """Imports the module an ``mtlfd.plugins`` entry point names."""
    name = ep.value.split(":")[0]
    try:
        return importlib.import_module(name)
    except Exception as err:
        spec = importlib.util.find_spec(name.split(".")[0]) if name not in sys.modules else None
        root = Path(spec.origin).parent.resolve() if spec and spec.origin else None
        dist = f" (from {ep.dist.name})" if getattr(ep, "dist", None) else ""
        raise _failure(err, f"entry point '{ep.name} = {ep.value}'{dist}", root) from err


def store_plugin_configs(conf_dir: Path, provider: str) -> list[str]:
    """Stores every ``<conf_dir>/<group>/<option>.yaml`` in Hydra's ConfigStore; returns ``group/option``s."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    store = ConfigStore.instance()
    stored = []
    for file in sorted(conf_dir.glob("*/*.yaml")):
        group, option = file.parent.name, file.stem
        node = OmegaConf.load(file)
        package = package_header(file)
        check_option_file(file, node, package)
        store.store(group=group, name=option, node=node, package=package, provider=provider)
        stored.append(f"{group}/{option}")
    return stored


def package_header(file: Path) -> str | None:
    """The ``# @package <name>`` of an option file (Hydra's header, before any YAML), or None."""
    for line in file.read_text().splitlines():
        text = line.strip()
        if text.startswith("# @package"):
            return text.removeprefix("# @package").strip() or None
        if text and not text.startswith("#"):
            return None
    return None


def check_option_file(file: Path, node: object, package: str | None = None) -> None:
    """Enforces "option file name = registry key" for the groups of :data:`CONFIG_GROUPS`.

    ``conf/fusion/gated.yaml`` must say ``type: gated`` (a ``# @package _global_`` file, like the
    built-in suites, under its group's key: ``suite: {type: ...}``), and ``gated`` must be registered
    (by the plugin or a built-in), so ``fusion=gated`` on the command line and the name in checkpoints,
    tables and sweeps are the same word.

    Raises:
        PluginError: naming the file, its ``type`` and what would fix it.
    """
    group, option = file.parent.name, file.stem
    registry = CONFIG_GROUPS.get(group)
    if registry is None:
        return
    if package == "_global_" and hasattr(node, "get"):  # e.g. a suite: its keys are under `suite:`
        node = node.get(group)
    key = node.get("type") if hasattr(node, "get") else None
    if key != option:
        raise PluginError(
            f"{file}: option file name '{option}' must equal its registry key, but it says type: {key}; "
            f"rename the file to {key}.yaml or set type: {option}"
        )
    if key not in registry:
        load_builtins()  # commands load plugins before built-ins: list (and accept) the built-ins too
    if key not in registry:
        raise PluginError(
            f"{file}: type '{key}' is not a registered {registry.kind}: neither a plugin nor a built-in "
            f"registers it; register it in the plugin ({registry.valid_names()})"
        )


def _register_module_configs(module: ModuleType, provider: str) -> None:
    """Ships the configs found next to a plugin module (``<package>/conf``)."""
    location = getattr(module, "__file__", None)
    if location:
        conf = Path(location).parent / "conf"
        if conf.is_dir():
            store_plugin_configs(conf, provider)


def _check_same_plugin(name: str, origin: str, module: str) -> None:
    """Refuses a second plugin called ``name`` (at ``origin``, imported as ``module``) from elsewhere.

    Loading the same plugin again is a no-op, but a second folder with the same package name (in
    another ``MTLFD_PLUGIN_DIRS`` folder, say) would be skipped without a word while the user expects
    its components, so it is an error naming both.

    Raises:
        PluginError: naming the plugin loaded first and the one that clashes with it.
    """
    loaded = _loaded[name]
    same = loaded.__name__ == module
    if same and origin.endswith("__init__.py"):  # a folder plugin: the same folder, found again
        same = Path(loaded.__file__ or "").resolve() == Path(origin).resolve()
    if same:
        return
    first = loaded.__file__ or loaded.__name__
    raise PluginError(
        f"two plugins are named '{name}': {first} and {origin}; rename one of them "
        "(a plugin's name must be unique across plugins/, MTLFD_PLUGIN_DIRS and entry points)"
    )


def load_plugins() -> dict[str, ModuleType]:
    """Imports folder plugins and entry-point plugins once; returns them by name.

    Raises:
        PluginError: a plugin that fails to import (naming its file and line), registers a name
            that is taken (a built-in's, say), ships an option file whose name is not its key, or
            has the name of another plugin (two folders with one package name).
    """
    for folder in plugin_dirs():
        for path in sorted(p for p in folder.iterdir() if (p / "__init__.py").is_file()):
            if path.name in _loaded:
                _check_same_plugin(path.name, str(path / "__init__.py"), f"mtlfd_plugin_{path.name}")
                continue
            module = _import_folder_plugin(path)
            _register_module_configs(module, provider=f"plugin:{path.name}")
            _loaded[path.name] = module  # only once it loaded whole: a failed plugin is not "loaded"
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _loaded:
            _check_same_plugin(ep.name, f"entry point '{ep.name} = {ep.value}'", ep.value.split(":")[0])
            continue
        module = _import_entry_point(ep)
        _register_module_configs(module, provider=f"plugin:{ep.name}")
        _loaded[ep.name] = module
    return dict(_loaded)


def load_all() -> dict[str, ModuleType]:
    """Built-ins first (so plugins may subclass them), then plugins."""
    load_builtins()
    return load_plugins()
