"""An installed wheel (not an editable install) works: configs inside it, entry-point plugins found.

The slow test builds the wheel from a copy of the checkout, installs it into a fresh virtual
environment together with a small entry-point plugin, and runs ``mtlfd-train`` from a folder outside
any checkout: ``--cfg job`` and a 2-step training on a tiny dataset.

The new environment borrows this one's dependencies through a ``.pth`` line (so torch is not
installed again). ``--system-site-packages`` would not do that: a venv made from a venv's python
sees the *base* interpreter's packages, not the venv's. The ``.pth`` line adds only the folder, so
this environment's editable-install hook (a ``.pth`` inside it) is not run and the wheel's copy of
mtlfd is the one imported.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile
from pathlib import Path

import pytest
from fixtures_data import make_synthetic_store

from mtlfd.paths import REPO_ROOT

PLUGIN = {
    "pyproject.toml": """
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "mtlfd-tinyplug"
        version = "0.0.1"

        [project.entry-points."mtlfd.plugins"]
        tinyplug = "mtlfd_tinyplug"

        [tool.setuptools.package-data]
        mtlfd_tinyplug = ["conf/*/*.yaml"]
    """,
    "mtlfd_tinyplug/__init__.py": """
        from mtlfd.models.fusion.concat import ConcatFusion
        from mtlfd.registries import FUSIONS

        FUSIONS.register("tinyplug", ConcatFusion)
    """,
    "mtlfd_tinyplug/conf/fusion/tinyplug.yaml": """
        type: tinyplug
        embed_dim: 16
    """,
}


def _run(cmd: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MTLFD_", "PYTHON"))}
    env["OMP_NUM_THREADS"] = "1"
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)
    assert run.returncode == 0, f"{' '.join(cmd)}\n{run.stdout[-2000:]}\n{run.stderr[-3000:]}"
    return run


def _checkout_copy(dest: Path) -> Path:
    """The checkout's files as git sees them (tracked and new, not ignored): no build/ in the repo."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], capture_output=True, text=True, cwd=REPO_ROOT
    )
    assert listed.returncode == 0, listed.stderr
    for rel in listed.stdout.splitlines():
        source = REPO_ROOT / rel
        if source.is_file() and not rel.startswith(("docs/img/", "benchmarks/")):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / rel)
    return dest


@pytest.mark.slow
@pytest.mark.timeout(900)  # builds two wheels and a virtual environment: minutes on a busy machine
def test_wheel_installs_and_trains(tmp_path: Path) -> None:
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    src = _checkout_copy(tmp_path / "src")
    plugin = tmp_path / "plugin"
    for rel, text in PLUGIN.items():
        (plugin / rel).parent.mkdir(parents=True, exist_ok=True)
        (plugin / rel).write_text(textwrap.dedent(text).lstrip())
    dist = tmp_path / "dist"
    for project in (src, plugin):
        _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(project)], tmp_path)
    wheel = next(dist.glob("mtlfd-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {n.removeprefix("mtlfd/conf/") for n in names if n.startswith("mtlfd/conf/")}
    assert shipped == {str(p.relative_to(REPO_ROOT / "conf")) for p in (REPO_ROOT / "conf").rglob("*.yaml")}

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp_path)
    Path(purelib.stdout.strip(), "mtlfd_test_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    _run([*pip, "--python", str(python), "install", "--no-deps", "--no-index", *map(str, dist.glob("*.whl"))],
         tmp_path)  # fmt: skip

    work = tmp_path / "work"  # a folder outside any checkout, as a user's
    work.mkdir()
    where = _run([str(python), "-c", "import mtlfd.paths as p; print(p.config_dir())"], work)
    assert Path(where.stdout.strip()).is_relative_to(env_dir), where.stdout
    gym = "import gymnasium as gym, mtlfd; env = gym.make('mtlfd/TownTiny-v0'); "
    gym += "print(env.reset(seed=0)[0]['rgb'].shape)"
    assert (
        _run([str(python), "-c", gym], work).stdout.strip() == "(180, 320, 3)"
    )  # docs/simulator.md's one-liner
    train = str(env_dir / "bin" / "mtlfd-train")
    job = _run([train, "--cfg", "job", "fusion=tinyplug", "encoder=small_cnn"], work)
    assert "type: tinyplug" in job.stdout and "type: small_cnn" in job.stdout

    dataset = make_synthetic_store(tmp_path / "demos", [30, 30], height=36, width=64)
    run_dir = tmp_path / "run"
    _run([
        train, "fusion=tinyplug", "encoder=small_cnn", "encoder.channels=[8,8,8,8,8]", "model.feature_dim=16",
        f"data.path={dataset}", "data.generate=null", "data.batch_size=2", "data.val_fraction=0.2",
        "trainer=cpu", "trainer.max_steps=2", "trainer.val_check_interval=2",
        "trainer.enable_progress_bar=false", f"hydra.run.dir={run_dir}",
    ], work)  # fmt: skip
    assert json.loads((run_dir / "summary.json").read_text())["global_step"] == 2
