"""The closed-loop runner on the real simulator: the expert reference, determinism, errors, outputs."""

from __future__ import annotations

import json
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from mtlfd import names
from mtlfd.eval.evaluate import training_data_spec, with_training_camera
from mtlfd.eval.policy import CheckpointError
from mtlfd.eval.runner import PolicySpec, run_suite, write_results
from mtlfd.eval.simlink import make_env, preflight, save_video
from mtlfd.eval.suites import build_suite
from mtlfd.plugins import load_builtins
from mtlfd.sim.config import DEFAULT_TOWN
from mtlfd.training.module import MTLfDModule

# Register the built-ins at import, before conftest snapshots the registries: an import inside a test
# would register them only until that test's restore, and a cached module never registers again.
load_builtins()

H, W = 36, 64
# Short episodes: straight one-goal routes with no traffic in the default town, 3 seeds.
SIM = {"town": dict(DEFAULT_TOWN), "max_time_s": 1000.0}
TOWNS = {"train": {}}
TRAFFIC = {"empty": {"n_vehicles": 0, "n_pedestrians": 0}, "regular": {"n_vehicles": 20, "n_pedestrians": 20}}

N_AFF = len(names.AFFORDANCES)


def _suite(sim: dict | None = None, cells=(("straight", "empty"),)):
    return build_suite("t", sim or SIM, TOWNS, TRAFFIC, cells=cells, seeds=(0, 1, 2), episodes=1)


@pytest.fixture(scope="module")
def small_camera_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = {
        "history": 3,
        "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 16]},
        "feature_dim": 64,
    }
    spec = {"history": 3, "height": H, "width": W, "camera": {"fov_deg": 100.0}}
    module = MTLfDModule(
        model={**model, "fusion": {"type": "attention"}}, loss={"type": "full"}, data_spec=spec
    )
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(module)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    trainer.save_checkpoint(path)
    return path


def _camera(max_time_s: float) -> dict:
    """The checkpoint's camera; an untrained network wanders, so the env's time limit keeps episodes short."""
    rgb = {"type": "front_camera", "width": W, "height": H, "fov_deg": 100.0}
    return {**SIM, "max_time_s": max_time_s, "sensors": {"rgb": rgb}}


def test_expert_drives_straight_routes_to_the_goal(tmp_path: Path) -> None:
    results = run_suite(_suite(), PolicySpec("expert"), workers=1, progress=False)
    rows = results["episodes"]
    assert len(rows) == 3 and all(r["task"] == "straight" for r in rows)
    assert all(r["end_reason"] == "goal" and r["success"] == 1.0 for r in rows), [
        r["end_reason"] for r in rows
    ]
    assert all(r["distance_m"] > 0.8 * r["route_m"] for r in rows)
    overall = results["aggregate"][-1]
    assert overall["n_seeds"] == 3 and overall["success"]["mean"] == 1.0
    js, md = write_results(results, tmp_path)
    written = json.loads(js.read_text())
    assert written["aggregate"][-1]["driving_score"]["mean"] == pytest.approx(1.0)
    assert written["benchmark_version"] == 2
    assert written["traffic"] == [
        {"town": "train", "traffic": "empty", "road_km": 3.159, "n_vehicles": 0, "n_pedestrians": 0,
         "vehicle_capacity": 216}
    ]  # fmt: skip
    text = md.read_text()
    assert text.startswith("# Closed loop: expert on suite `t` (benchmark v2)")
    # Wilson, 3/3; 3 episodes detect a success difference of 0.93 from a rate of 1
    assert "| straight | empty | train | 3 | 3 | 0.93 | 1.000 [0.439, 1.000] |" in text
    assert "## Traffic per town" in text and "| train | empty | 3.16 | 0 | 0 | 0.0 | 0.0 | 216 |" in text
    assert all(r["timeout_s"] == pytest.approx(20.0 + r["route_m"] / (5 / 3.6)) for r in rows)  # NoCrash


class _Braking:
    """A policy that never leaves the start: full brake, every step."""

    def reset(self, env: object) -> None:
        pass

    def act(self, obs: object) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0], np.float32)


def test_a_stuck_episode_says_what_held_the_ego_and_whether_the_expert_would_go(tmp_path: Path) -> None:
    from mtlfd.eval.runner import run_episode

    suite = _suite({**SIM, "stuck_s": 2.0})
    spec = suite.episodes[0]
    row = run_episode(_Braking(), spec, make_env(spec.sim)).row
    assert row["end_reason"] == "stuck" and row["duration_s"] < 3.0
    # mid-block on an empty road nothing the camera shows holds it, and the expert drives on
    assert row["stuck_cause"] == "unseen" and row["stuck_expert_go"] is True
    assert row["stuck_cause_s"] == {"unseen": pytest.approx(row["duration_s"], abs=0.2)}
    expert = run_suite(_suite(), PolicySpec("expert"), workers=1, progress=False)
    stood = {(r["stuck_cause"], str(r["stuck_cause_s"]), r["stuck_expert_go"]) for r in expert["episodes"]}
    assert stood == {("", "{}", None)}
    _, md = write_results({**expert, "episodes": [*expert["episodes"], row]}, tmp_path)
    assert "## How the episodes end" in md.read_text()
    assert "| straight | empty | 3 | 0 | 0 | 1 | 0 | unseen 1 (1) |" in md.read_text()
    yielding = {**row, "stuck_cause": "junction", "stuck_cause_s": {"green_light": 30.0, "junction": 60.0}}
    _, md = write_results({**expert, "episodes": [row, yielding]}, tmp_path)
    assert "| 0 | 0 | 0 | 2 | 0 | junction 1 (1), unseen 1 (1); 1 stood at a green line |" in md.read_text()


