"""``experiments/traffic_levers/go_probe.py``: the stand-and-go groups by the last frame's labels."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from fixtures_scripts import load_script

from mtlfd.names import AFFORDANCES

probe = load_script("experiments/traffic_levers/go_probe.py")


def test_standing_frames_fall_in_the_group_of_their_light_and_the_experts_decision() -> None:
    a = len(AFFORDANCES)
    green, red, line = (AFFORDANCES.index(n) for n in ("light_green", "light_red", "stop_line_distance"))
    # go at a green line, hold at one, hold at a red one, go mid-block, moving, go far from a green line
    controls = np.array(
        [[0, 0.6, 0], [0, 0, 0.7], [0, 0, 0.6], [0, 0.4, 0], [0, 0.5, 0], [0, 0.5, 0]], np.float32
    )
    speed = np.array([0.0, 0.0, 0.1, 0.2, 5.0, 0.0], np.float32)
    values, mask = np.zeros((6, a), np.float32), np.zeros((6, a), bool)
    for row, light, metres in ((0, green, 6.0), (1, green, 3.0), (2, red, 2.0), (5, green, 40.0)):
        values[row, light], values[row, line], mask[row, [green, red, line]] = 1.0, metres, True
    labels = {"controls": controls, "speed": speed, "affordances": values, "affordance_mask": mask}
    dataset = SimpleNamespace(labels=labels, ends=np.arange(6))
    groups = probe.sample_groups(dataset, windows=10, seed=0)
    assert {name: list(indices) for name, (indices, _) in groups.items()} == {
        "go at a green line": [0],
        "hold at a green line": [1],
        "hold at a red line": [2],
        "go elsewhere": [3, 5],
    }
    row = probe.group_row(controls[[0, 3]], controls[[0, 3]], in_group=2)
    assert row["policy_goes"] == 1.0 and row["expert_brake"] == 0.0 and row["in_aggregate"] == 2
