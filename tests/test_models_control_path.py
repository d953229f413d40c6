"""The control path (``model.control_input``, ``aux_detach``, teacher forcing): what the controls read."""

from __future__ import annotations

import lightning.pytorch as pl
import pytest
import torch
from fixtures_training import synthetic_batch

from mtlfd import names
from mtlfd.models import build_network
from mtlfd.plugins import load_builtins
from mtlfd.training.losses import build_weights
from mtlfd.training.module import MTLfDModule, resolve_heads
from mtlfd.training.teacher_forcing import TeacherForcing, ground_truth_override

load_builtins("models")
torch.set_num_threads(1)

H, W, B = 32, 48, 4
N_AFF, N_PRIM = len(names.AFFORDANCES), len(names.PRIMITIVES)


def _cfg(**extra) -> dict:
    return {
        "history": 2,
        "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 16]},
        "fusion": {"type": "attention", "slots": 8},
        "feature_dim": 32,
        **extra,
    }


def _inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, 2, 3, H, W, generator=g), torch.rand(B, generator=g) * 8, torch.tensor([0, 1, 2, 3])


def _override(seed: int = 1) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "affordances": torch.rand(B, N_AFF, generator=g),
        "presence": torch.rand(B, N_AFF, generator=g),
        "primitives": torch.rand(B, N_PRIM, generator=g),
    }


def _encoder_grad(net, out) -> float:
    net.zero_grad()
    out["controls"].sum().backward()
    return float(sum(p.grad.abs().sum() for p in net.encoder.parameters() if p.grad is not None))


def test_predictions_path_reads_only_the_predictions() -> None:
    """With control_input=predictions, overriding the predictions fixes the controls: the frames no longer
    reach them (the encoder gets no gradient from the control loss under a full override)."""
    torch.manual_seed(0)
    net = build_network(_cfg(control_input="predictions")).eval()
    frames, speed, command = _inputs()
    other_frames = torch.rand_like(frames)
    override = _override()
    a = net(frames, speed, command, aux_override=override)
    b = net(other_frames, speed, command, aux_override=override)
    torch.testing.assert_close(a["controls"], b["controls"])
    assert not torch.allclose(a["affordances"], b["affordances"])  # the heads still see the frames
    assert _encoder_grad(net, net(frames, speed, command, aux_override=override)) == 0.0
    assert _encoder_grad(net, net(frames, speed, command)) > 0.0  # through its own predictions
    assert a["attention"].keys() == {"speed", "command"}


def test_features_path_is_the_paper_diagram() -> None:
    """control_input=features (the default) lets the frames reach the controls past an override."""
    torch.manual_seed(0)
    net = build_network(_cfg()).eval()
    frames, speed, command = _inputs()
    override = _override()
    a = net(frames, speed, command, aux_override=override)
    b = net(torch.rand_like(frames), speed, command, aux_override=override)
    assert not torch.allclose(a["controls"], b["controls"])


def test_both_path_adds_a_narrow_feature_residual() -> None:
    torch.manual_seed(0)
    net = build_network(_cfg(control_input="both", residual_width=8, residual_dropout=0.0)).eval()
    first = net.control_head.net[0]
    assert first.in_features == 2 * N_AFF + N_PRIM + 1 + len(names.COMMANDS) + 8
    frames, speed, command = _inputs()
    override = _override()
    a = net(frames, speed, command, aux_override=override)
    b = net(torch.rand_like(frames), speed, command, aux_override=override)
    assert not torch.allclose(a["controls"], b["controls"])  # the residual carries the frames
    assert _encoder_grad(net, net(frames, speed, command, aux_override=override)) > 0.0


