"""``experiments/traffic_levers/steer_probe.py``: the steer's error and change under each intervention."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures_scripts import load_script

probe = load_script("experiments/traffic_levers/steer_probe.py")


def test_a_steer_that_follows_the_labels_is_exact_under_gt_and_moves_from_its_own() -> None:
    expert = np.array([0.0, 0.5, -0.6, 0.1], np.float32)
    own = np.zeros((4, 3), np.float32)
    told = own.copy()
    told[:, 0] = expert
    rows = probe.steer_rows({"p": {"none": own, "gt": told, "shuffle": own}}, expert)
    by_mode = {row["mode"]: row for row in rows}
    assert by_mode["gt"]["steer_mse"] == 0.0 and by_mode["none"]["steer_change"] == 0.0
    assert by_mode["none"]["steer_mse"] == pytest.approx(float((expert**2).mean()))
    assert by_mode["none"]["steer_mse_turning"] == pytest.approx((0.25 + 0.36) / 2)  # |steer| > 0.3 only
    assert by_mode["gt"]["steer_change"] == pytest.approx(float(np.abs(expert).mean()))
