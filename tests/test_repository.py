"""The repository as a newcomer reads it: no artefact-sized files in git, and links that resolve.

Git is not an artefact store (issue 25): a tracked file over :data:`MAX_BYTES` outside the docs'
images is compressed (``.json.gz``) or summarised before it is committed. Every relative link of a
tracked markdown page (README, ``docs/``, ``experiments/``, ``benchmarks/``) must name a file or
folder that exists, and a ``#fragment`` a heading of the page it points to, so that moving a page or
renaming a section cannot leave a reader at a dead end.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from mtlfd.paths import REPO_ROOT

#: The largest tracked file outside the image folders, in bytes (~200 kB).
MAX_BYTES = 200_000
#: Folders whose files may be larger: pictures the docs show.
IMAGE_DIRS = ("docs/img/",)
#: ``[text](target)`` links, images included; code spans are removed before matching.
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def tracked_files() -> list[str]:
    """Every file git tracks or would track (new, not ignored), relative to the repository root."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], capture_output=True, text=True, cwd=REPO_ROOT
    )
    assert listed.returncode == 0, listed.stderr
    return [rel for rel in listed.stdout.splitlines() if (REPO_ROOT / rel).is_file()]


def oversized(files: list[str], root: Path = REPO_ROOT, limit: int = MAX_BYTES) -> list[str]:
    """``path (bytes)`` of each file in ``files`` over ``limit`` bytes, image folders left out."""
    return [
        f"{rel} ({(root / rel).stat().st_size:,} bytes)"
        for rel in files
        if not rel.startswith(IMAGE_DIRS) and (root / rel).stat().st_size > limit
    ]


def anchor(heading: str) -> str:
    """GitHub's anchor for a markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of every heading of ``page`` outside fenced code blocks."""
    found, fenced = set(), False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("#"):
            found.add(anchor(line.lstrip("#")))
    return found


def broken_links(page: Path) -> list[str]:
    """The relative links of ``page`` whose file or heading does not exist, as ``target`` strings."""
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    broken = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        path, _, fragment = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists() or (fragment and dest.is_file() and fragment not in anchors(dest)):
            broken.append(target)
    return broken


def test_no_tracked_file_outside_images_is_over_200_kb() -> None:
    big = oversized(tracked_files())
    assert not big, f"over {MAX_BYTES:,} bytes (compress to .json.gz or summarise): {big}"


def test_the_size_check_sees_a_large_file_and_spares_images(tmp_path: Path) -> None:
    (tmp_path / "docs" / "img").mkdir(parents=True)
    (tmp_path / "big.json").write_bytes(b"0" * (MAX_BYTES + 1))
    (tmp_path / "docs" / "img" / "big.png").write_bytes(b"0" * (MAX_BYTES + 1))
    (tmp_path / "small.json").write_bytes(b"0" * MAX_BYTES)
    files = ["big.json", "docs/img/big.png", "small.json"]
    assert oversized(files, root=tmp_path) == [f"big.json ({MAX_BYTES + 1:,} bytes)"]


@pytest.mark.parametrize(
    "page",
    sorted(rel for rel in tracked_files() if rel.endswith(".md") and "/results/" not in rel),
)
def test_every_relative_link_resolves(page: str) -> None:
    assert not broken_links(REPO_ROOT / page), f"{page}: broken links {broken_links(REPO_ROOT / page)}"


def test_the_link_check_finds_a_missing_page_and_a_missing_heading(tmp_path: Path) -> None:
    (tmp_path / "a.md").write_text("# A page\n\n## The CPU recipe, `dagger=drive_cpu`\n")
    page = tmp_path / "b.md"
    page.write_text(
        "[ok](a.md) [ok](a.md#the-cpu-recipe-daggerdrive_cpu) [ok](#here) [web](https://x.org)\n"
        "`[code](nowhere.md)`\n\n## Here\n\n[gone](c.md) [no heading](a.md#nothing)\n"
    )
    assert broken_links(page) == ["c.md", "a.md#nothing"]
