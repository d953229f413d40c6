"""Interventions on the control path: the right values replace the auxiliary predictions, and a
network that reads only its auxiliary inputs is perfect with the ground truth and not otherwise."""

from __future__ import annotations

import pytest
import torch
from fixtures_training import synthetic_batch

from mtlfd import names
from mtlfd.eval.intervention import aux_override, derangement, intervention_control_mse
from mtlfd.models import build_network
from mtlfd.plugins import load_builtins

load_builtins("models")
torch.set_num_threads(1)


def test_overrides_hold_the_labels_shuffled_or_zeroed() -> None:
    batch = synthetic_batch(batch=5)
    gt = aux_override(batch, "gt")
    torch.testing.assert_close(
        gt["affordances"] * torch.tensor(names.affordance_scales()),
        batch["affordances"] * batch["affordance_mask"],  # 0 where nothing is there
    )
    assert torch.equal(gt["presence"], batch["affordance_mask"].float())
    assert torch.equal(gt["primitives"], batch["primitives"])
    shuffled = aux_override(batch, "shuffle", torch.Generator().manual_seed(3))
    rows = {tuple(r.tolist()) for r in gt["affordances"]}
    assert {tuple(r.tolist()) for r in shuffled["affordances"]} == rows  # same values ...
    assert not (shuffled["affordances"] == gt["affordances"]).all(1).any()  # ... none left in place
    assert all(float(v.abs().sum()) == 0 for v in aux_override(batch, "zero").values())
    assert aux_override(batch, "none") is None
    with pytest.raises(ValueError, match="intervention='truth' is not one of none, gt, shuffle, zero"):
        aux_override(batch, "truth")
    for n in (2, 3, 7):
        perm = derangement(n, torch.Generator().manual_seed(n))
        assert sorted(perm.tolist()) == list(range(n)) and not (perm == torch.arange(n)).any()


def test_a_network_guided_only_by_its_aux_inputs_is_exact_with_ground_truth() -> None:
    torch.manual_seed(0)
    net = build_network(
        {"history": 6, "encoder": {"type": "small_cnn"}, "fusion": {"type": "concat"}, "feature_dim": 32}
    ).eval()
    first = net.control_head.net[0]
    with torch.no_grad():
        first.weight[:, : net.fusion.obs_dim] = 0.0  # the controls now read only the auxiliary inputs
        first.weight[:, net.fusion.obs_dim :] *= 20.0  # ... and strongly
    batch = synthetic_batch(batch=8, height=32, width=32)
    with torch.no_grad():
        batch["controls"] = net(
            batch["frames"], batch["speed"], batch["command"], aux_override=aux_override(batch, "gt")
        )["controls"]
    mse = intervention_control_mse(net, [batch])
    assert mse["gt"] == pytest.approx(0.0, abs=1e-10)
    assert min(mse["none"], mse["shuffle"], mse["zero"]) > 1e-4
    with torch.no_grad():
        plain = net(batch["frames"], batch["speed"], batch["command"])["controls"]
    assert mse["none"] == pytest.approx(float(((plain - batch["controls"]) ** 2).mean()))
    with pytest.raises(ValueError, match="no validation batches"):
        intervention_control_mse(net, [])


# ---- closed loop ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def guided_checkpoint(tmp_path_factory: pytest.TempPathFactory):
    """A 64x36 checkpoint whose controls read only (and strongly) its auxiliary inputs."""
    from test_eval_policy import save_checkpoint

    from mtlfd.training.module import MTLfDModule

    torch.manual_seed(0)
    model = {"history": 3, "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 16]},
             "fusion": {"type": "concat"}, "feature_dim": 32}  # fmt: skip
    module = MTLfDModule(
        model=model, loss={"type": "full"}, data_spec={"history": 3, "height": 36, "width": 64}
    )
    first = module.net.control_head.net[0]
    with torch.no_grad():
        first.weight[:, : module.net.fusion.obs_dim] = 0.0
        first.weight[:, module.net.fusion.obs_dim :] *= 20.0
    return save_checkpoint(module, tmp_path_factory.mktemp("guided") / "last.ckpt")


