"""How every console script reports bad input: one sentence on stderr and exit code 2.

A *user error* is an input the user can fix: a config value, a dataset, a checkpoint, a path, a
plugin. It is printed as ``<prog>: <sentence>`` with exit code :data:`EXIT_USER_ERROR`, without a
traceback. ``HYDRA_FULL_ERROR=1`` or ``--debug`` shows the full trace instead. Anything else is a
bug and keeps its traceback.

Which exceptions are user errors:

* :class:`UserError`, and every exception raised inside :func:`checking` (the up-front validation
  of a command: ``ValueError``, ``KeyError``, ``TypeError`` and ``FileNotFoundError`` there mean a
  bad setting);
* the project's own bad-input types wherever they are raised (:data:`USER_ERROR_TYPES`, looked up
  only in modules already imported, so this module imports nothing heavy);
* Hydra's and OmegaConf's errors while the config is composed (an unknown option or key, a bad
  override), not once the task runs (there they would be a bug in our code).

Each console script calls :func:`run` (argparse commands) or :func:`hydra_cli` (Hydra commands).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")

#: Exit code of a user error (argparse's, for a bad command line, is the same).
EXIT_USER_ERROR = 2

#: ``module: class`` of the bad-input exceptions of mtlfd, matched only when the module is imported.
USER_ERROR_TYPES: tuple[tuple[str, str], ...] = (
    ("mtlfd.registry", "RegistryError"),
    ("mtlfd.plugins", "PluginError"),
    ("mtlfd.data.store", "DatasetError"),
    ("mtlfd.eval.policy", "CheckpointError"),
    ("mtlfd.eval.report", "ReportError"),
    ("mtlfd.training.callbacks", "NonFiniteError"),
    ("mtlfd.sources", "SourcesChangedError"),
)


class UserError(Exception):
    """Bad input, reported as its one-sentence message."""


@contextmanager
def checking(section: str = "") -> Iterator[None]:
    """Validation of user input: a ``ValueError``, ``KeyError``, ``TypeError``, ``FileNotFoundError``,
    a project bad-input type or a Hydra / OmegaConf error raised inside is re-raised as
    :class:`UserError` with the same sentence (prefixed ``"<section>: "`` when given)."""
    try:
        yield
    except UserError:
        raise
    except Exception as err:
        if not isinstance(err, (ValueError, KeyError, TypeError, FileNotFoundError, *_project_types(),
                                *_config_types())):  # fmt: skip
            raise
        text = message(err)
        raise UserError(f"{section}: {text}" if section and not text.startswith(section) else text) from err


def message(err: BaseException) -> str:
    """The exception's text on one line (Hydra's multi-line option lists joined with commas)."""
    from mtlfd.cli.value_types import merge_error

    while type(err).__name__ == "InstantiationException" and err.__cause__ is not None:
        err = err.__cause__  # Hydra's "Error in call to target ..." wraps the real sentence
    merged = merge_error(err)  # a list given for a mapping: name the key and what it takes
    if merged:
        return merged
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    parts: list[str] = []
    listing = False
    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("Config search path"):
            break
        if not line or line.startswith(("object_type=", "Set the environment variable HYDRA_FULL_ERROR")):
            continue
        if listing and raw[:1].isspace():  # an indented option under "Available options in 'x':"
            parts[-1] += (" " if parts[-1].endswith(":") else ", ") + line
            continue
        listing = line.endswith(":")
        parts.append(line)
    return "; ".join(
        part.removesuffix(".") if i < len(parts) - 1 else part for i, part in enumerate(parts)
    ) or (type(err).__name__)


def debug_requested(argv: list[str]) -> bool:
    """``--debug`` on the command line or ``HYDRA_FULL_ERROR=1`` in the environment."""
    return "--debug" in argv or os.environ.get("HYDRA_FULL_ERROR") == "1"


def _project_types() -> tuple[type[BaseException], ...]:
    found: list[type[BaseException]] = [UserError]
    for module, name in USER_ERROR_TYPES:
        kind = getattr(sys.modules.get(module), name, None)
        if isinstance(kind, type):
            found.append(kind)
    return tuple(found)


def _config_types() -> tuple[type[BaseException], ...]:
    found: list[type[BaseException]] = []
    for module, name in (("hydra.errors", "HydraException"), ("omegaconf.errors", "OmegaConfBaseException")):
        kind = getattr(sys.modules.get(module), name, None)
        if isinstance(kind, type):
            found.append(kind)
    return tuple(found)


def is_user_error(err: BaseException, composing: bool = False) -> bool:
    """Whether ``err`` is bad input (see the module docstring); ``composing``: Hydra is composing."""
    return isinstance(err, _project_types()) or (composing and isinstance(err, _config_types()))


def exit_with(prog: str, err: BaseException) -> None:
    """Prints ``<prog>: <sentence>`` on stderr and exits with :data:`EXIT_USER_ERROR`."""
    print(f"{prog}: {message(err)}", file=sys.stderr)
    raise SystemExit(EXIT_USER_ERROR)


def run(prog: str, body: Callable[[], T], argv: list[str] | None = None) -> T:
    """Runs ``body``; a user error becomes one sentence and exit code 2 (unless debugging)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return body()
    except Exception as err:
        if debug_requested(argv) or not is_user_error(err):
            raise
        exit_with(prog, err)
        raise  # unreachable: exit_with raises SystemExit


