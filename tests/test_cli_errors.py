"""mtlfd.cli.errors: user errors are one sentence with exit code 2; bugs and --debug keep the trace."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mtlfd.cli import errors
from mtlfd.data.store import DatasetError
from mtlfd.paths import REPO_ROOT
from mtlfd.registry import RegistryError


def _raise(err: BaseException):
    def body():
        raise err

    return body


@pytest.mark.parametrize(
    "err",
    [errors.UserError("bad value"), DatasetError("bad value"), RegistryError("bad value")],
)
def test_user_errors_are_one_line_and_exit_2(err: BaseException, capsys, monkeypatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as stop:
        errors.run("mtlfd-x", _raise(err), [])
    assert stop.value.code == errors.EXIT_USER_ERROR == 2
    assert capsys.readouterr().err == "mtlfd-x: bad value\n"


def test_bugs_keep_their_traceback(monkeypatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(ZeroDivisionError):
        errors.run("mtlfd-x", lambda: 1 / 0, [])
    with pytest.raises(ValueError, match="a bug"):  # a ValueError outside validation is a bug too
        errors.run("mtlfd-x", _raise(ValueError("a bug")), [])


def test_validation_turns_plain_errors_into_user_errors() -> None:
    with (
        pytest.raises(errors.UserError, match=r"^data.batch_size must be >= 1$"),
        errors.checking("data"),
    ):
        raise ValueError("data.batch_size must be >= 1")  # names its section already: no prefix
    with pytest.raises(errors.UserError, match=r"^trainer: unknown key x$"), errors.checking("trainer"):
        raise KeyError("unknown key x")
    with pytest.raises(RuntimeError), errors.checking():
        raise RuntimeError("not a bad input")


@pytest.mark.parametrize("how", ["--debug", "HYDRA_FULL_ERROR"])
def test_debug_shows_the_trace(how: str, monkeypatch) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    if how == "HYDRA_FULL_ERROR":
        monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(errors.UserError):
        errors.run("mtlfd-x", _raise(errors.UserError("bad value")), [how] if how == "--debug" else [])


def test_hydra_option_lists_become_one_line() -> None:
    text = "In 'train': Could not find 'encoder/nope'\n\nAvailable options in 'encoder':\n\ta\n\tb\n"
    text += "Config search path:\n\tprovider=hydra"
    assert errors.message(ValueError(text)) == (
        "In 'train': Could not find 'encoder/nope'; Available options in 'encoder': a, b"
    )


def test_train_debug_flag_prints_the_traceback(tmp_path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("HYDRA_FULL_ERROR", None)
    args = [sys.executable, "train.py", "optimizer.lr=-1", "--debug", f"hydra.run.dir={tmp_path}"]
    run = subprocess.run(args, capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=120)
    assert run.returncode == 1 and "Traceback (most recent call last)" in run.stderr
    assert "optimizer.lr must be > 0, got -1" in run.stderr.splitlines()[-1]
