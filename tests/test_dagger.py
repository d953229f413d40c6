"""DAgger: who drives each step, takeovers, the aggregate dataset, settings checks, oversampling."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fixtures_data import make_synthetic_store, tiny_sim_cfg

from mtlfd.dagger import collect
from mtlfd.dagger.actor import MixingActor, Safety
from mtlfd.dagger.loop import DaggerConfig
from mtlfd.dagger.report import write_table
from mtlfd.data import store
from mtlfd.data.generate import record_episode
from mtlfd.data.sampling import window_weights
from mtlfd.names import PRIMITIVES


class ConstantPolicy:
    """A policy that always proposes the same controls (drives real episodes; no network needed)."""

    def __init__(self, controls: tuple[float, float, float]) -> None:
        self.controls = np.asarray(controls, np.float32)
        self.calls = 0

    def reset(self, env=None) -> None:
        self.calls = 0

    def act(self, obs) -> np.ndarray:
        self.calls += 1
        return self.controls


SETTINGS = {
    "beta": [1.0, 0.5, 0.0], "steps": [20], "episodes": 2, "max_frames": 30, "seed_base": 100,
    "mode": "finetune", "drive": "last", "workers": 1, "safety": None,
}  # fmt: skip


def _episode(actor, max_frames: int = 60) -> tuple[dict, dict]:
    sim = tiny_sim_cfg()
    sim.update(n_vehicles=0, n_pedestrians=0)
    return record_episode(sim, seed=3, max_frames=max_frames, annotators={"primitives": {}}, actor=actor)


def test_beta_one_executes_the_expert_and_beta_zero_the_policy() -> None:
    policy = ConstantPolicy((0.0, 0.0, 1.0))  # a policy that never moves
    arrays, _ = _episode(MixingActor(policy, beta=1.0), max_frames=30)
    assert np.array_equal(arrays["executed"], arrays["controls"])
    assert not arrays["noise"].any() and arrays["speed"][-1] > 1.0  # the expert drove off
    arrays, _ = _episode(MixingActor(policy, beta=0.0), max_frames=30)
    assert arrays["noise"].all() and np.allclose(arrays["executed"], policy.controls)
    assert arrays["speed"].max() < 0.1  # the policy kept it standing, yet the labels say "go"
    assert arrays["controls"][:, 1].max() > 0.2
    assert policy.calls == 30  # the policy sees every frame, whoever drives


def test_the_expert_takes_over_a_stalled_policy_and_hands_back() -> None:
    actor = MixingActor(ConstantPolicy((0.0, 0.0, 1.0)), beta=0.0, safety=Safety(stall_s=1.0, takeover_s=2.0))
    arrays, _ = _episode(actor, max_frames=60)
    assert actor.stats["takeovers"] >= 1 and actor.stats["takeover_reasons"].get("stall", 0) >= 1
    first_expert = int(np.argmin(arrays["noise"]))
    assert 5 <= first_expert <= 8  # 1 s of stall at 6 Hz, then the expert drives
    assert not arrays["noise"][first_expert : first_expert + 11].any()  # ~2 s takeover
    assert arrays["noise"][first_expert + 13 :].any()  # and the policy gets the wheel back
    assert arrays["speed"].max() > 1.0


def test_a_policy_leaving_its_lane_is_taken_over() -> None:
    actor = MixingActor(ConstantPolicy((1.0, 0.5, 0.0)), beta=0.0, safety=Safety(max_lateral_m=0.8))
    _, attrs = _episode(actor, max_frames=60)
    assert actor.stats["takeover_reasons"].get("off_lane", 0) >= 1
    assert attrs["done_reason"] not in ("offroad", "collision")  # the takeover saved the episode
    unsafe = MixingActor(ConstantPolicy((1.0, 0.5, 0.0)), beta=0.0, safety=None)
    _, attrs = _episode(unsafe, max_frames=60)
    assert attrs["done_reason"] in ("offroad", "collision")  # without it the rollout ends in the kerb


class NoBrakeExpert:
    """The expert's steering and throttle, never its brake: rear-ends what the expert would stop for."""

    def __init__(self) -> None:
        from mtlfd.eval.policy import ExpertPolicy

        self.expert = ExpertPolicy()

    def reset(self, env=None) -> None:
        self.expert.reset(env)

    def act(self, obs) -> np.ndarray:
        return self.expert.act(obs) * np.array([1.0, 1.0, 0.0], np.float32)