def test_split_path_steers_on_features_and_brakes_on_predictions() -> None:
    """control_input=split: under a full override the pedals no longer depend on the frames, the steer
    still does; with aux_detach the pedal loss reaches neither the encoder nor the auxiliary heads,
    and the steer loss still trains the encoder."""
    torch.manual_seed(0)
    net = build_network(_cfg(control_input="split", aux_detach=True)).eval()
    assert net.control_head.net[0].in_features == net.fusion.control_dim
    assert net.pedal_head.net[0].in_features == 2 * N_AFF + N_PRIM + 1 + len(names.COMMANDS)
    frames, speed, command = _inputs()
    override = _override()
    a = net(frames, speed, command, aux_override=override)["controls"]
    b = net(torch.rand_like(frames), speed, command, aux_override=override)["controls"]
    torch.testing.assert_close(a[:, 1:], b[:, 1:])
    assert not torch.allclose(a[:, :1], b[:, :1])
    plain = net(frames, speed, command)["controls"]  # the override reaches the pedals, not the steer
    torch.testing.assert_close(a[:, :1], plain[:, :1])
    assert not torch.allclose(a[:, 1:], plain[:, 1:])

    def grads(column: int) -> tuple[float, float]:
        net.zero_grad()
        net(frames, speed, command)["controls"][:, column].sum().backward()
        total = [
            float(sum(p.grad.abs().sum() for p in part.parameters() if p.grad is not None))
            for part in (net.encoder, net.affordance_head)
        ]
        return total[0], total[1]

    assert grads(names.CONTROLS.index("brake")) == (0.0, 0.0)
    assert grads(names.CONTROLS.index("throttle")) == (0.0, 0.0)
    assert grads(names.CONTROLS.index("steer"))[0] > 0.0


def test_without_control_primitives_the_pedals_read_the_scene_only() -> None:
    """control_primitives=false: the pedal head is narrower by the 8 primitives, and overriding the
    primitives alone no longer moves the pedals (it still moves them with the default)."""
    torch.manual_seed(0)
    frames, speed, command = _inputs()
    primitives_only = {"primitives": _override()["primitives"]}
    for reads, width in ((True, 2 * N_AFF + N_PRIM + 1 + len(names.COMMANDS)), (False, 2 * N_AFF + 1 + 4)):
        net = build_network(_cfg(control_input="split", control_primitives=reads)).eval()
        assert net.pedal_head.net[0].in_features == width
        plain = net(frames, speed, command)["controls"][:, 1:]
        told = net(frames, speed, command, aux_override=primitives_only)["controls"][:, 1:]
        assert torch.allclose(plain, told) != reads


def test_aux_detach_stops_the_control_gradient_at_the_predictions() -> None:
    torch.manual_seed(0)
    for detach, reaches in ((False, True), (True, False)):
        net = build_network(_cfg(control_input="predictions", aux_detach=detach))
        net(*_inputs())["controls"].sum().backward()
        grad = sum(p.grad.abs().sum() for p in net.affordance_head.parameters() if p.grad is not None)
        assert (float(grad) > 0) == reaches, detach


