"""Where mtlfd finds its configs and in-repo plugins, for a checkout or an editable install."""

from __future__ import annotations

import os
from pathlib import Path

#: The repository root of a checkout / editable install (``src/mtlfd/paths.py`` -> ``.``).
REPO_ROOT: Path = Path(__file__).resolve().parents[2]


def config_dir() -> Path:
    """The top-level ``conf/`` folder (override with ``MTLFD_CONFIG_DIR``).

    Raises:
        FileNotFoundError: when no config folder exists, naming where it looked.
    """
    path = Path(os.environ.get("MTLFD_CONFIG_DIR", REPO_ROOT / "conf")).resolve()
    if not (path / "train.yaml").is_file():
        raise FileNotFoundError(
            f"mtlfd config folder not found at {path}; set MTLFD_CONFIG_DIR to the repo's conf/ folder"
        )
    return path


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
