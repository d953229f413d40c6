"""DART-style noise: it perturbs executed controls, in both directions, reproducibly, and never the label."""

from __future__ import annotations

import numpy as np
import pytest

from mtlfd.sim.noise import DartNoise, NoiseParams


def _run(params: NoiseParams, seed: int, steps: int = 3000):
    noise = DartNoise(params, np.random.default_rng(seed))
    clean = np.array([0.1, 0.4, 0.0], np.float32)
    out = [noise(clean, 1 / 6) for _ in range(steps)]
    return clean, np.array([e for e, _ in out]), np.array([f for _, f in out])


def test_noise_perturbs_executed_controls_both_ways_and_flags_it():
    clean, executed, flags = _run(NoiseParams(), 0)
    assert 0.02 < flags.mean() < 0.6
    diff = executed - clean
    assert (diff[flags] != 0).any(axis=1).mean() > 0.8
    assert (diff[~flags] == 0).all()
    assert (diff[:, 0] > 0.05).any() and (diff[:, 0] < -0.05).any()  # steer both ways
    assert (diff[:, 1] > 0.05).any() and (executed[:, 2] > 0.05).any()  # extra throttle and extra brake
    assert executed[:, 0].min() >= -1 and executed[:, 1:].min() >= 0 and executed.max() <= 1
    assert np.array_equal(clean, np.array([0.1, 0.4, 0.0], np.float32))  # the label is untouched


def test_noise_is_seeded_and_can_be_disabled():
    _, a, _ = _run(NoiseParams(), 5, 500)
    _, b, _ = _run(NoiseParams(), 5, 500)
    _, c, _ = _run(NoiseParams(), 6, 500)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    clean, off, flags = _run(NoiseParams(enabled=False), 0, 200)
    assert not flags.any() and (off == clean).all()


def test_bad_noise_ranges_raise():
    with pytest.raises(ValueError, match="duration_s"):
        NoiseParams(duration_s=(2.0, 1.0))
