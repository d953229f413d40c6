"""The MT-LfD network: every registered encoder / fusion / head runs forward + backward; contracts hold."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from mtlfd import names
from mtlfd.models import build_network, count_parameters
from mtlfd.models.encoders.resnet import ResNetEncoder, inflate_stem
from mtlfd.models.mtlfd import DEFAULT_HEADS
from mtlfd.plugins import load_builtins, load_plugins
from mtlfd.registries import ENCODERS, FUSIONS, HEADS
from mtlfd.registry import RegistryError

load_builtins("models")
load_plugins()
torch.set_num_threads(1)

H, W, B = 32, 48, 2


def _inputs(history: int = 6, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, history, 3, H, W, generator=g), torch.tensor([2.0, 7.5]), torch.tensor([0, 3])


def _cfg(encoder: str = "small_cnn", fusion: str = "attention", history: int = 6, **extra) -> dict:
    return {
        "history": history,
        "encoder": {"type": encoder},
        "fusion": {"type": fusion},
        "feature_dim": 64,
        **extra,
    }


@pytest.mark.parametrize("encoder", ENCODERS.names())
def test_every_encoder_forward_backward(encoder: str) -> None:
    net = ENCODERS.build({"type": encoder}, in_channels=18)
    x = torch.rand(B, 18, H, W, requires_grad=True)
    out = net(x)
    assert out.shape == (B, net.out_dim)
    out.square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0


@pytest.mark.parametrize("fusion", FUSIONS.names())
def test_every_fusion_in_the_network(fusion: str) -> None:
    net = build_network(_cfg(fusion=fusion))
    out = net(*_inputs())
    assert out["controls"].shape == (B, len(names.CONTROLS))
    assert out["affordances"].shape == (B, len(names.AFFORDANCES))
    assert out["primitive_logits"].shape == (B, len(names.PRIMITIVES))
    sum(out[k].sum() for k in ("controls", "affordances", "primitive_logits")).backward()
    assert all(p.grad is not None for p in net.fusion.parameters())


def _attention_shape(net, frames: torch.Tensor) -> tuple[int, ...]:
    """The documented attention shape: (B, K) over slots, (B, h, w) over the encoder's grid."""
    if net.fusion.uses_spatial:
        x = (frames.flatten(1, 2) - net.mean) / net.std
        return (B, *net.encoder.forward_spatial(x).shape[2:])
    return (B, net.fusion.by_speed.slots)


@pytest.mark.parametrize("encoder", ENCODERS.names())
@pytest.mark.parametrize("fusion", FUSIONS.names())
def test_every_fusion_with_every_encoder_returns_its_attention(fusion: str, encoder: str) -> None:
    net = build_network(_cfg(encoder=encoder, fusion=fusion))
    frames, speed, command = _inputs()
    out = net(frames, speed, command)
    attention = out["attention"]
    if hasattr(net.fusion, "by_speed"):
        assert set(attention) == {"speed", "command", "affordances", "primitives"}
        shape = _attention_shape(net, frames)
        for weights in attention.values():
            assert weights.shape == shape
            torch.testing.assert_close(weights.flatten(1).sum(1), torch.ones(B))
    else:
        assert attention == {}
    loss = sum(
        out[k].square().mean() for k in ("controls", "affordances", "primitive_logits", "presence_logits")
    )
    loss.backward()
    assert all(p.grad is not None for p in net.fusion.parameters())
    assert net.encoder.in_channels == 18


@pytest.mark.parametrize("encoder", ENCODERS.names())
def test_spatial_map_pools_to_the_feature(encoder: str) -> None:
    net = ENCODERS.build({"type": encoder}, in_channels=18).eval()
    x = torch.rand(B, 18, H, W)
    with torch.no_grad():
        spatial = net.forward_spatial(x)
        assert spatial.shape[:2] == (B, net.spatial_dim)
        torch.testing.assert_close(spatial.mean((2, 3)), net(x))


