"""DAgger as Learning by Cheating runs it: the beta schedule, collision tails left out, sampling by
control disagreement, rollouts in the suite's traffic. Every option is off by default."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fixtures_data import make_synthetic_store, synthetic_episode, tiny_sim_cfg
from omegaconf import OmegaConf
from test_dagger import SETTINGS, ConstantPolicy, NoBrakeExpert

from mtlfd.dagger import collect
from mtlfd.dagger.collect import INDEX_STRIDE, POLICY_CONTROLS, RolloutPlan, TrafficCell
from mtlfd.dagger.loop import DaggerConfig, DaggerRun, lbc_beta
from mtlfd.dagger.weights import AggregateDataModule, disagreement
from mtlfd.data import store
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.sampling import DISAGREEMENT, window_weights
from mtlfd.names import BRAKE, STEER

#: Seed 0 of the tiny town: a policy that never brakes rear-ends traffic at frame 188 (no takeovers).
COLLISION_SEED = 0


def _sim() -> dict:
    sim = tiny_sim_cfg()
    sim.update(render=False)  # the test policies and the expert read the world, not the camera
    return sim


def _record(root: Path, policy: object, index: int = INDEX_STRIDE, **plan: object) -> int:
    """Records rollout ``index`` (seed ``plan['seed_base'] + index``) with ``policy`` into ``root``."""
    sim = _sim()
    store.create_store(root, {"sim": sim})
    settings = {"iteration": 1, "beta": 0.0, "episodes": 1, "checkpoint": "unused", "seed_base": 0,
                "max_frames": 240, "safety": None, **plan}  # fmt: skip
    saved, collect._Worker.policy = collect._Worker.policy, policy
    try:
        return collect.record_rollout(
            str(root), sim, {"primitives": {}}, RolloutPlan(**settings), index, "digest"
        )
    finally:
        collect._Worker.policy = saved


def _compose(*overrides: str):
    from hydra import compose, initialize_config_dir

    from mtlfd.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose("dagger", overrides=list(overrides))


# ---- 1. LBC's beta schedule -------------------------------------------------------------------------
def test_lbc_schedule_gives_the_policy_lbcs_share_and_keeps_iteration_0_the_demonstrations() -> None:
    beta = lbc_beta(6)
    assert beta[0] == 1.0 and len(beta) == 6
    for k in range(1, 6):  # LBC's get_control: P(policy's control) = 0.5 + 0.5 * (1 - 0.95**k)
        assert 1.0 - beta[k] == pytest.approx(0.5 + 0.5 * (1 - 0.95**k))
    assert beta[1:] == pytest.approx((0.475, 0.45125, 0.4286875, 0.407253125, 0.38689046875))
    settings = DaggerConfig.from_mapping({**SETTINGS, "beta": "lbc", "iterations": 4})
    assert settings.beta == lbc_beta(4) and settings.steps == (20,) * 4


def test_lbc_schedule_from_the_command_line_overrides_the_beta_list() -> None:
    cfg = _compose("dagger.beta=lbc", "dagger.iterations=3", "dagger.steps=5")
    assert DaggerConfig.from_mapping(OmegaConf.to_container(cfg.dagger, resolve=True)).beta == lbc_beta(3)
    default = DaggerConfig.from_mapping(OmegaConf.to_container(_compose().dagger, resolve=True))
    assert default.beta == (1.0, 0.5, 0.0, 0.0)  # the recipes keep their lists
    off = (default.drop_before_collision_s, default.disagreement_weight, default.traffic_share)
    assert off == (None, None, None)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"beta": "lbd"}, "dagger.beta='lbd' must be a list of values in [0, 1] or 'lbc'"),
        ({"beta": "lbc"}, "dagger.beta=lbc needs dagger.iterations >= 1 (iteration 0 included), got None"),
        ({"beta": "lbc", "iterations": 0}, "dagger.beta=lbc needs dagger.iterations >= 1"),
        ({"iterations": 5}, "dagger.iterations=5 disagrees with the 3 values of dagger.beta"),
        ({"drop_before_collision_s": -1}, "dagger.drop_before_collision_s must be >= 0 or null, got -1"),
        (
            {"drop_before_collision_s": "soon"},
            "dagger.drop_before_collision_s must be >= 0 or null, got soon",
        ),
        ({"disagreement_weight": 0}, "dagger.disagreement_weight must be > 0 or null, got 0"),
        ({"disagreement_weight": float("nan")}, "dagger.disagreement_weight must be > 0 or null, got nan"),
        ({"traffic_share": 1.5}, "dagger.traffic_share must be in [0, 1] or null, got 1.5"),
    ],
)
def test_bad_lbc_settings_are_one_sentence(override: dict, message: str) -> None:
    with pytest.raises(ValueError) as err:
        DaggerConfig.from_mapping({**SETTINGS, **override})
    assert message in str(err.value)


def test_a_bad_lbc_setting_stops_the_cli_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from mtlfd.cli.dagger import main

    with pytest.raises(SystemExit) as exit_info:
        main(["dagger.drop_before_collision_s=-1", f"hydra.run.dir={tmp_path / 'run'}",
              f"data.path={tmp_path / 'demos'}"])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == "mtlfd-dagger: dagger.drop_before_collision_s must be >= 0 or null, got -1"
    assert not (tmp_path / "demos").exists()


def test_a_traffic_share_without_a_traffic_cell_stops_the_cli_in_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from mtlfd.cli.dagger import main

    with pytest.raises(SystemExit) as exit_info:
        main(["dagger.traffic_share=0.5", "suite.cells=[[straight,empty]]",
              f"hydra.run.dir={tmp_path / 'run'}", f"data.path={tmp_path / 'demos'}"])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "mtlfd-dagger: dagger.traffic_share=0.5 needs a suite cell with traffic, but suite 'tiny' drives "
        "none in its training town"
    )
    assert not (tmp_path / "demos").exists()


# ---- 2. collision tails are not aggregated ---------------------------------------------------------
@pytest.fixture(scope="module")
def collisions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same colliding rollout recorded whole and with its last second dropped."""
    roots = {name: tmp_path_factory.mktemp(name) / "data" for name in ("whole", "dropped")}
    seed = {"seed_base": COLLISION_SEED - INDEX_STRIDE}
    assert _record(roots["whole"], NoBrakeExpert(), **seed) == 188
    _record(roots["dropped"], NoBrakeExpert(), drop_before_collision_s=1.0, **seed)
    return roots


