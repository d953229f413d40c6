"""mtlfd.sources: a job refuses to start workers once the code under it has changed."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from mtlfd import sources
from mtlfd.cli.errors import UserError, checking
from mtlfd.eval import runner


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "mtlfd"
    shutil.copytree(sources.PACKAGE_DIR, root, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_the_fingerprint_follows_an_edit_and_nothing_else(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    before = sources.fingerprint(root)
    assert sources.fingerprint(root) == before
    (root / "notes.txt").write_text("not code")  # only .py files count
    assert sources.fingerprint(root) == before
    target = root / "names.py"
    target.write_text(target.read_text() + "\n# edited\n")
    assert sources.fingerprint(root) != before
    sources.check_unchanged(sources.fingerprint(root), root)  # fine once the job started on the new code


def test_a_job_started_before_an_edit_stops_in_one_sentence(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    started = sources.fingerprint(root)
    target = root / "names.py"
    os.utime(target, ns=(target.stat().st_atime_ns, target.stat().st_mtime_ns + 1_000_000))
    with pytest.raises(
        sources.SourcesChangedError, match=f"the mtlfd sources in {root} changed since this job"
    ):
        sources.check_unchanged(started, root)
    with pytest.raises(UserError, match="start the same command again to resume"), checking():
        sources.check_unchanged(started, root)


def test_evaluation_workers_check_the_sources_before_they_start(monkeypatch: pytest.MonkeyPatch) -> None:
    runner._context()  # the checkout has not changed since this test process imported it
    monkeypatch.setattr(sources, "AT_IMPORT", "another version")
    with pytest.raises(sources.SourcesChangedError):
        runner._context()
