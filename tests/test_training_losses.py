"""Eq. 3 and its presets: the right terms are zeroed, the mask is honoured, bad weights are refused."""

from __future__ import annotations

import pytest
import torch
from fixtures_training import synthetic_batch

from mtlfd import names
from mtlfd.models import build_network
from mtlfd.registries import AUX_PRESETS
from mtlfd.registry import RegistryError
from mtlfd.training.losses import (
    LossWeights,
    build_weights,
    control_objective,
    l2_parameters,
    l2_penalty,
    masked_affordance_mse,
    mtlfd_loss,
)

torch.set_num_threads(1)

N_AFF = len(names.AFFORDANCES)


@pytest.mark.parametrize(
    ("preset", "alpha", "beta", "presence"),
    [
        ("full", 0.1, 0.2, 0.1),
        ("none", 0.0, 0.0, 0.0),
        ("affordances", 0.1, 0.0, 0.1),
        ("primitives", 0.0, 0.2, 0.0),
    ],
)
def test_presets(preset: str, alpha: float, beta: float, presence: float) -> None:
    assert build_weights(preset) == LossWeights(alpha, beta, 1e-5, presence, speed=0.0, l2="all")
    assert build_weights({"type": preset, "speed": 0.05}).speed == 0.05  # the speed head's switch


def test_l2_weights_mode_skips_biases_and_norms() -> None:
    net = build_network({"history": 6, "encoder": {"type": "small_cnn"}, "fusion": {"type": "attention"}})
    every, weights = l2_parameters(net, "all"), l2_parameters(net, "weights")
    assert len(weights) < len(every) and all(p.dim() >= 2 for p in weights)
    bn = net.encoder.features[1]
    assert not any(p is bn.weight or p is bn.bias for p in weights)
    assert any(p is net.encoder.features[0].weight for p in weights)
    assert l2_penalty(weights) < l2_penalty(every)
    with pytest.raises(ValueError, match=r"aux\.l2='norms' is not one of all, weights"):
        build_weights({"type": "full", "l2": "norms"})


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_l2_penalty_equals_the_per_tensor_sum_of_squares_and_its_gradient_bit_for_bit(dtype) -> None:
    torch.manual_seed(0)
    net = build_network({"history": 6, "encoder": {"type": "small_cnn"}, "fusion": {"type": "attention"}})
    params = [p.detach().to(dtype).requires_grad_() for p in l2_parameters(net, "all")]
    frozen = torch.ones(3, requires_grad=False)  # skipped, as in the reference
    reference = torch.stack([p.float().pow(2).sum() for p in params]).sum()
    (reference * 0.37).backward()
    expected = [p.grad.clone() for p in params]
    for p in params:
        p.grad = None
    value = l2_penalty([*params, frozen])
    (value * 0.37).backward()
    assert value.dtype == torch.float32 and torch.equal(value, reference.detach())
    assert all(
        p.grad.dtype == dtype and torch.equal(p.grad, g) for p, g in zip(params, expected, strict=True)
    )


def test_total_is_the_weighted_sum_of_the_terms() -> None:
    torch.manual_seed(0)
    net = build_network(
        {"history": 6, "encoder": {"type": "small_cnn"}, "fusion": {"type": "concat"}, "feature_dim": 32}
    )
    batch = synthetic_batch(batch=3, height=32, width=32)
    out = net(batch["frames"], batch["speed"], batch["command"])
    for preset in AUX_PRESETS.names():
        w = build_weights(preset)
        t = mtlfd_loss(out, batch, w, net.parameters())
        expected = t["control"] + w.alpha * t["affordances"] + w.beta * t["primitives"] + w.gamma * t["l2"]
        expected = expected + w.presence * t["presence"]
        torch.testing.assert_close(t["loss"], expected)
        assert "speed" not in t  # no speed head in this network
    # with alpha = beta = 0 (and no L2 term, which alone would give every parameter a gradient) the
    # auxiliary heads' last layers get gradient only through the control path
    none = mtlfd_loss(out, batch, build_weights({"type": "none", "gamma": 0.0}), net.parameters())
    none["loss"].backward()
    for head in (net.affordance_head, net.primitive_head):
        assert float(head.net[-1].weight.grad.abs().sum()) > 0


def test_zero_weights_remove_the_auxiliary_gradients() -> None:
    out = {
        "controls": torch.zeros(2, 3, requires_grad=True),
        "affordances": torch.zeros(2, N_AFF, requires_grad=True),
        "primitive_logits": torch.zeros(2, 8, requires_grad=True),
    }
    batch = synthetic_batch(batch=2)
    mtlfd_loss(out, batch, LossWeights(0.0, 0.0, 0.0))["loss"].backward()
    assert out["affordances"].grad is None and out["primitive_logits"].grad is None
    assert out["controls"].grad.abs().sum() > 0