def test_a_collision_rollout_loses_exactly_its_last_seconds(collisions: dict[str, Path]) -> None:
    whole, dropped = store.DemoStore(collisions["whole"]), store.DemoStore(collisions["dropped"])
    assert whole.attrs(INDEX_STRIDE)["done_reason"] == "collision"
    frames = round(1.0 * _sim()["record_hz"])  # 6 frames at the tiny sim's 6 Hz
    assert dropped.lengths() == {INDEX_STRIDE: 188 - frames}
    attrs = dropped.attrs(INDEX_STRIDE)
    assert attrs["dropped_before_collision"] == frames and attrs["frames"] == 188 - frames
    assert attrs["policy_frames"] + attrs["expert_frames"] == 188 - frames  # counts follow the kept frames
    for key in ("speed", "controls", POLICY_CONTROLS):  # the kept frames are the first ones, unchanged
        np.testing.assert_array_equal(
            dropped.read(INDEX_STRIDE, key), whole.read(INDEX_STRIDE, key)[:-frames]
        )
    assert "dropped_before_collision" not in whole.attrs(INDEX_STRIDE)  # the option is off by default


def test_rollouts_without_a_collision_keep_every_frame_and_the_policys_proposals(tmp_path: Path) -> None:
    policy = ConstantPolicy((0.0, 0.0, 1.0))  # stands still: no collision within 12 frames
    assert _record(tmp_path / "data", policy, beta=0.5, max_frames=12, drop_before_collision_s=1.0) == 12
    demos = store.DemoStore(tmp_path / "data")
    attrs, noise = demos.attrs(INDEX_STRIDE), demos.read(INDEX_STRIDE, "noise")
    assert attrs["done_reason"] == "timeout" and attrs["dropped_before_collision"] == 0
    assert 0 < noise.sum() < 12  # both drove
    proposals = demos.read(INDEX_STRIDE, POLICY_CONTROLS)
    assert np.allclose(proposals, policy.controls)  # where the expert drove too
    np.testing.assert_array_equal(demos.read(INDEX_STRIDE, "executed")[noise], proposals[noise])


def test_a_rollout_that_would_keep_no_frame_is_not_written(tmp_path: Path) -> None:
    seed = {"seed_base": COLLISION_SEED - INDEX_STRIDE}
    assert _record(tmp_path / "data", NoBrakeExpert(), drop_before_collision_s=1000.0, **seed) == 0
    assert store.complete_episodes(tmp_path / "data") == {}


# ---- 3. sampling by control disagreement ------------------------------------------------------------
def test_a_policy_that_never_brakes_disagrees_by_the_experts_brake(collisions: dict[str, Path]) -> None:
    expert_brake = store.DemoStore(collisions["whole"]).read(INDEX_STRIDE, "controls")[:, BRAKE]
    assert expert_brake.max() > 0.5  # the expert braked hard before the crash
    np.testing.assert_allclose(disagreement(collisions["whole"]), expert_brake)


