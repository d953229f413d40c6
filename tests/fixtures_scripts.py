"""Loading a repository script (``benchmarks/``, ``scripts/``: not packages) as a module in a test."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

from mtlfd.paths import REPO_ROOT


def load_script(relative: str) -> ModuleType:
    """The script at ``REPO_ROOT/relative`` imported as a module named after its file.

    It is registered in ``sys.modules`` first, so dataclasses and pickling inside it resolve.
    """
    path = REPO_ROOT / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module
