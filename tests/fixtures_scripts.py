"""Loading a repository script (``benchmarks/``, ``experiments/<study>/``, ``scripts/``: not packages) as a
module in a test."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

from mtlfd.paths import REPO_ROOT


def load_script(relative: str) -> ModuleType:
    """The script at ``REPO_ROOT/relative`` imported as a module named after its file.

    It is registered in ``sys.modules`` first, so dataclasses and pickling inside it resolve, and its
    folder goes on ``sys.path``, as when Python runs it, so that it finds the modules beside it (a
    study's shared helpers, ``benchmarks/harness.py``).
    """
    path = REPO_ROOT / relative
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module
