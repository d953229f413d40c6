"""``experiments/stop_go_labels/probe.py``: which label set explains the expert's braking."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fixtures_data import synthetic_episode
from fixtures_scripts import load_script

from mtlfd.data import store
from mtlfd.names import AFFORDANCES, BRAKE

probe = load_script("experiments/stop_go_labels/probe.py")
HAZARD = AFFORDANCES.index("hazard_stop")


def _demos(root: Path) -> Path:
    """Four episodes where the expert brakes hard exactly when ``hazard_stop`` is 1."""
    store.create_store(
        root, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    for index in range(4):
        episode = synthetic_episode(400, seed=index)
        hazard = np.random.default_rng(index).uniform(size=400) < 0.4
        episode["affordances"][:, HAZARD] = hazard
        episode["affordance_mask"][:, HAZARD] = True
        episode["controls"][:, BRAKE] = np.where(hazard, 1.0, 0.0)
        store.write_episode(root, index, episode, {"seed": index})
    store.refresh_card(root)
    return root


def test_a_label_that_explains_the_brake_lifts_the_probe_above_the_paper_set(tmp_path: Path) -> None:
    results = probe.run(_demos(tmp_path / "demos"), seeds=1, epochs=150)
    rows = {row["labels"]: row for row in results["rows"]}
    assert set(rows) == set(probe.label_sets()) and rows["stop_go"]["columns"] == len(AFFORDANCES)
    recall = {
        name: row["groups"]["hard brake"][0] / row["groups"]["hard brake"][1] for name, row in rows.items()
    }
    assert recall["stop_go"] > 0.95 and recall["paper + hazard_stop"] > 0.95
    assert recall["paper"] < 0.8  # the paper's 13 are noise here
    assert probe.auroc(np.array([0.9, 0.8]), np.array([0.1, 0.2])) == 1.0
    assert probe.auroc(np.array([0.5, 0.5]), np.array([0.5])) == 0.5
    assert rows["stop_go"]["auc"]["brake vs not, moving (AUC)"][0] > 0.95
    assert results["frames"] == {"train": 800, "test": 800}
    assert "| paper + hazard_stop | 14 |" in probe.markdown(results)