def test_same_suite_checkpoint_and_seed_give_same_scores(small_camera_ckpt: Path) -> None:
    suite = _suite(_camera(max_time_s=10.0))
    spec = PolicySpec("checkpoint", str(small_camera_ckpt))
    first = run_suite(suite, spec, workers=1, progress=False)
    again = run_suite(suite, spec, workers=1, progress=False)  # a fresh policy and fresh envs
    assert first["episodes"] == again["episodes"]  # every metric of every episode
    assert first["aggregate"] == again["aggregate"]
    assert all(r["duration_s"] > 0 for r in first["episodes"])


@pytest.mark.slow
def test_scores_do_not_depend_on_the_worker_processes(small_camera_ckpt: Path) -> None:
    suite = _suite(_camera(max_time_s=10.0))
    spec = PolicySpec("checkpoint", str(small_camera_ckpt))
    serial = run_suite(suite, spec, workers=1, progress=False)
    parallel = run_suite(suite, spec, workers=2, progress=False)
    assert serial["episodes"] == parallel["episodes"]


def test_incompatible_camera_fails_before_any_episode(small_camera_ckpt: Path) -> None:
    spec = PolicySpec("checkpoint", str(small_camera_ckpt))
    with pytest.raises(CheckpointError, match="trained on 64x36 frames, not the 320x180 of the env camera"):
        preflight(spec, _suite())
    with pytest.raises(CheckpointError, match="does not exist"):
        preflight(PolicySpec("checkpoint", "nope.ckpt"), _suite())
    with pytest.raises(ValueError, match="checkpoint=PATH"):
        PolicySpec("checkpoint")


def test_video_overlay_of_a_learned_policy(small_camera_ckpt: Path, tmp_path: Path) -> None:
    written = []
    suite = build_suite(
        "v", _camera(max_time_s=4.0), TOWNS, TRAFFIC, cells=[("straight", "empty")], seeds=(0,), episodes=1
    )
    run_suite(
        suite,
        PolicySpec("checkpoint", str(small_camera_ckpt)),
        video_episodes=1,
        progress=False,
        on_result=lambda r: written.extend(save_video(r, tmp_path)),
    )
    assert len(written) == 1 and written[0].stat().st_size > 10_000


def test_red_light_and_distance_facts_come_from_the_world() -> None:
    env = make_env({**SIM, "n_vehicles": 0, "n_pedestrians": 0})
    from mtlfd.eval.simlink import StepTracker

    _, info = env.reset(seed=3)
    tracker = StepTracker(env, info)
    _, _, _, _, info = env.step(np.array([0.0, 1.0, 0.0], np.float32))
    facts = tracker.facts(info)
    assert facts.dt == pytest.approx(1 / 6) and facts.collision is None and not facts.red_light
    assert 0.0 < facts.distance < 1.0  # from standstill at A_MAX for 1/6 s


def test_route_probe_matches_the_reset_route() -> None:
    from mtlfd.eval.simlink import route_turns, route_turns_for_seed

    env = make_env({**SIM, "n_vehicles": 0, "n_pedestrians": 0, "n_goals": 1})
    for seed in range(5):
        probed = route_turns_for_seed(env, seed)
        env.reset(seed=seed)
        assert route_turns(env) == probed


def test_entering_a_junction_on_red_is_an_infraction() -> None:
    from types import SimpleNamespace

    from mtlfd.eval.simlink import StepTracker
    from mtlfd.sim.state import GREEN, RED

    # lane 0: a signalled road lane; lane 1: the junction connector after it (its state = the movement's)
    world = SimpleNamespace(
        town=SimpleNamespace(is_connector=np.array([False, True])), lights=np.array([GREEN, RED])
    )
    env = SimpleNamespace(unwrapped=SimpleNamespace(world=world, cfg=SimpleNamespace(record_hz=6.0)))

    def info(lane: int, x: float) -> dict:
        return {
            "privileged": {"ego_pose": np.array([x, 0.0, 0.0, 5.0]), "lane": lane},
            "events": {"collision": "", "offroad": False, "goal": False},
            "affordances": np.zeros(N_AFF),
            "route_completion": 0.1,
        }

    tracker = StepTracker(env, info(0, 0.0))
    assert not tracker.facts(info(0, 1.0)).red_light  # approaching a red movement
    entering = tracker.facts(info(1, 2.0))
    assert entering.red_light and entering.distance == pytest.approx(1.0)
    assert not tracker.facts(info(1, 3.0)).red_light  # one infraction per crossing
    world.lights = np.array([GREEN, GREEN])
    tracker = StepTracker(env, info(0, 0.0))
    world.lights = np.array([RED, RED])  # turned red during the step the ego crossed: legal
    assert not tracker.facts(info(1, 1.0)).red_light


def test_evaluation_drives_with_the_camera_the_checkpoint_was_trained_on(small_camera_ckpt: Path) -> None:
    sim = {**SIM, "sensors": {"rgb": {"type": "front_camera", "width": 320, "height": 180, "fov_deg": 90.0}}}
    spec = training_data_spec(PolicySpec("checkpoint", str(small_camera_ckpt)))
    rgb = with_training_camera(sim, spec)["sensors"]["rgb"]
    assert (rgb["width"], rgb["height"], rgb["fov_deg"], rgb["type"]) == (W, H, 100.0, "front_camera")
    assert sim["sensors"]["rgb"]["width"] == 320  # the caller's config is not modified


def test_results_name_the_expert_type_that_drove() -> None:
    from mtlfd.eval.runner import PolicySpec

    assert PolicySpec("expert").label == "expert"
    assert PolicySpec("expert", expert={"type": "rule_based", "version": 6}).label == "expert"
    assert PolicySpec("expert", expert={"type": "cautious"}).label == "expert (cautious)"
