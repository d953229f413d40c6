"""``experiments/traffic_cell/control_fit.py``: every policy on every run's frames, grouped by the
expert's brake."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from fixtures_data import synthetic_episode
from fixtures_scripts import load_script
from test_eval_policy import H, W, _module, save_checkpoint

from mtlfd.data import store
from mtlfd.data.windows import frame_ids
from mtlfd.names import AFFORDANCES
from mtlfd.paths import REPO_ROOT

SCRIPT = REPO_ROOT / "experiments" / "traffic_cell" / "control_fit.py"


def _run(root: Path, seed: int) -> Path:
    """A run folder like ``mtlfd-dagger``'s: two demonstration episodes, two iteration-3 rollouts."""
    data = root / "data"
    store.create_store(
        data, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    for index, attrs in enumerate(
        [{}, {}, {"source": "dagger", "iteration": 3}, {"source": "dagger", "iteration": 3}]
    ):
        episode = synthetic_episode(30, height=H, width=W, seed=10 * seed + index)
        store.write_episode(data, index, episode, {"seed": index, **attrs})
    store.refresh_card(data)
    save_checkpoint(_module(), root / "policy.ckpt")
    return root


def test_rollout_mask_keeps_only_the_later_iterations(tmp_path: Path) -> None:
    demos = store.DemoStore(_run(tmp_path / "a", 0) / "data")
    _, starts = demos.load(["speed"])
    episode_index = frame_ids(list(demos.episodes), starts)["episode_index"]
    fit = load_script("experiments/traffic_cell/control_fit.py")
    assert fit.rollout_mask(demos, episode_index, None).all()
    assert fit.rollout_mask(demos, episode_index, 3).tolist() == [False] * 60 + [True] * 60
    assert not fit.rollout_mask(demos, episode_index, 4).any()


def test_every_policy_on_every_run_grouped_by_the_expert_brake(tmp_path: Path) -> None:
    runs = [_run(tmp_path / name, seed) for seed, name in enumerate(("a", "b"))]
    out = tmp_path / "fit"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", *map(str, runs), "--from-iteration", "3", "--windows", "4",
         "--probe", "--probe-frames", "40", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads(out.with_suffix(".json").read_text())["results"]
    assert sorted((r["policy"], r["data"], r["own"]) for r in results) == [
        (str(p), str(d), p == d) for p in runs for d in runs
    ]
    for r in results:
        hard, none = r["fit"]["hard_brake"], r["fit"]["no_brake"]
        assert 1 <= hard["frames"] <= 4 and hard["expert_brake"] >= 0.9
        assert 1 <= none["frames"] <= 4 and none["expert_brake"] <= 0.1
        assert 0.0 <= hard["policy_brakes_above_half"] <= 1.0
        # the probe is scored only on the other run's frames, with every input variant
        assert ("probe" in r) == (not r["own"])
        if "probe" in r:
            variants = {"control head", "ground truth", "predicted"} | {f"predicted {n}" for n in AFFORDANCES}
            assert set(r["probe"]["brake_above_half"]["hard_brake"]) == variants
            assert set(r["probe"]["perception"]["hard_brake"]) == set(AFFORDANCES)
            assert all(0.0 <= share <= 1.0 for share in r["probe"]["brake_above_half"]["no_brake"].values())
    report = out.with_suffix(".md").read_text()
    assert "| yes |" in report and "| predicted lead_speed |" in report


@pytest.mark.parametrize("loss", ["mse", "bce"])
def test_the_probe_learns_a_brake_rule_from_its_inputs(loss: str) -> None:
    fit = load_script("experiments/traffic_cell/control_fit.py")
    rng = np.random.default_rng(0)
    inputs = rng.uniform(size=(600, 30)).astype(np.float32)
    brake = (inputs[:, 0] < 0.3).astype(np.float32)  # "brake when the lead is near"
    probe = fit.fit_probe(inputs[:400], brake[:400], epochs=100, loss=loss)
    with torch.no_grad():
        held_out = probe(torch.from_numpy(inputs[400:])).squeeze(1).numpy() > 0.5
    assert (held_out == (brake[400:] > 0.5)).mean() > 0.9


def test_an_unknown_probe_loss_lists_the_valid_ones() -> None:
    fit = load_script("experiments/traffic_cell/control_fit.py")
    with pytest.raises(ValueError, match="unknown probe loss 'l1'; valid: mse, bce"):
        fit.fit_probe(np.zeros((4, 3), np.float32), np.zeros(4, np.float32), epochs=1, loss="l1")


def test_a_predicted_variant_replaces_only_its_affordance() -> None:
    fit = load_script("experiments/traffic_cell/control_fit.py")
    frames, width = 5, len(AFFORDANCES)
    labels = {
        "affordances": np.full((frames, width), 25.0, np.float32),
        "affordance_mask": np.ones((frames, width), bool),
        "speed": np.full(frames, 10.0, np.float32),
        "command": np.zeros(frames, np.int64),
    }
    dataset = SimpleNamespace(labels=labels, ends=np.arange(frames))
    predicted = {"affordances": np.zeros((frames, width), np.float32), "presence": np.zeros((frames, width))}
    variants = fit.probe_variants(dataset, np.arange(frames), predicted)
    truth, lead = variants["ground truth"], variants["predicted lead_distance"]
    changed = np.flatnonzero((truth != lead).any(axis=0))
    assert changed.tolist() == [0, width]  # lead_distance's value and its presence
    assert (variants["predicted"][:, : 2 * width] == 0).all()
    assert truth[0, 2 * width] == 0.5  # speed / SPEED_CAP_MS
    seen = fit.perception(dataset, np.arange(frames), predicted)["lead_distance"]
    assert seen == {"present": 1.0, "presence_recall": 0.0, "median_abs_error": 25.0}


def test_a_run_folder_without_a_policy_is_one_sentence(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode != 0
    assert f"{tmp_path / 'policy.ckpt'} does not exist" in done.stderr
