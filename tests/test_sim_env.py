"""The gymnasium env and the demonstration iterator: spaces, frames, errors, determinism."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from mtlfd import names
from mtlfd.plugins import load_builtins
from mtlfd.sim.env import ENV_IDS, TownEnv, register_envs
from mtlfd.sim.rollout import MAX_AGENTS, StepRecord, demonstrate

load_builtins("sim")  # register at import: the conftest restores registries after every test
TINY = ENV_IDS["mtlfd/TownTiny-v0"]

N_AFF = len(names.AFFORDANCES)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes_on_every_registered_id(env_id):
    register_envs()
    register_envs()  # idempotent
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_frames_are_not_blank_and_change_as_the_ego_moves():
    env = TownEnv(TINY)
    obs, info = env.reset(seed=1)
    first = obs["rgb"].copy()
    assert first.std() > 5.0 and obs["rgb"].shape == (180, 320, 3)
    for _ in range(12):
        obs, *_ = env.step(np.array([0.0, 0.6, 0.0], np.float32))
    assert obs["speed"][0] > 2.0
    assert np.abs(obs["rgb"].astype(int) - first).mean() > 1.0
    bev = env.render()
    assert bev.dtype == np.uint8 and bev.std() > 5.0
    assert info["affordances"].shape == (N_AFF,) and info["affordance_mask"].dtype == bool


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"n_vehicles": -1}, "n_vehicles"),
        ({"n_pedestrians": -3}, "n_pedestrians"),
        ({"n_vehicles": 500}, "room for about"),
        ({"expert": {"type": "nobody"}}, "unknown expert"),
        ({"sensors": {"rgb": {"type": "lidar"}}}, "unknown sensor"),
        ({"sensors": {"rgb": {"type": "front_camera", "fov_deg": 180.0}}}, "fov_deg"),
        ({"colour": "red"}, "unknown sim config keys"),
        ({"traffic": {"idm": 1}}, "unknown traffic keys"),
        ({"lights": {"min_green_s": 20.0}}, "min_green_s"),
        ({"town": {**TINY["town"], "lanes": 0}}, "lanes must be >= 1"),
        ({"town": {**TINY["town"], "lanes": 3}}, "town.lanes=3 is not supported: use 1 or 2"),
        ({"traffic": {"lane_change_s": 0.0}}, "traffic.lane_change_s must be > 0"),
    ],
)
def test_bad_config_fails_with_one_clear_error_before_simulating(override, message):
    with pytest.raises(ValueError, match=message):
        TownEnv({**TINY, **override})


def test_demonstrate_yields_records_with_the_documented_fields():
    records = list(demonstrate({**TINY, "render": True}, seed=3, max_frames=6))
    assert len(records) == 6 and all(isinstance(r, StepRecord) for r in records)
    r = records[0]
    assert r.rgb.shape == (180, 320, 3) and r.rgb.dtype == np.uint8 and r.bev.shape[2] == 3
    assert r.controls.shape == (3,) and r.controls.dtype == np.float32 and r.executed.dtype == np.float32
    assert r.affordances.shape == (N_AFF,) and r.affordance_mask.shape == (N_AFF,)
    assert r.ego_pose.shape == (4,) and r.agents.shape == (MAX_AGENTS, 6)
    assert set(np.unique(r.agents[:, 0])) <= {0.0, 1.0, 2.0}
    assert [x.done_reason for x in records] == [""] * 5 + ["timeout"]
    assert records[1].time > records[0].time
    with pytest.raises(ValueError, match="max_frames"):
        demonstrate(TINY, seed=0, max_frames=0)


SCRIPT = textwrap.dedent(
    """
    import hashlib
    from mtlfd.sim.env import ENV_IDS
    from mtlfd.sim.rollout import demonstrate
    h = hashlib.sha256()
    for r in demonstrate(ENV_IDS["mtlfd/TownTiny-v0"], seed=11, max_frames=8):
        h.update(r.rgb.tobytes()); h.update(r.ego_pose.tobytes()); h.update(r.agents.tobytes())
    print(h.hexdigest())
    """
)


def _hash(records: list[StepRecord]) -> str:
    h = hashlib.sha256()
    for r in records:
        h.update(r.rgb.tobytes())
        h.update(r.ego_pose.tobytes())
        h.update(r.agents.tobytes())
    return h.hexdigest()


def test_same_seed_same_episode_within_and_across_processes():
    a = list(demonstrate(TINY, seed=11, max_frames=8))
    b = list(demonstrate(TINY, seed=11, max_frames=8))
    c = list(demonstrate(TINY, seed=12, max_frames=8))
    assert _hash(a) == _hash(b) != _hash(c)
    other = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    assert other.stdout.strip().splitlines()[-1] == _hash(a)


@pytest.mark.parametrize("name", ["default", "tiny"])
def test_sim_option_files_validate_and_default_matches_the_code(name):
    from omegaconf import OmegaConf

    from mtlfd.paths import REPO_ROOT
    from mtlfd.sim.config import SimConfig, get_town

    folder = REPO_ROOT / "conf" / "sim"
    cfg = OmegaConf.load(folder / f"{name}.yaml")
    base = OmegaConf.create()
    for entry in cfg.pop("defaults", []):
        if entry != "_self_":
            base = OmegaConf.merge(base, OmegaConf.load(folder / f"{entry}.yaml"))
    sim = SimConfig.from_mapping(OmegaConf.merge(base, cfg))
    if name == "default":  # the YAML spells out the code's defaults
        code = SimConfig.from_mapping({})
        assert dataclasses.replace(sim, town=code.town, expert=code.expert) == code
        assert get_town(sim.town).roads == get_town(code.town).roads
        assert get_town(sim.town).road_length_m == get_town(code.town).road_length_m
    else:
        assert sim.n_vehicles < 20 and sim.town["nx"] * sim.town["ny"] <= 6