def _aggregate(root: Path, policy_brake: np.ndarray) -> Path:
    """One synthetic demonstration and one rollout of ``len(policy_brake)`` frames whose expert never
    brakes and whose policy brakes ``policy_brake``."""
    make_synthetic_store(root, [len(policy_brake)])
    arrays = synthetic_episode(len(policy_brake), seed=1)
    arrays["controls"][:, BRAKE] = 0.0
    proposals = np.zeros((len(policy_brake), 3), np.float32)
    proposals[:, BRAKE] = policy_brake
    store.write_episode(
        root, INDEX_STRIDE, {**arrays, POLICY_CONTROLS: proposals}, {"seed": 1, "source": "dagger"}
    )
    store.refresh_card(root)
    return root


def test_sampling_weights_rise_with_brake_disagreement(tmp_path: Path) -> None:
    brake = np.linspace(0.0, 1.0, 11, dtype=np.float32)
    root = _aggregate(tmp_path / "data", brake)
    dm = AggregateDataModule(
        str(root), history=2, batch_size=4, val_fraction=0.0, sampling={DISAGREEMENT: 3.0}
    )
    dm.setup()
    weights = dm.train_dataloader().sampler.weights.numpy()  # what training draws from
    demo, rollout = weights[:10], weights[10:]  # windows end at frames 1..10 of each episode
    assert demo.tolist() == [1.0] * 10  # no policy drove the demonstrations
    np.testing.assert_allclose(rollout, 1.0 + 3.0 * brake[1:], rtol=1e-6)
    assert (np.diff(rollout) > 0).all()


def test_the_disagreement_counts_the_controls_it_is_asked_to(tmp_path: Path) -> None:
    root = make_synthetic_store(tmp_path / "data", [6])
    arrays = synthetic_episode(6, seed=1)
    proposals = arrays["controls"].copy()
    proposals[:, BRAKE] += 0.25  # brakes 0.25 too hard
    proposals[:, STEER] += 1.5  # and steers 1.5 off: more than the cap
    store.write_episode(
        root, INDEX_STRIDE, {**arrays, POLICY_CONTROLS: proposals}, {"seed": 1, "source": "dagger"}
    )
    rollout = slice(6, 12)  # the demonstration's 6 frames come first
    np.testing.assert_allclose(disagreement(root)[rollout], 0.25, rtol=1e-6)
    np.testing.assert_allclose(disagreement(root, ("steer", "throttle", "brake"))[rollout], 1.0)
    assert disagreement(root, ("steer",))[:6].tolist() == [0.0] * 6  # no policy drove the demonstration
    with pytest.raises(
        ValueError, match=r"dagger\.disagreement_on=\['speed'\] must list controls of steer, "
    ):
        AggregateDataModule(str(root), history=2, batch_size=4, val_fraction=0.0, disagreement_on=["speed"])
    dagger = OmegaConf.to_container(_compose("dagger.disagreement_on=[]").dagger, resolve=True)
    with pytest.raises(ValueError, match=r"disagreement_on=\[\] must list controls"):
        DaggerConfig.from_mapping(dagger)


def test_disagreement_and_events_weigh_a_window_by_the_larger_weight() -> None:
    labels = {"controls": np.array([[0, 0, 0.5], [0, 0, 0], [0, 0, 0]], np.float32),
              DISAGREEMENT: np.array([0.2, 0.2, 1.0], np.float32)}  # fmt: skip
    weights = window_weights(labels, np.arange(3), {"brake": 2.0, DISAGREEMENT: 3.0})
    np.testing.assert_allclose(weights, [2.0, 1.6, 4.0])  # max(brake's 2, 1 + 3 * 0.2), 1.6, 1 + 3 * 1


def test_the_disagreement_needs_daggers_aggregate(tmp_path: Path) -> None:
    root = _aggregate(tmp_path / "data", np.zeros(8, np.float32))
    plain = DemoDataModule(str(root), history=2, batch_size=4, val_fraction=0.0, sampling={DISAGREEMENT: 1.0})
    plain.setup()
    with pytest.raises(
        ValueError, match=r"needs the policy's controls of every frame, .* dagger\.disagreement_weight"
    ):
        plain.train_dataloader()
    old = make_synthetic_store(tmp_path / "old", [8])
    # a rollout recorded before rollouts kept the policy's proposals
    store.write_episode(old, INDEX_STRIDE, synthetic_episode(8), {"seed": 1, "source": "dagger"})
    with pytest.raises(store.DatasetError, match=f"holds no {POLICY_CONTROLS}"):
        disagreement(old)


