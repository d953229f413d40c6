"""The MT-LfD network: every registered encoder / fusion / head runs forward + backward; contracts hold."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from mtlfd import names
from mtlfd.models import build_network
from mtlfd.models.encoders.resnet import ResNetEncoder, inflate_stem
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
        assert not torch.allclose(base["affordances"], other["affordances"])
        assert not torch.allclose(base["controls"], other["controls"])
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
