"""``model.idm_prior``: the expert's IDM brake on the predicted obstacle, as a control-path input."""

from __future__ import annotations

import inspect

import pytest
import torch

from mtlfd import names
from mtlfd.models import build_network
from mtlfd.models import idm_prior as prior
from mtlfd.models.mtlfd import check_model_config
from mtlfd.plugins import load_builtins
from mtlfd.sim import dynamics
from mtlfd.sim.expert import RuleBasedExpert

load_builtins("models")
torch.set_num_threads(1)
COL = {name: names.AFFORDANCES.index(name) for name in names.AFFORDANCES}
SCALES = torch.tensor(names.affordance_scales())


def _scene(n: int = 1, **raw: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised affordance values and presence for ``n`` frames with the given raw values present."""
    values, presence = torch.zeros(n, len(names.AFFORDANCES)), torch.zeros(n, len(names.AFFORDANCES))
    for name, value in raw.items():
        values[:, COL[name]] = value / SCALES[COL[name]]
        presence[:, COL[name]] = 1.0
    return values, presence


def test_the_constants_are_the_experts_and_the_simulators() -> None:
    defaults = inspect.signature(RuleBasedExpert.__init__).parameters
    assert tuple(defaults[k].default for k in ("a_max", "b_comf", "headway_s", "min_gap_m")) == (
        prior.A_MAX,
        prior.B_COMF,
        prior.HEADWAY_S,
        prior.MIN_GAP_M,
    )
    assert (prior.B_MAX, prior.LENGTH_M) == (dynamics.B_MAX, dynamics.LENGTH_M)
    assert set(prior.PRIOR_AFFORDANCES) <= set(names.LABEL_SETS["stop_go"])


def test_it_brakes_for_a_close_standing_lead_and_not_on_an_empty_road() -> None:
    speed = torch.tensor([8.0])
    close = prior.idm_prior_brake(*_scene(lead_distance=12.0, lead_speed=0.0), speed)
    far = prior.idm_prior_brake(*_scene(lead_distance=50.0, lead_speed=8.0), speed)
    empty = prior.idm_prior_brake(*_scene(), speed)
    assert close.shape == (1, 1) and float(close) == 1.0  # 7 m bumper gap at 8 m/s: full brake
    assert 0.0 < float(far) < 0.1
    assert float(empty) == 0.0


def test_a_red_light_brakes_and_a_green_one_does_not() -> None:
    speed = torch.tensor([6.0])
    red = prior.idm_prior_brake(*_scene(stop_line_distance=10.0, light_red=1.0), speed)
    green = prior.idm_prior_brake(*_scene(stop_line_distance=10.0, light_green=1.0), speed)
    assert float(red) > 0.5 and float(green) == 0.0


def test_presence_weights_the_lead() -> None:
    values, presence = _scene(2, lead_distance=20.0, lead_speed=0.0)
    presence[1, COL["lead_distance"]] = 0.25
    brake = prior.idm_prior_brake(values, presence, torch.tensor([6.0, 6.0]))
    torch.testing.assert_close(brake[1], brake[0] * 0.25)


def _cfg(**extra) -> dict:
    return {
        "history": 2,
        "encoder": {"type": "small_cnn", "channels": [8, 8, 16, 16, 16]},
        "fusion": {"type": "attention", "slots": 8},
        "feature_dim": 32,
        "labels": "stop_go",
        "heads": {
            "affordances": {"type": "mlp", "hidden": [16]},
            "presence": {"type": "mlp", "hidden": [16]},
            "primitives": {"type": "mlp", "hidden": [16]},
            "controls": {"type": "control", "hidden": [16]},
        },
        **extra,
    }


def _first_weight(net: torch.nn.Module) -> torch.Tensor:
    """The control head's first weight matrix (out, in)."""
    return next(p for p in net.control_head.parameters() if p.dim() == 2)


def test_the_control_head_reads_the_prior_of_its_inputs() -> None:
    """With idm_prior the control head is one input wider, and a phantom standing lead moves the
    controls through that input: zeroing its weight column makes the lead's distance change nothing
    more than the rest of the query does."""
    torch.manual_seed(0)
    plain = build_network(_cfg(control_input="predictions")).eval()
    net = build_network(_cfg(control_input="predictions", idm_prior=True)).eval()
    assert _first_weight(net).shape[1] == _first_weight(plain).shape[1] + 1
    frames, speed, command = torch.rand(1, 2, 3, 32, 48), torch.tensor([8.0]), torch.tensor([0])
    values, presence = _scene(lead_distance=12.0, lead_speed=0.0)
    override = {"affordances": values, "presence": presence, "primitives": torch.zeros(1, 8)}
    with torch.no_grad():
        before = net(frames, speed, command, aux_override=override)["controls"]
        _first_weight(net)[:, -1] = 0.0  # the prior's column
        after = net(frames, speed, command, aux_override=override)["controls"]
    assert not torch.allclose(before, after)


@pytest.mark.parametrize(
    ("extra", "needs"),
    [
        ({"control_input": "features"}, "control_input=predictions, both or split"),
        ({"control_input": "both", "labels": "paper"}, "model.labels=stop_go"),
        ({"control_input": "predictions", "heads": {"presence": None}}, "the presence head"),
    ],
)
def test_a_model_the_prior_cannot_read_is_refused_in_one_sentence(extra: dict, needs: str) -> None:
    cfg = _cfg(idm_prior=True)
    heads = {**cfg["heads"], **extra.pop("heads", {})}
    with pytest.raises(ValueError, match=r"model\.idm_prior=true needs") as error:
        check_model_config({**cfg, **extra, "heads": heads})
    assert needs in str(error.value) and "\n" not in str(error.value)
