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
        gt["affordances"] * torch.tensor(names.affordance_scales()), batch["affordances"]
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