def test_a_policy_that_does_not_brake_where_the_expert_does_is_taken_over() -> None:
    sim = tiny_sim_cfg()
    sim.update(render=False)  # the expert reads the world, not the camera

    def drive(safety: Safety) -> tuple[dict, MixingActor]:
        actor = MixingActor(NoBrakeExpert(), beta=0.0, safety=safety)
        _, attrs = record_episode(sim, seed=0, max_frames=240, annotators={"primitives": {}}, actor=actor)
        return attrs, actor

    attrs, actor = drive(Safety())  # the rule is off by default
    assert attrs["done_reason"] == "collision" and actor.stats["takeovers"] == 0
    attrs, actor = drive(Safety(brake_gap=0.5))
    assert actor.stats["takeover_reasons"].get("late_brake", 0) >= 1
    assert attrs["done_reason"] != "collision"  # the expert braked in time, the rollout went on


def test_prepare_links_demos_and_holds_out_whole_last_episodes(tmp_path: Path) -> None:
    demos = make_synthetic_store(tmp_path / "demos", [40, 40, 40, 40, 20])
    data, val = collect.prepare(tmp_path / "run", demos, val_fraction=0.2)
    assert sorted(store.complete_episodes(data)) == [0, 1, 2]
    assert sorted(store.complete_episodes(val)) == [3, 4]  # 60 of 180 frames >= 20%
    assert all(p.is_symlink() for p in store.complete_episodes(data).values())
    assert store.read_card(data)["frames"] == 120 and store.read_card(val)["frames"] == 60
    assert store.read_card(data)["sources"] == {"expert": {"episodes": 3, "frames": 120}}
    collect.prepare(tmp_path / "run", demos, val_fraction=0.2)  # idempotent (a resumed run)
    assert sorted(store.complete_episodes(data)) == [0, 1, 2]
    rows = collect.source_statistics(data)
    assert rows == [{"source": "expert", "iteration": 0, "beta": 1.0, "episodes": 3, "frames": 120,
                     "policy_frames": 0, "takeovers": 0}]  # fmt: skip


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"beta": [1.0, 1.5]}, "dagger.beta=[1.0, 1.5] must be a non-empty list of values in [0, 1]"),
        ({"beta": [0.5, 0.0]}, "dagger.beta[0]=0.5 must be 1.0"),
        ({"steps": [10, 10]}, "one value >= 1 or one per iteration (3)"),
        ({"mode": "warm"}, "dagger.mode='warm' is not one of finetune, retrain"),
        ({"episodes": 0}, "dagger.episodes must be >= 1"),
        ({"typo": 1}, "unknown dagger settings ['typo']"),
        ({"safety": {"stall_s": -1.0}}, "dagger.safety.stall_s must be > 0"),
        ({"safety": {"brake_gap": 1.5}}, "dagger.safety.brake_gap must be in (0, 1]"),
        ({"start": "/nowhere.ckpt"}, "dagger.start=/nowhere.ckpt does not exist"),
    ],
)
def test_bad_settings_are_one_sentence(override: dict, message: str) -> None:
    with pytest.raises((ValueError, FileNotFoundError)) as err:
        DaggerConfig.from_mapping({**SETTINGS, **override})
    assert message in str(err.value)


def test_one_steps_value_applies_to_every_iteration() -> None:
    assert DaggerConfig.from_mapping(SETTINGS).steps == (20, 20, 20)


def test_oversampling_weights_rare_events() -> None:
    n = 6
    labels = {
        "speed": np.array([0.0, 0.0, 5.0, 5.0, 5.0, 5.0], np.float32),
        "controls": np.array([[0, 0.5, 0], [0, 0, 0.5], [0, 0.3, 0], [0, 0.3, 0], [0, 0, 0], [0, 0, 0]],
                             np.float32),
        "primitives": np.zeros((n, len(PRIMITIVES)), np.float32),
    }  # fmt: skip
    labels["primitives"][3, PRIMITIVES.index("turn_left")] = 1.0
    weights = window_weights(labels, np.arange(n), {"start": 4.0, "turn": 2.0, "brake": 3.0})
    assert weights.tolist() == [4.0, 3.0, 1.0, 2.0, 1.0, 1.0]
    assert window_weights(labels, np.arange(n), None).tolist() == [1.0] * n
    with pytest.raises(ValueError, match="unknown event 'starts'; valid: start, turn, halt, brake"):
        window_weights(labels, np.arange(n), {"starts": 2.0})