def _drive(policy, steps: int = 12) -> tuple[list, list]:
    """Drives the tiny town for ``steps`` steps; returns the labels fed and the env's own affordances."""
    from fixtures_data import tiny_sim_cfg

    from mtlfd.eval.simlink import make_env

    env = make_env(tiny_sim_cfg())
    obs, info = env.reset(seed=3)
    policy.reset(env)
    fed, truth = [], []
    for _ in range(steps):
        fed.append(policy.labels(obs))
        truth.append((info["affordances"], info["affordance_mask"]))
        obs, _, terminated, truncated, info = env.step(policy.policy.act(obs))
        if terminated or truncated:
            break
    env.close()
    return fed, truth


def test_closed_loop_labels_are_the_worlds_and_change_the_controls(guided_checkpoint) -> None:
    import numpy as np

    from mtlfd.eval.intervention import InterventionPolicy
    from mtlfd.eval.policy import Policy

    policy = InterventionPolicy(Policy.from_checkpoint(guided_checkpoint), "gt")
    fed, truth = _drive(policy)
    assert len(fed) == 12
    for labels, (values, mask) in zip(fed, truth, strict=True):
        np.testing.assert_allclose(labels["affordances"][0], values)  # the generator's affordances
        assert np.array_equal(labels["affordance_mask"][0], mask)
        assert labels["primitives"].shape == (1, len(names.PRIMITIVES))
        assert labels["primitives"][0].sum() >= 1  # do_nothing when no other primitive holds
    obs = {"rgb": np.full((36, 64, 3), 90, np.uint8), "speed": np.array([3.0], np.float32), "command": 0}
    controls = {}
    for mode in ("gt", "zero"):
        wrapped = InterventionPolicy(Policy.from_checkpoint(guided_checkpoint), mode)
        _drive(wrapped, steps=2)  # bound to an env, the labels of its last state
        controls[mode] = wrapped.act(obs)
    assert not np.allclose(controls["gt"], controls["zero"])  # the control path reads what it is fed


def test_closed_loop_shuffle_feeds_older_frames_labels(guided_checkpoint) -> None:
    from mtlfd.eval import intervention
    from mtlfd.eval.policy import Policy

    policy = intervention.InterventionPolicy(Policy.from_checkpoint(guided_checkpoint), "shuffle")
    fed = []
    from fixtures_data import tiny_sim_cfg

    from mtlfd.eval.simlink import make_env

    env = make_env(tiny_sim_cfg())
    obs, _ = env.reset(seed=3)
    policy.reset(env)
    lag = round(intervention.SHUFFLE_LAG_S * env.unwrapped.cfg.record_hz)
    for _ in range(lag + 6):
        policy.act(obs)
        fed.append(len(policy.pool))
        obs, *_ = env.step([0.0, 0.6, 0.0])
    env.close()
    assert fed[-1] == lag + 6  # every frame's labels joined the pool
    drawn = policy._shuffled(policy.labels(obs))
    assert any(drawn is row for row in policy.pool[: len(policy.pool) - lag])  # an older frame's


def test_intervention_needs_a_checkpoint_and_a_known_mode() -> None:
    from mtlfd.eval.evaluate import policy_spec, run_copy_name
    from mtlfd.eval.runner import PolicySpec

    with pytest.raises(
        ValueError, match="intervention=gt feeds a network's control path: set checkpoint=PATH"
    ):
        policy_spec({"policy": "expert", "intervention": "gt", "device": "cpu"})
    with pytest.raises(ValueError, match="needs checkpoint=PATH"):
        PolicySpec("export", export="x", intervention="zero")
    with pytest.raises(ValueError, match="intervention='truth' is not one of none, gt, shuffle, zero"):
        PolicySpec("checkpoint", "x.ckpt", intervention="truth")
    assert PolicySpec("checkpoint", "x.ckpt", intervention="gt").label == "x.ckpt [intervention=gt]"
    assert run_copy_name("none") == "closed_loop.json" and run_copy_name("gt") == "closed_loop_gt.json"
