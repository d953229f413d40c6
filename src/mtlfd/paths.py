"""Where mtlfd finds its configs and in-repo plugins: a checkout, an editable install or a wheel.

A checkout (and an editable install of it) reads the repo's top-level ``conf/``; an installed
wheel carries a copy as package data, ``mtlfd/conf/`` (``setup.py`` puts it there), used when no
checkout is around. ``MTLFD_CONFIG_DIR`` replaces either with a folder of your own, and Hydra's
``--config-dir DIR`` puts a folder of overrides in front of it.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The repository root of a checkout / editable install (``src/mtlfd/paths.py`` -> ``.``); in an
#: installed wheel this is the folder above ``site-packages``, which has no ``conf/``.
REPO_ROOT: Path = Path(__file__).resolve().parents[2]
#: The configs shipped inside an installed wheel.
PACKAGED_CONFIG_DIR: Path = Path(__file__).resolve().parent / "conf"


def config_dir() -> Path:
    """The config folder: ``MTLFD_CONFIG_DIR``, else the checkout's ``conf/``, else the packaged copy.

    Raises:
        FileNotFoundError: when the chosen folder has no ``train.yaml``, naming where it looked.
    """
    override = os.environ.get("MTLFD_CONFIG_DIR")
    if override:
        path = Path(override).resolve()
        if not (path / "train.yaml").is_file():
            raise FileNotFoundError(
                f"MTLFD_CONFIG_DIR={override} has no train.yaml; point it at a copy of mtlfd's conf/ folder"
            )
        return path
    for path in (REPO_ROOT / "conf", PACKAGED_CONFIG_DIR):
        if (path / "train.yaml").is_file():
            return path
    raise FileNotFoundError(
        f"mtlfd config folder not found (looked in {REPO_ROOT / 'conf'} and {PACKAGED_CONFIG_DIR}); "
        "reinstall mtlfd or set MTLFD_CONFIG_DIR"
    )


def plugin_dirs() -> list[Path]:
    """Folders whose sub-packages are auto-imported as plugins.

    ``MTLFD_PLUGIN_DIRS`` (``os.pathsep``-separated) adds folders; the repo's ``plugins/`` and the
    working directory's ``plugins/`` are always searched.
    """
    extra = [Path(p) for p in os.environ.get("MTLFD_PLUGIN_DIRS", "").split(os.pathsep) if p]
    candidates = [*extra, REPO_ROOT / "plugins", Path.cwd() / "plugins"]
    seen: list[Path] = []
    for path in candidates:
        resolved = path.resolve()
        if resolved.is_dir() and resolved not in seen:
            seen.append(resolved)
    return seen