def test_iteration_table_and_plot(tmp_path: Path) -> None:
    rows = [
        {"iteration": 0, "beta": 1.0, "episodes_added": 10, "frames_added": 900, "frames_total": 900,
         "policy_fraction": 0.0, "takeovers": 0, "steps": 100, "val_control_mse": 0.03, "success": 0.5,
         "successes": 9, "episodes": 18, "route_completion": 0.7, "driving_score": 0.6},
        {"iteration": 1, "beta": 0.0, "episodes_added": 4, "frames_added": 300, "frames_total": 1200,
         "policy_fraction": 0.8, "takeovers": 3, "steps": 50, "val_control_mse": None,
         "success": float("nan"), "successes": 0, "episodes": 0, "route_completion": float("nan"),
         "driving_score": float("nan")},
    ]  # fmt: skip
    expert = {"episodes": [{"success": True}] * 18}
    paths = write_table(rows, tmp_path, expert)
    text = paths["markdown"].read_text()
    assert "9/18 = 0.50 [0.29, 0.71]" in text and "The expert on the same episodes: 18/18" in text
    assert paths["plot"].stat().st_size > 10_000
    assert paths["csv"].read_text().splitlines()[0].startswith("iteration,beta,episodes_added")
    assert json.dumps(rows[0])  # rows stay JSON-able


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "dagger.beta=[1.0,1.2]",
            "mtlfd-dagger: dagger.beta=[1.0, 1.2] must be a non-empty list of values in [0, 1]",
        ),
        ("dagger.start=/nowhere/last.ckpt", "mtlfd-dagger: dagger.start=/nowhere/last.ckpt does not exist"),
        ("suite=nosuch", "Available options in 'suite': nocrash, tiny, town"),
        (
            "dagger.select={first: 9, suites: {tiny: ['suite=tiny']}}",
            "mtlfd-dagger: dagger.select.first=9 must name one of the run's iterations, 0 to 3",
        ),
        ("dagger.select={first: 1, suites: {tiny: ['suite=nosuch']}}", "Available options in 'suite'"),
    ],
)
def test_bad_input_is_one_sentence_before_any_work(
    override: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mtlfd.cli.dagger import main

    with pytest.raises(SystemExit) as exit_info:
        main([override, f"hydra.run.dir={tmp_path / 'run'}", f"data.path={tmp_path / 'demos'}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "demos").exists() and not (tmp_path / "run" / "data").exists()  # nothing ran


def test_a_start_checkpoint_with_another_camera_is_refused(tmp_path: Path) -> None:
    import lightning.pytorch as pl
    import torch

    from mtlfd.cli.dagger import check_start_checkpoint
    from mtlfd.data.schema import SCHEMA_VERSION
    from mtlfd.eval.policy import CheckpointError
    from mtlfd.training.module import MTLfDModule

    model = {"history": 2, "encoder": {"type": "small_cnn", "channels": [8, 8, 8, 8, 8]}, "feature_dim": 32,
             "fusion": {"type": "attention"}}  # fmt: skip
    spec = {"history": 2, "height": 36, "width": 64, "camera": {"fov_deg": 100.0}}
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(MTLfDModule(model=model, loss={"type": "full"}, data_spec=spec))
    path = tmp_path / "start.ckpt"
    trainer.save_checkpoint(path)
    check_start_checkpoint(str(path), {"width": 64, "height": 36, "fov_deg": 100.0})  # its own camera: fine
    with pytest.raises(CheckpointError, match="trained on windows of 2 frames, not the 6 of the rollouts"):
        check_start_checkpoint(str(path), {"width": 64, "height": 36, "fov_deg": 100.0}, history=6)
    with pytest.raises(CheckpointError, match="trained on 64x36 frames, not the 128x72 of the rollouts"):
        check_start_checkpoint(str(path), {"width": 128, "height": 72, "fov_deg": 100.0})
    ckpt = torch.load(path, weights_only=True)
    ckpt["hyper_parameters"]["data_spec"]["schema_version"] = SCHEMA_VERSION - 1  # an older dataset's policy
    torch.save(ckpt, path)
    with pytest.raises(CheckpointError, match=f"schema v{SCHEMA_VERSION - 1}, not the v{SCHEMA_VERSION} of"):
        check_start_checkpoint(str(path), {"width": 64, "height": 36, "fov_deg": 100.0})
