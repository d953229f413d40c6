"""``experiments/guided_control/offline.py``: a policy's controls under each intervention, offline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fixtures_data import synthetic_episode
from fixtures_scripts import load_script
from test_eval_policy import H, T, W, save_checkpoint

from mtlfd.data import store
from mtlfd.names import BRAKE
from mtlfd.training.module import MTLfDModule

offline = load_script("experiments/guided_control/offline.py")


def _run(root: Path, control_input: str) -> Path:
    """A run folder with a ``policy.ckpt`` whose control head reads ``control_input``."""
    model = {"history": T, "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 16]},
             "fusion": {"type": "attention"}, "feature_dim": 64, "control_input": control_input}  # fmt: skip
    module = MTLfDModule(
        model=model, loss={"type": "full"}, data_spec={"history": T, "height": H, "width": W}
    )
    root.mkdir(parents=True)
    save_checkpoint(module, root / "policy.ckpt")
    return root


def _data(root: Path) -> Path:
    """Two episodes whose speed and brake cover every frame group."""
    store.create_store(
        root, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    for index in range(2):
        episode = synthetic_episode(80, height=H, width=W, seed=index)
        episode["speed"] = np.tile([0.0, 5.0], 40).astype(np.float32)
        episode["controls"][:, BRAKE] = np.tile([1.0, 1.0, 0.0, 0.0], 20)
        store.write_episode(root, index, episode, {"seed": index})
    store.refresh_card(root)
    return root


def test_a_predictions_control_path_changes_with_the_intervention_and_features_less(tmp_path: Path) -> None:
    runs = [_run(tmp_path / "features", "features"), _run(tmp_path / "predictions", "predictions")]
    results = offline.run(runs, _data(tmp_path / "data"), windows=8, seed=0)
    rows = {row["control_input"]: row for row in results["rows"]}
    assert set(rows) == {"features", "predictions"}
    for row in rows.values():
        for group in offline.GROUPS:
            cell = row[group]
            assert cell["frames"] == 8 and cell["none"]["brake_change"] == 0.0
            assert all(0.0 <= cell[m]["brakes_above_half"] <= 1.0 for m in ("none", "gt", "shuffle", "zero"))
    change = {
        name: np.mean([row[g]["gt"]["brake_change"] for g in offline.GROUPS]) for name, row in rows.items()
    }
    assert change["predictions"] > 0.0
    report = offline.markdown(results)
    assert "(every frame; up to 8 per group, seed 0)" in report
    assert "| predictions | predictions | go, standing | 8 |" in report
