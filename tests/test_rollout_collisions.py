"""``experiments/traffic_cell/rollout_collisions.py``: beta-0 collision rollouts classified by the
expert's last brake."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from fixtures_data import make_synthetic_store, synthetic_episode
from fixtures_scripts import load_script

from mtlfd.data import store
from mtlfd.names import AFFORDANCES, BRAKE
from mtlfd.paths import REPO_ROOT

SCRIPT = REPO_ROOT / "experiments" / "traffic_cell" / "rollout_collisions.py"
LEAD = AFFORDANCES.index("lead_distance")


def _episode(brake_from: int | None, lead_m: float | None, length: int = 40) -> dict[str, np.ndarray]:
    """An episode whose expert brakes fully from ``brake_from`` on (None: never) while the car brakes
    0.2, with a lead vehicle ``lead_m`` ahead (None: none)."""
    arrays = synthetic_episode(length, seed=length)
    arrays["controls"][:, BRAKE] = 0.0
    arrays["executed"][:, BRAKE] = 0.2
    if brake_from is not None:
        arrays["controls"][brake_from:, BRAKE] = 1.0
    arrays["affordance_mask"][:] = False
    arrays["affordance_mask"][:, LEAD] = lead_m is not None
    arrays["affordances"][:, LEAD] = 50.0 if lead_m is None else lead_m
    return arrays


def _run(root: Path) -> Path:
    """A run folder: a demonstration, and rollouts of which two (beta 0) are collisions to classify."""
    data = root / "data"
    store.create_store(
        data, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    rollout = {"source": "dagger", "iteration": 3, "beta": 0.0}
    episodes = [
        (_episode(30, 20.0), {"done_reason": "collision"}),  # demonstration: not counted
        (_episode(30, 20.0), {**rollout, "done_reason": "collision"}),  # lead
        (_episode(None, None), {**rollout, "done_reason": "collision"}),  # unforeseen
        (_episode(30, 20.0), {**rollout, "done_reason": "goal"}),  # not a collision
        (_episode(30, 20.0), {**rollout, "beta": 0.5, "done_reason": "collision"}),  # expert drove too
        (_episode(30, 20.0), {**rollout, "iteration": 2, "done_reason": "collision"}),  # too early
    ]
    for index, (arrays, attrs) in enumerate(episodes):
        store.write_episode(data, index, arrays, {"seed": index, **attrs})
    store.refresh_card(data)
    return root


def test_the_brake_block_is_the_last_run_of_hard_brakes() -> None:
    start = load_script("experiments/traffic_cell/rollout_collisions.py").brake_block_start
    brake = np.array([1, 1, 0, 0, 1, 1, 1, 0, 1, 1], float)
    assert start(brake, window=3) == 8
    assert start(brake, window=4) == 8
    assert start(np.array([0, 1, 1, 1, 0, 0], float), window=2) is None
    assert start(np.array([0, 1, 1, 1, 0, 0], float), window=3) == 1


def test_collisions_are_classified_and_the_other_episodes_left_out(tmp_path: Path) -> None:
    out = tmp_path / "collisions"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", str(_run(tmp_path / "run")), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(out.with_suffix(".json").read_text())
    assert result["rollouts"] == 3  # the beta-0 rollouts of iterations >= 3
    assert sorted((e["episode"], e["class"]) for e in result["episodes"]) == [(1, "lead"), (2, "unforeseen")]
    lead = result["classes"]["lead"]
    assert lead["episodes"] == 1 and lead["block_frames"] == 10 and lead["lead_m"] == 20.0
    assert lead["expert_brake"] == 1.0 and abs(lead["executed_brake"] - 0.2) < 1e-6
    assert result["classes"]["unforeseen"] == {"episodes": 1, **dict.fromkeys(lead.keys() - {"episodes"})}
    assert "| lead | 1 | 10 |" in out.with_suffix(".md").read_text()


def test_a_folder_without_data_is_one_sentence(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode != 0
    assert f"{tmp_path / 'data'} does not exist" in done.stderr


def test_rollout_attrs_picks_rollouts_by_iteration_and_beta(tmp_path: Path) -> None:
    root = make_synthetic_store(tmp_path / "agg", [5])  # episode 0: a demonstration
    for index, (iteration, beta) in {10_000: (1, 0.5), 30_000: (3, 0.0), 40_000: (4, 0.5)}.items():
        attrs = {"seed": index, "source": "dagger", "iteration": iteration, "beta": beta}
        store.write_episode(root, index, synthetic_episode(5, seed=index), attrs)
    demos = store.DemoStore(root)
    rollout_attrs = load_script("experiments/traffic_cell/rollouts.py").rollout_attrs
    assert sorted(rollout_attrs(demos)) == [10_000, 30_000, 40_000]
    assert sorted(rollout_attrs(demos, from_iteration=3)) == [30_000, 40_000]
    assert list(rollout_attrs(demos, from_iteration=3, beta=0.0)) == [30_000]
    assert rollout_attrs(demos, beta=0.5)[40_000]["iteration"] == 4