def test_presence_and_speed_terms_have_known_values() -> None:
    batch = synthetic_batch(batch=2)
    batch["affordance_mask"][:] = False
    batch["affordance_mask"][:, 0] = True
    batch["speed"] = torch.tensor([10.0, 0.0])
    logits = torch.full((2, N_AFF), -20.0)
    logits[:, 0] = 20.0  # confident and right everywhere
    out = {
        "controls": batch["controls"].clone(),
        "affordances": torch.zeros(2, N_AFF),
        "primitive_logits": torch.zeros(2, 8),
        "presence_logits": logits.requires_grad_(),
        "speed": torch.tensor([0.5, 0.5], requires_grad=True),  # 10 m/s in units of 20 m/s
    }
    t = mtlfd_loss(out, batch, LossWeights(0.0, 0.0, 0.0, presence=1.0, speed=2.0))
    assert t["presence"] < 1e-6
    torch.testing.assert_close(t["speed"], torch.tensor(0.125))  # (0 + 0.5^2) / 2
    torch.testing.assert_close(t["loss"], t["control"] + t["presence"] + 2.0 * t["speed"])
    t["loss"].backward()
    assert out["speed"].grad.abs().sum() > 0
    # weight 0: reported for the curves, but no gradient
    out["speed"].grad = None
    mtlfd_loss(out, batch, LossWeights(0.0, 0.0, 0.0, presence=1.0))["loss"].backward()
    assert out["speed"].grad is None


def test_affordance_loss_uses_only_valid_entries_in_normalised_units() -> None:
    scales = torch.tensor(names.affordance_scales())
    target = torch.full((1, N_AFF), 10.0)
    mask = torch.zeros(1, N_AFF, dtype=torch.bool)
    mask[0, 0] = True  # lead_distance = 10 m valid, everything else "nothing there"
    pred = target / scales
    pred[0, 1:] = 100.0  # wildly wrong where invalid: must not count
    assert masked_affordance_mse(pred, target, mask) == 0
    pred[0, 0] = 0.0
    torch.testing.assert_close(masked_affordance_mse(pred, target, mask), (10.0 / scales[0]) ** 2)
    assert masked_affordance_mse(pred, target, torch.zeros_like(mask)) == 0


def test_negative_or_unknown_weights_fail_with_one_sentence() -> None:
    with pytest.raises(ValueError, match=r"^loss weight alpha=-0.1 must be >= 0$"):
        build_weights({"type": "full", "alpha": -0.1})
    with pytest.raises(
        RegistryError, match="unknown aux preset 'half'; valid names: affordances, full, none, primitives"
    ):
        build_weights("half")


def _pedal_gradient(logit: float, target: float, form: str) -> float:
    """d(control objective)/d(brake logit) for one sample whose brake is sigmoid(logit)."""
    raw = torch.tensor([[0.0, 0.0, logit]], requires_grad=True)
    controls = torch.cat([torch.tanh(raw[:, :1]), torch.sigmoid(raw[:, 1:])], dim=1)
    control_objective(controls, torch.tensor([[0.0, 0.0, target]]), form).backward()
    return float(raw.grad[0, 2])


@pytest.mark.parametrize("logit", [-4.0, -12.0, -40.0])
def test_bce_pedals_pulls_a_missed_hard_brake_harder_than_the_mse_and_alike_at_one_half(logit: float) -> None:
    p = float(torch.sigmoid(torch.tensor(logit)))
    mse, bce = _pedal_gradient(logit, 1.0, "mse"), _pedal_gradient(logit, 1.0, "bce_pedals")
    assert mse == pytest.approx(2 * (p - 1) * p * (1 - p) / 3, rel=1e-4)  # vanishes as the sigmoid saturates
    assert bce == pytest.approx(0.5 * (p - 1) / 3, rel=1e-4)  # (p - y), halved, over the 3 controls
    assert _pedal_gradient(0.0, 1.0, "mse") == pytest.approx(_pedal_gradient(0.0, 1.0, "bce_pedals"))


def test_bce_pedals_changes_the_minimised_loss_and_reports_the_control_mse() -> None:
    net = build_network({"history": 6, "encoder": {"type": "small_cnn"}, "fusion": {"type": "attention"}})
    batch = synthetic_batch()
    outputs = net(batch["frames"], batch["speed"], batch["command"])
    mse, bce = (mtlfd_loss(outputs, batch, build_weights({"type": "full", "gamma": 0, "control": form}))
                for form in ("mse", "bce_pedals"))  # fmt: skip
    assert torch.equal(mse["control"], bce["control"])  # train/control stays the MSE
    assert not torch.allclose(mse["loss"], bce["loss"])
    assert torch.isfinite(bce["loss"]) and bce["loss"] > 0


def test_an_unknown_control_loss_is_one_sentence_with_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"aux\.control='l1' is not one of mse, bce_pedals"):
        build_weights({"type": "none", "control": "l1"})