def test_the_disagreement_weight_reaches_the_iterations_training(tmp_path: Path) -> None:
    data = _aggregate(tmp_path / "data", np.full(8, 0.5, np.float32))
    val = make_synthetic_store(tmp_path / "val", [8])
    run = DaggerRun(
        _compose("dagger.disagreement_weight=2.0", "data.sampling={start: 4.0}"), tmp_path / "run"
    )
    train = run.train_cfg(1, data, val)
    assert dict(train.data.sampling) == {"start": 4.0, DISAGREEMENT: 2.0}
    dm = AggregateDataModule.from_cfg(OmegaConf.to_container(train.data, resolve=True))  # as DaggerRun.train
    dm.setup()
    ends = dm.train_set.ends
    events = window_weights(dm.train_set.labels, ends, {"start": 4.0})
    expected = np.where(ends >= 8, np.maximum(events, 1.0 + 2.0 * 0.5), events)  # the rollout: frames 8..15
    np.testing.assert_allclose(dm.train_dataloader().sampler.weights.numpy(), expected)
    assert dict(run.train_cfg(0, data, val).data.sampling) == {"start": 4.0}  # BC has no rollouts to weigh
    assert DaggerRun(_compose(), tmp_path / "run").train_cfg(1, data, val).data.sampling is None


# ---- 4. rollouts in the suite's traffic -------------------------------------------------------------
def test_traffic_share_picks_the_suites_traffic_cells_for_the_first_rollouts(tmp_path: Path) -> None:
    run = DaggerRun(
        _compose("dagger.traffic_share=0.5", "dagger.episodes=3"), tmp_path / "run", progress=False
    )
    plan = run.plan(1)
    assert plan.traffic == (TrafficCell("regular", 3, 7),)  # the tiny suite's traffic cell, tiny town
    assert plan.traffic_episodes == 2  # round(0.5 * 3)
    assert [plan.traffic_of(i) for i in plan.indices()] == [plan.traffic[0], plan.traffic[0], None]
    assert DaggerRun(_compose(), tmp_path / "run", progress=False).plan(1).traffic_episodes == 0
    empty_suite = _compose("dagger.traffic_share=0.5", "suite.cells=[[straight,empty]]")
    with pytest.raises(ValueError) as err:
        DaggerRun(empty_suite, tmp_path / "run", progress=False)
    assert str(err.value) == (
        "dagger.traffic_share=0.5 needs a suite cell with traffic, but suite 'tiny' drives none in its "
        "training town"
    )


def test_traffic_cells_are_the_first_towns_tiers_with_agents_taken_in_turn() -> None:
    rows = [
        {"town": "train", "traffic": "empty", "n_vehicles": 0, "n_pedestrians": 0},
        {"town": "train", "traffic": "regular", "n_vehicles": 22, "n_pedestrians": 54},
        {"town": "train", "traffic": "paper", "n_vehicles": None, "n_pedestrians": 140},
        {"town": "heldout", "traffic": "dense", "n_vehicles": 109, "n_pedestrians": 272},
    ]
    cells = collect.traffic_cells(rows)
    assert cells == (TrafficCell("regular", 22, 54), TrafficCell("paper", 120, 140))  # None: the sim default
    plan = RolloutPlan(1, 0.0, 4, "unused", 0, None, None, traffic=cells, traffic_episodes=3)
    assert [plan.traffic_of(i) for i in plan.indices()] == [cells[0], cells[1], cells[0], None]


def test_a_traffic_rollout_drives_with_the_cells_agents(tmp_path: Path) -> None:
    plan = {"episodes": 2, "beta": 1.0, "max_frames": 2, "traffic": (TrafficCell("regular", 3, 7),),
            "traffic_episodes": 1}  # fmt: skip
    indices = [INDEX_STRIDE, INDEX_STRIDE + 1]
    for index in indices:
        _record(tmp_path / "data", ConstantPolicy((0.0, 0.0, 1.0)), index=index, **plan)
    demos, sim = store.DemoStore(tmp_path / "data"), _sim()
    for index, want in zip(indices, [(3, 7), (sim["n_vehicles"], sim["n_pedestrians"])], strict=True):
        kinds = demos.read(index, "agents")[0, :, 0]  # every agent of the tiny town fits the 48 slots
        assert (int((kinds == 1).sum()), int((kinds == 2).sum())) == want
    assert demos.attrs(indices[0])["traffic"] == {"tier": "regular", "n_vehicles": 3, "n_pedestrians": 7}
    assert demos.attrs(indices[1])["traffic"] is None