def test_override_rows_replace_only_those_samples() -> None:
    torch.manual_seed(0)
    net = build_network(_cfg(control_input="predictions")).eval()
    inputs = _inputs()
    rows = torch.tensor([True, False, True, False])
    plain = net(*inputs)["controls"]
    full = net(*inputs, aux_override=_override())["controls"]
    mixed = net(*inputs, aux_override=_override(), override_rows=rows)["controls"]
    torch.testing.assert_close(mixed[rows], full[rows])
    torch.testing.assert_close(mixed[~rows], plain[~rows])


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (
            {"control_input": "labels"},
            "control_input='labels' is not one of features, predictions, both, split",
        ),
        ({"residual_width": 0}, "residual_width must be >= 1"),
        ({"teacher_forcing": 1.5}, "teacher_forcing is a probability"),
        ({"residual_dropout": -0.1}, "residual_dropout is a probability"),
    ],
)
def test_bad_control_path_settings_are_one_sentence(extra: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build_network(_cfg(**extra))


@pytest.mark.parametrize(
    "extra",
    [
        {"control_input": "predictions"},
        {"control_input": "both"},
        {"control_input": "split"},
        {"teacher_forcing": 0.5},
    ],
)
def test_reading_predictions_that_nothing_trains_is_refused(extra: dict) -> None:
    with pytest.raises(ValueError, match="the aux preset trains none of them"):
        resolve_heads(_cfg(**extra), build_weights({"type": "none"}))
    resolve_heads(_cfg(**extra), build_weights({"type": "full"}))  # fine with auxiliary losses


def test_teacher_forcing_noise_follows_the_prediction_error() -> None:
    batch = synthetic_batch(64, history=2, height=H, width=W)
    teacher = TeacherForcing(0.5, momentum=0.0)
    truth = ground_truth_override(batch)
    exact = {
        "affordances": truth["affordances"],
        "primitive_logits": torch.logit(truth["primitives"].clamp(1e-4, 1 - 1e-4)),
        "presence_logits": torch.logit(truth["presence"].clamp(1e-4, 1 - 1e-4)),
    }
    teacher.update(exact, batch)  # perfect predictions: no noise left
    noisy, rows = teacher.draw(batch)
    torch.testing.assert_close(noisy["affordances"], truth["affordances"], atol=1e-3, rtol=0)
    assert 10 < int(rows.sum()) < 54  # about half the rows
    off = {**exact, "affordances": truth["affordances"] + 0.5}
    teacher.update(off, batch)
    rms = teacher.rms()["affordances"]
    torch.testing.assert_close(rms, torch.full_like(rms, 0.5))
    noisy, _ = teacher.draw(batch)
    spread = (noisy["affordances"] - truth["affordances"])[truth["presence"] > 0].std()
    assert 0.4 < float(spread) < 0.6


def _empty_road_batch(n: int, with_lead: bool, seed: int) -> dict[str, torch.Tensor]:
    """Scenes of a straight empty road, or with a car standing 3-33 m ahead, and the expert's pedals:
    full brake when it stands within 12 m, throttle otherwise. The frames show the lead as their
    brightness (distance / 50; 0.9 for none), so the affordance heads can learn to see it."""
    batch = synthetic_batch(n, history=2, height=H, width=W, seed=seed)
    affordances = torch.tensor(names.affordance_scales()).repeat(n, 1)
    mask = torch.zeros(n, N_AFF, dtype=torch.bool)
    braking = torch.zeros(n, dtype=torch.bool)
    brightness = torch.full((n,), 0.9)
    if with_lead:
        lead = names.AFFORDANCES.index("lead_distance")
        distance = torch.rand(n, generator=torch.Generator().manual_seed(seed)) * 30 + 3
        brightness = distance / 50
        affordances[:, lead] = distance
        affordances[:, names.AFFORDANCES.index("lead_speed")] = 0.0
        mask[:, lead] = mask[:, names.AFFORDANCES.index("lead_speed")] = True
        braking = distance < 12
    batch.update(
        frames=brightness.view(n, 1, 1, 1, 1).expand(n, 2, 3, H, W).clone(),
        affordances=affordances,
        affordance_mask=mask,
        speed=torch.full((n,), 6.0),
        command=torch.zeros(n, dtype=torch.long),
        controls=torch.stack([torch.zeros(n), (~braking).float() * 0.6, braking.float()], 1),
        primitives=torch.zeros(n, N_PRIM),
    )
    return batch


@pytest.mark.parametrize(
    "path", [{"control_input": "predictions"}, {"control_input": "split", "aux_detach": True}]
)
def test_a_phantom_lead_makes_the_predictions_policy_brake(path: dict) -> None:
    """Trained with teacher forcing on scenes with and without a standing car ahead, a policy whose
    pedals read the predictions brakes (> 0.5) on an empty road when a lead at 8 m, 0 m/s is injected
    into its predictions, and drives on without it."""
    pl.seed_everything(0)
    module = MTLfDModule(
        _cfg(teacher_forcing=1.0, **path),
        {"type": "full"},
        {"_target_": "torch.optim.Adam", "lr": 3e-3},
    )
    optimizer = module.configure_optimizers()["optimizer"]
    for step in range(300):
        batch = _empty_road_batch(32, with_lead=step % 2 == 1, seed=step)
        optimizer.zero_grad()
        module.training_step(batch, step).backward()
        optimizer.step()
    net = module.net.eval()
    road = _empty_road_batch(B, with_lead=False, seed=999)
    phantom = ground_truth_override(road)
    lead = names.AFFORDANCES.index("lead_distance")
    phantom["affordances"][:, lead] = 8.0 / names.affordance_scales()[lead]
    phantom["affordances"][:, names.AFFORDANCES.index("lead_speed")] = 0.0
    phantom["presence"][:, lead] = phantom["presence"][:, names.AFFORDANCES.index("lead_speed")] = 1.0
    with torch.no_grad():
        clear = net(road["frames"], road["speed"], road["command"], aux_override=ground_truth_override(road))
        braking = net(road["frames"], road["speed"], road["command"], aux_override=phantom)
    brake = names.CONTROLS.index("brake")
    assert (braking["controls"][:, brake] > 0.5).all()
    assert (clear["controls"][:, brake] < 0.5).all()
    assert (
        float(module.teacher.rms()["affordances"][lead]) < 0.15
    )  # the noise shrank with the error (50 m -> < 7.5 m)
