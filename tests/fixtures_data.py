"""Shared fixtures for the data tests (importable by other parts' tests).

``synthetic_episode`` makes StepRecord-shaped arrays for FORMAT tests only (shapes, chunking, errors,
window indexing); anything about driving uses :func:`real_dataset_path`, from the real simulator.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mtlfd import names
from mtlfd.data import store
from mtlfd.data.schema import AGENT_COLUMNS, AGENT_SLOTS, ARRAYS

#: The simulator settings of the real test dataset: the tiny town with a small camera.
REAL_EPISODES = 3
REAL_MAX_FRAMES = 40

N_AFF = len(names.AFFORDANCES)


def synthetic_episode(length: int, height: int = 18, width: int = 32, seed: int = 0) -> dict[str, np.ndarray]:
    """Schema-complete arrays of ``length`` frames; frame ``t`` has every pixel equal to ``t % 256``,
    so a test can tell which frames a window holds."""
    rng = np.random.default_rng(seed)
    t = np.arange(length)
    rgb = np.broadcast_to((t % 256).astype(np.uint8)[:, None, None, None], (length, height, width, 3))
    arrays = {
        "rgb": rgb.copy(),
        "bev": np.zeros((length, 16, 16, 3), np.uint8),
        "speed": t.astype(np.float32) * 0.1,
        "command": (t % 4).astype(np.int8),
        "controls": rng.uniform(0, 1, (length, 3)).astype(np.float32),
        "executed": rng.uniform(0, 1, (length, 3)).astype(np.float32),
        "noise": t % 5 == 0,
        "affordances": rng.uniform(0, 50, (length, N_AFF)).astype(np.float32),
        "affordance_mask": rng.uniform(size=(length, N_AFF)) > 0.5,
        "primitives": rng.uniform(size=(length, 8)) > 0.5,
        "ego_pose": rng.normal(size=(length, 4)).astype(np.float32),
        "lane_offset": np.zeros(length, np.float32),
        "yaw_rate": np.zeros(length, np.float32),
        "in_junction": np.zeros(length, bool),
        "manoeuvre": np.zeros(length, np.int8),
        "stop_reason": np.zeros(length, np.int8),
        "agents": np.zeros((length, AGENT_SLOTS, len(AGENT_COLUMNS)), np.float32),
        "time": (t / 6.0).astype(np.float32),
    }
    assert set(arrays) == set(ARRAYS)
    return arrays


def make_synthetic_store(root: Path, lengths: list[int], **kwargs: int) -> Path:
    """A dataset of synthetic episodes of the given lengths (format tests only)."""
    store.create_store(
        root, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    for index, length in enumerate(lengths):
        store.write_episode(root, index, synthetic_episode(length, seed=index, **kwargs), {"seed": index})
    store.refresh_card(root)
    return root


#: The small camera of the real test data (Hydra override syntax), so tests stay fast.
SMALL_CAMERA = "{type:front_camera,width:64,height:36,fov_deg:100.0}"
#: The simulator of the tests: ``conf/sim/tiny.yaml`` with the small camera.
SIM_OVERRIDES = ("sim=tiny", f"++sim.sensors.rgb={SMALL_CAMERA}")


def tiny_sim_cfg() -> dict:
    """``conf/sim/tiny.yaml`` composed through Hydra, with the small camera, as a plain dict."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from mtlfd.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("generate", overrides=list(SIM_OVERRIDES))
    return OmegaConf.to_container(cfg.sim, resolve=True)


def generate_cmd(root: Path, episodes: int, max_frames: int) -> list[str]:
    """The ``mtlfd-generate`` command line (a fresh interpreter) for a tiny-town dataset at ``root``."""
    return [
        sys.executable, "-m", "mtlfd.cli.generate", f"path={root}", *SIM_OVERRIDES,
        f"episodes={episodes}", "frames=null",
        f"max_frames={max_frames}", "progress=false",
        f"hydra.run.dir={root.parent / (root.name + '_hydra')}",
    ]  # fmt: skip


_REAL: dict[str, Path] = {}


def real_dataset_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small dataset from the real simulator (tiny town, small camera), made once per test session.

    Use it from a session fixture in your own test file::

        @pytest.fixture(scope="session")
        def real_dataset(tmp_path_factory):
            return real_dataset_path(tmp_path_factory)
    """
    if "root" not in _REAL:
        from mtlfd.data.generate import Plan, generate

        root = tmp_path_factory.mktemp("real") / "demos"
        generate(
            root, tiny_sim_cfg(), Plan(episodes=REAL_EPISODES, max_frames=REAL_MAX_FRAMES), progress=False
        )
        _REAL["root"] = root
    return _REAL["root"]