def hydra_cli(
    prog: str, config_name: str, task: Callable[[Any], T], argv: list[str] | None = None
) -> T | None:
    """Runs ``task`` as the ``@hydra.main`` app of ``conf/<config_name>.yaml``; user errors in one line.

    Plugins are loaded first (their config options must be in the ConfigStore before Hydra composes;
    skipped for ``--help``, which stays fast) and again at the start of ``task`` in every job, so
    launcher workers (joblib, submitit) in fresh processes have the plugins' registry entries too
    (loading twice is a no-op). Then every job's values are type-checked
    (:mod:`mtlfd.cli.value_types`): a string where a number belongs is one sentence naming the key.

    Hydra is asked to re-raise (``HYDRA_FULL_ERROR=1`` for the call) instead of printing its own
    multi-line report, so its composition errors get the same one-line treatment; ``--debug`` is
    taken off the command line before Hydra parses it.
    """
    import hydra

    from mtlfd.cli.value_types import check_job_values
    from mtlfd.paths import config_dir
    from mtlfd.plugins import load_plugins

    args = list(sys.argv[1:] if argv is None else argv)
    debug = debug_requested(args)
    state = {"composing": True}

    def job(cfg: Any) -> T:
        state["composing"] = False
        try:
            load_plugins()
            with checking():
                check_job_values(config_name, cfg)  # wrong-typed values, before the task's own checks
            return task(cfg)
        except Exception as err:  # reported here, so Hydra does not log the job as a crash first
            if debug or not is_user_error(err):
                raise
            exit_with(prog, err)
            raise  # unreachable

    # Hydra names the job (its --help title and .log file) after the task's module, "__main__" under -m
    job.__module__ = f"mtlfd.cli.{config_name}"

    saved_argv, saved_env = sys.argv, os.environ.get("HYDRA_FULL_ERROR")
    try:
        with checking():
            conf = config_dir()
        if not {"-h", "--help", "--hydra-help"} & set(args):
            load_plugins()
        app = hydra.main(version_base="1.3", config_path=str(conf), config_name=config_name)(job)
        # argv[0] stays: Lightning's DDP launcher re-runs it in each rank
        sys.argv = [saved_argv[0], *(a for a in args if a != "--debug")]
        os.environ["HYDRA_FULL_ERROR"] = "1"
        return app()
    except Exception as err:
        if debug or not is_user_error(err, composing=state["composing"]):
            raise
        exit_with(prog, err)
        raise  # unreachable
    finally:
        sys.argv = saved_argv
        if saved_env is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = saved_env
