"""gymnasium's conventions: ``import mtlfd`` registers the ids, lightly; the docs' one-liners run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import tomllib

import mtlfd
from mtlfd.paths import REPO_ROOT
from mtlfd.sim.registration import ENTRY_POINT, ENV_IDS, register_envs

ONE_LINER = re.compile(r'^python -c "(import gymnasium.*)"$', re.M)


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter outside the repo, as a user would run it."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MTLFD_")}
    env["OMP_NUM_THREADS"] = "1"
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env, timeout=120
    )


def test_docs_one_liners_run(tmp_path: Path) -> None:
    lines = ONE_LINER.findall((REPO_ROOT / "docs" / "simulator.md").read_text())
    assert len(lines) >= 3, "docs/simulator.md lost its gymnasium one-liners"
    for code in lines:
        run = _python(code, tmp_path)
        assert run.returncode == 0, f"{code}\n{run.stderr}"


def test_import_registers_without_simulator_torch_or_plugins(tmp_path: Path) -> None:
    code = (
        "import sys, mtlfd, gymnasium as gym\n"
        "gym.register_envs(mtlfd)\n"
        "heavy = [m for m in ('torch', 'highway_env', 'lightning', 'mtlfd.sim.env', 'mtlfd.plugins') "
        "if m in sys.modules]\n"
        "plugins = [m for m in sys.modules if m.startswith('mtlfd_plugin_')]\n"
        "print(sorted(i for i in gym.registry if i.startswith('mtlfd/')), heavy, plugins)\n"
    )
    run = _python(code, tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == f"{sorted(ENV_IDS)} [] []"


def test_registration_is_idempotent_with_a_string_entry_point() -> None:
    register_envs()
    register_envs()
    gym.register_envs(mtlfd)
    for env_id in ENV_IDS:
        assert gym.spec(env_id).entry_point == ENTRY_POINT


def test_observation_can_hold_the_birds_eye_view() -> None:
    env = gym.make("mtlfd/TownTiny-v0", observe=["rgb", "bev"])
    obs, _ = env.reset(seed=3)
    assert set(obs) == {"rgb", "bev", "speed", "command"}
    assert obs["bev"].shape == env.observation_space["bev"].shape and obs["bev"].dtype == np.uint8
    assert obs["bev"].any(), "the bird's-eye view is rendered, not left black"
    assert env.observation_space.contains(env.step(env.action_space.sample())[0])
    assert "bev" not in gym.make("mtlfd/TownTiny-v0").observation_space.spaces


def test_observing_an_unknown_sensor_is_one_sentence() -> None:
    with pytest.raises(ValueError, match=r"names sensors \['lidar'\].*configured sensors: rgb, bev"):
        gym.make("mtlfd/TownTiny-v0", observe=["lidar"])


def test_pyproject_declares_no_dead_gymnasium_entry_point() -> None:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    assert "gymnasium.envs" not in project.get("entry-points", {})