@pytest.mark.parametrize("fusion", FUSIONS.names())
def test_the_control_head_uses_the_auxiliary_predictions(fusion: str) -> None:
    """Fails when the control path ignores (or detaches) the affordances, presence or primitives."""
    torch.manual_seed(0)
    net = build_network(_cfg(fusion=fusion))
    override = {
        "affordances": torch.rand(B, len(names.AFFORDANCES), requires_grad=True),
        "presence": torch.rand(B, len(names.AFFORDANCES), requires_grad=True),
        "primitives": torch.rand(B, len(names.PRIMITIVES)).clamp(0.05, 0.95).requires_grad_(),
    }
    net(*_inputs(), aux_override=override)["controls"].sum().backward()
    for key, value in override.items():
        assert value.grad is not None and value.grad.abs().sum() > 0, key
    # without an override the control loss reaches the auxiliary heads' weights (joint back-propagation)
    net.zero_grad()
    net(*_inputs())["controls"].sum().backward()
    for head in (net.affordance_head, net.presence_head, net.primitive_head):
        assert sum(p.grad.abs().sum() for p in head.parameters()) > 0


def test_aux_override_changes_only_the_control_path() -> None:
    torch.manual_seed(0)
    net = build_network(_cfg()).eval()
    zeros = {
        "affordances": torch.zeros(B, len(names.AFFORDANCES)),
        "presence": torch.zeros(B, len(names.AFFORDANCES)),
        "primitives": torch.zeros(B, len(names.PRIMITIVES)),
    }
    with torch.no_grad():
        plain, zeroed = net(*_inputs()), net(*_inputs(), aux_override=zeros)
    torch.testing.assert_close(plain["affordances"], zeroed["affordances"])
    assert not torch.allclose(plain["controls"], zeroed["controls"])
    with pytest.raises(ValueError, match="unknown aux_override keys"):
        net(*_inputs(), aux_override={"lead": torch.zeros(B)})


def test_optional_heads_follow_the_config() -> None:
    """No presence / speed entry (an older checkpoint's config) builds the network it was trained with."""
    old = build_network(
        _cfg(
            heads={k: {"type": "mlp"} for k in ("affordances", "primitives")}
            | {"controls": {"type": "control"}}
        )
    )
    out = old(*_inputs())
    assert old.presence_head is None and "presence_logits" not in out and "speed" not in out
    heads = {"affordances": {"type": "mlp"}, "primitives": {"type": "mlp"}, "controls": {"type": "control"}}
    with_speed = build_network(_cfg(heads={**heads, "speed": {"type": "mlp"}, "presence": None}))
    assert with_speed(*_inputs())["speed"].shape == (B,)
    with pytest.raises(ValueError, match=r"model\.heads\.controls is required"):
        build_network(_cfg(heads={**heads, "controls": None}))


def test_concat_wide_matches_attention_widths() -> None:
    attention, wide = build_network(_cfg()), build_network(_cfg(fusion="concat_wide"))
    assert (wide.fusion.obs_dim, wide.fusion.control_dim) == (
        attention.fusion.obs_dim,
        attention.fusion.control_dim,
    )
    counts = count_parameters(wide)
    assert counts["total"] == sum(p.numel() for p in wide.parameters())
    assert counts["total"] == sum(counts[k] for k in ("encoder", "project", "fusion", "heads"))
    assert count_parameters(build_network(_cfg(fusion="concat")))["total"] < counts["total"]


@pytest.mark.parametrize("head", HEADS.names())
def test_every_head_forward_backward(head: str) -> None:
    module = HEADS.build({"type": head}, in_dim=10, out_dim=3)
    x = torch.randn(B, 10, requires_grad=True)
    module(x).sum().backward()
    assert module(x).shape == (B, 3) and x.grad is not None


def test_control_ranges_follow_the_contract() -> None:
    head = HEADS.build({"type": "control"}, in_dim=4, out_dim=3)
    out = head(torch.randn(256, 4) * 100)
    assert out[:, 0].min() >= -1 and out[:, 0].max() <= 1
    assert out[:, 1:].min() >= 0 and out[:, 1:].max() <= 1


