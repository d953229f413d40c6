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


def test_a_group_feed_takes_that_groups_labels_and_keeps_the_own_predictions_elsewhere() -> None:
    import torch

    from mtlfd.names import PRIMITIVES, affordance_scales

    a, n = len(AFFORDANCES), 4
    own = {"affordances": torch.full((n, a), 0.3), "presence_logits": torch.zeros(n, a),
           "primitive_logits": torch.zeros(n, len(PRIMITIVES))}  # fmt: skip
    items = {
        "affordances": torch.tensor(affordance_scales()).repeat(n, 1),
        "affordance_mask": torch.ones(n, a, dtype=torch.bool),
        "primitives": torch.ones(n, len(PRIMITIVES)),
    }
    lights = [AFFORDANCES.index(name) for name in probe.LABEL_GROUPS["lights"]]
    others = [i for i in range(a) if i not in lights]
    fed = probe.feed_override(own, items, "gt:lights", torch.Generator())
    assert torch.equal(fed["affordances"][:, lights], torch.ones(n, len(lights)))  # the labels, normalised
    assert torch.equal(fed["affordances"][:, others], own["affordances"][:, others])
    assert torch.equal(fed["presence"][:, others], torch.full((n, len(others)), 0.5))
    assert torch.equal(fed["primitives"], torch.full((n, len(PRIMITIVES)), 0.5))
    fed = probe.feed_override(own, items, "gt:primitives", torch.Generator())
    assert torch.equal(fed["primitives"], items["primitives"]) and torch.equal(
        fed["affordances"], own["affordances"]
    )
    assert probe.feed_override(own, items, "none", torch.Generator()) is None
