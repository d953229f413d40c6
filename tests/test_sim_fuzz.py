"""A 10-episode slice of ``experiments/sim_fuzz/sim_fuzz.py``: random towns, densities, noise and
cameras, all clean."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures_scripts import load_script

from mtlfd.sim.config import SimConfig


def _fuzz():
    """The benchmark script as a module (``experiments/`` is not a package)."""
    return load_script("experiments/sim_fuzz/sim_fuzz.py")


def test_sampled_overrides_are_valid_configs() -> None:
    fuzz = _fuzz()
    base = fuzz.base_sim_cfg()
    rng = np.random.default_rng(7)
    for _ in range(20):
        over = fuzz.sample_overrides(rng)
        config = SimConfig.from_mapping(fuzz._merge(base, over))
        assert config.n_vehicles == over["n_vehicles"] and config.town["nx"] == over["town"]["nx"]


def test_non_finite_counts_float_arrays_only() -> None:
    fuzz = _fuzz()
    arrays = {"a": np.array([1.0, np.nan, np.inf]), "b": np.zeros(3, np.int8), "c": np.ones(2, np.float32)}
    assert fuzz.non_finite(arrays) == {"a": 2}


@pytest.mark.slow  # 10 short expert episodes: ~15 s
def test_ten_fuzzed_episodes_run_clean() -> None:
    summary = _fuzz().run(episodes=10, base_seed=1, progress=False)
    assert summary["exceptions"] == 0, summary["failures"]
    assert summary["non_finite_episodes"] == 0, summary["failures"]
    assert summary["frames"] >= 10 * 20 * 0.5  # episodes may end early (a crash), but not all at once


def test_fuzz_findings_stay_fixed() -> None:
    """The two failures the first fuzz run found: a 2x2 grid (one loop, lanes unreachable) is refused
    up front; a block near the minimum length (lanes under 40 m) no longer breaks the ego's start."""
    from mtlfd.sim.world import World

    fuzz = _fuzz()
    base = fuzz.base_sim_cfg()
    with pytest.raises(ValueError, match="at least 3x2"):
        SimConfig.from_mapping(fuzz._merge(base, {"town": {"nx": 2, "ny": 2}}))
    short = fuzz._merge(base, {"town": {"nx": 5, "ny": 4, "block_length": 60.0, "seed": 1429748780}})
    config = SimConfig.from_mapping(short)
    for seed in range(20):  # seed 2051872687 drew a 37 m lane: rng.uniform(10, 7) raised before the fix
        World(config, seed)
    World(config, 2051872687)