def test_attention_depends_on_speed_and_command() -> None:
    torch.manual_seed(0)
    net = build_network(_cfg()).eval()
    frames, speed, command = _inputs()
    with torch.no_grad():
        base = net(frames, speed, command)
        faster = net(frames, speed + 5.0, command)
        turned = net(frames, speed, (command + 1) % len(names.COMMANDS))
    for other, key in ((faster, "speed"), (turned, "command")):
        assert not torch.allclose(base["attention"][key], other["attention"][key])
        # at random init the attention moves the outputs by ~1e-6, below allclose's tolerance: any
        # change shows the dependence
        assert not torch.equal(base["affordances"], other["affordances"])
        assert not torch.equal(base["controls"], other["controls"])
    for key in ("speed", "command", "affordances", "primitives"):
        weights = base["attention"][key]
        assert weights.shape == (B, 16)
        torch.testing.assert_close(weights.sum(1), torch.ones(B))


def test_concat_returns_no_attention() -> None:
    assert build_network(_cfg(fusion="concat"))(*_inputs())["attention"] == {}


def test_history_mismatch_is_one_sentence() -> None:
    cfg = _cfg(history=4)
    cfg["encoder"]["in_channels"] = 18
    with pytest.raises(ValueError, match=r"in_channels=18 does not match history=4"):
        build_network(cfg)
    with pytest.raises(ValueError, match=r"expected frames \(B, 6, 3, H, W\)"):
        build_network(_cfg())(*_inputs(history=4))


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(RegistryError, match=r"unknown encoder 'resnet51'; valid names: .*resnet50"):
        build_network(_cfg(encoder="resnet51"))
    with pytest.raises(RegistryError, match="unknown fusion 'nope'; valid names: attention, concat"):
        build_network(_cfg(fusion="nope"))
    with pytest.raises(ValueError, match=r"unknown model\.heads"):
        build_network(_cfg(heads={**DEFAULT_HEADS, "steering": {"type": "mlp"}}))


def test_local_weights_inflate_the_rgb_stem(tmp_path) -> None:
    rgb = ResNetEncoder(18, in_channels=3)
    path = tmp_path / "resnet18.pth"
    torch.save(rgb.net.state_dict(), path)
    stacked = ResNetEncoder(18, in_channels=18, weights_path=str(path))
    torch.testing.assert_close(stacked.net.conv1.weight, inflate_stem(rgb.net.conv1.weight, 18))
    torch.testing.assert_close(stacked.net.layer1[0].conv1.weight, rgb.net.layer1[0].conv1.weight)
    # six copies of one frame through the inflated stem == that frame through the RGB stem
    frame = torch.rand(1, 3, H, W)
    torch.testing.assert_close(stacked.net.conv1(frame.repeat(1, 6, 1, 1)), rgb.net.conv1(frame))
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        ResNetEncoder(18, 18, weights_path=str(tmp_path / "missing.pth"))


def test_weights_that_do_not_fit_are_named_not_silently_skipped(tmp_path) -> None:
    state = ResNetEncoder(18, in_channels=3).net.state_dict()
    partial = tmp_path / "partial.pth"
    torch.save({k: v for k, v in state.items() if not k.startswith("layer4.")}, partial)
    with pytest.raises(
        ValueError, match=r"partial.pth does not fit a ResNet-18 encoder: \d+ missing \(e.g. 'layer4"
    ):
        ResNetEncoder(18, 18, weights_path=str(partial))
    deeper = tmp_path / "resnet34.pth"
    torch.save(ResNetEncoder(34, in_channels=3).net.state_dict(), deeper)
    with pytest.raises(ValueError, match=r"resnet34.pth does not fit a ResNet-18 encoder: .*unexpected"):
        ResNetEncoder(18, 18, weights_path=str(deeper))
    wider = tmp_path / "resnet50.pth"
    torch.save(ResNetEncoder(50, in_channels=3).net.state_dict(), wider)
    with pytest.raises(ValueError, match=r"of another shape"):
        ResNetEncoder(18, 18, weights_path=str(wider))


def test_channels_last_gives_the_same_outputs() -> None:
    torch.manual_seed(0)
    net = build_network(_cfg()).eval()
    torch.manual_seed(0)
    net_cl = build_network(_cfg(channels_last=True)).eval().to(memory_format=torch.channels_last)
    with torch.no_grad():
        torch.testing.assert_close(net(*_inputs())["controls"], net_cl(*_inputs())["controls"])


def test_models_and_training_never_import_highway_env() -> None:
    code = (
        "import sys, mtlfd.models, mtlfd.training.train as t; t.load_components(); "
        "print('highway_env' in sys.modules)"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "False"
