"""The package's own source files, fingerprinted when it is first imported.

A long job (``mtlfd-dagger``, ``mtlfd-evaluate``) starts worker processes again and again. Those
import mtlfd from disk, so if the sources change under a running job (a ``git pull``, a merge into
the checkout it runs from) the workers would run a different version from the process that started
them, or a mix of the two: the forkserver keeps the modules it preloaded and imports the rest anew.
:func:`check_unchanged`, called before each worker pool starts, refuses that in one sentence; the
job then resumes where it stopped, on one version, when it is started again.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: The installed package's folder (an editable install: the checkout's ``src/mtlfd``).
PACKAGE_DIR = Path(__file__).resolve().parent


class SourcesChangedError(RuntimeError):
    """The package's sources changed since this process imported them."""


def fingerprint(root: Path = PACKAGE_DIR) -> str:
    """A digest of every ``.py`` file under ``root``: its relative path, size and modification time.

    Stat-based, so it costs a directory walk and not a read of every file (~1 ms for the package).
    """
    digest = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        stat = path.stat()
        digest.update(f"{path.relative_to(root)}:{stat.st_size}:{stat.st_mtime_ns};".encode())
    return digest.hexdigest()


#: :func:`fingerprint` when this process first imported mtlfd.
AT_IMPORT = fingerprint()


def check_unchanged(expected: str | None = None, root: Path = PACKAGE_DIR) -> None:
    """Raises :class:`SourcesChangedError` when the sources under ``root`` differ from ``expected``
    (default: :data:`AT_IMPORT`).

    Raises:
        SourcesChangedError: one sentence naming the folder and what to do.
    """
    if fingerprint(root) != (AT_IMPORT if expected is None else expected):
        raise SourcesChangedError(
            f"the mtlfd sources in {root} changed since this job started; its worker processes would run "
            "another version of the code, so it stops here: start the same command again to resume it "
            "on one version"
        )
