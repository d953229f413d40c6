"""The CPU-efficient encoders (issue 26): each builds, trains, exports with parity, rejects bad input.

The registry-wide checks (forward/backward, spatial map, every fusion) live in test_models_network.py
and cover these encoders too; this file adds what issue 26 asks of every new one.
"""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from fixtures_training import SyntheticDataModule

from mtlfd.deploy.export import PARITY_TOL, export_checkpoint
from mtlfd.deploy.runtime import ExportedModel
from mtlfd.eval.policy import Policy
from mtlfd.models import build_network
from mtlfd.models.encoders.mobile import FAMILIES, TorchvisionEncoder
from mtlfd.models.encoders.small_cnn import SmallCNN
from mtlfd.models.encoders.stem import replace_stem
from mtlfd.plugins import load_builtins
from mtlfd.registries import ENCODERS
from mtlfd.training.module import MTLfDModule

load_builtins("models")
torch.set_num_threads(1)

NEW = (*FAMILIES, "small_cnn_s4", "split_views")
H, W, T = 36, 64, 6  # the test camera and the paper's history


def _model(encoder: str) -> dict:
    return {"history": T, "encoder": {"type": encoder}, "fusion": {"type": "attention"}, "feature_dim": 32}


@pytest.mark.parametrize("encoder", NEW)
def test_new_encoder_trains_two_steps_and_exports_with_parity(encoder: str, tmp_path: Path) -> None:
    torch.manual_seed(0)
    spec = {"history": T, "height": H, "width": W, "camera": {"fov_deg": 100.0}}
    module = MTLfDModule(_model(encoder), {"type": "full"}, data_spec=spec)
    before = [p.detach().clone() for p in module.net.encoder.parameters()]
    trainer = pl.Trainer(
        max_steps=2,
        default_root_dir=tmp_path,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        accelerator="cpu",
    )
    trainer.fit(module, datamodule=SyntheticDataModule(n_train=8, n_val=4, batch_size=4))
    assert trainer.global_step == 2
    assert all(torch.isfinite(p).all() for p in module.net.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, module.net.encoder.parameters(), strict=True))
    ckpt = tmp_path / "model.ckpt"
    trainer.save_checkpoint(ckpt)
    # export_checkpoint raises when its own random window differs; this checks another window too.
    # TorchScript here (~4 s); the ONNX export of every encoder is in test_deploy.py's slow set (~40 s).
    exported = ExportedModel(export_checkpoint(ckpt, tmp_path / "export", "torchscript"))
    net = Policy.from_checkpoint(ckpt).net
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (3, T, H, W, 3), np.uint8)
    speed, command = np.array([0.0, 4.0, 9.5], np.float32), np.array([0, 1, 3])
    with torch.no_grad():
        expected = net(
            torch.from_numpy(frames).permute(0, 1, 4, 2, 3).float() / 255,
            torch.from_numpy(speed),
            torch.from_numpy(command),
        )
    got = exported.run(frames, speed, command)
    np.testing.assert_allclose(got["controls"], expected["controls"].numpy(), atol=PARITY_TOL, rtol=0)


@pytest.mark.parametrize("encoder", ENCODERS.names())
@pytest.mark.parametrize("in_channels", [17, 0])
def test_every_encoder_rejects_an_in_channels_that_is_not_3_per_frame(encoder: str, in_channels: int) -> None:
    with pytest.raises(ValueError, match=rf"^encoder \w+ takes 3 channels per stacked RGB frame .* "
                                         rf"but got in_channels={in_channels}$"):  # fmt: skip
        ENCODERS.build({"type": encoder}, in_channels=in_channels)


@pytest.mark.parametrize("encoder", NEW)
def test_a_declared_in_channels_must_match_the_history(encoder: str) -> None:
    cfg = _model(encoder)
    cfg["encoder"]["in_channels"] = 12
    with pytest.raises(ValueError, match=r"in_channels=12 does not match history=6"):
        build_network(cfg)


def test_small_cnn_s4_keeps_the_stride_32_map_at_half_the_flops() -> None:
    from torch.utils.flop_counter import FlopCounterMode

    x = torch.rand(1, 3 * T, 72, 128)
    flops, maps = {}, {}
    for name in ("small_cnn", "small_cnn_s4"):
        net = ENCODERS.build({"type": name}, in_channels=3 * T).eval()
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            maps[name] = net.forward_spatial(x).shape
        flops[name] = counter.get_total_flops()
    assert maps["small_cnn"] == maps["small_cnn_s4"] == (1, 192, 3, 4)
    assert flops["small_cnn_s4"] < 0.5 * flops["small_cnn"]
    stem = ENCODERS.build({"type": "small_cnn_s4"}, in_channels=18).features[0]
    assert (stem.kernel_size, stem.stride) == ((5, 5), (4, 4))


def test_small_cnn_default_keeps_its_layers() -> None:
    """Checkpoints of the stride-2 small_cnn still load: the same layers, strides and shapes."""
    convs = [m for m in SmallCNN(18).features if isinstance(m, torch.nn.Conv2d)]
    assert [(c.kernel_size, c.stride, c.padding) for c in convs] == [((3, 3), (2, 2), (1, 1))] * 5
    with pytest.raises(ValueError, match=r"stem_stride must be one of \[2, 4, 8\], got 3"):
        SmallCNN(18, stem_stride=3)


def test_torchvision_encoder_names_the_valid_families() -> None:
    with pytest.raises(
        ValueError, match=r"unknown torchvision encoder family 'mobilenet_v4'; valid: mobilenet"
    ):
        TorchvisionEncoder("mobilenet_v4", 18)


def test_replace_stem_widens_only_the_first_convolution() -> None:
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, stride=2, padding=1), torch.nn.Conv2d(8, 4, 1))
    stem = replace_stem(net, 18)
    assert net[0] is stem and (stem.in_channels, stem.out_channels, stem.stride) == (18, 8, (2, 2))
    assert stem.bias is not None and net[1].in_channels == 8
    with pytest.raises(ValueError, match=r"has no nn\.Conv2d stem"):
        replace_stem(torch.nn.Sequential(torch.nn.ReLU()), 18)


def test_split_views_encodes_each_view_with_one_encoder_and_keeps_them_apart() -> None:
    torch.manual_seed(0)
    net = ENCODERS.build({"type": "split_views", "encoder": {"type": "small_cnn"}}, in_channels=3 * T).eval()
    x = torch.rand(2, 3 * T, H, 2 * W)
    with torch.no_grad():
        features = net(x)
        wide, focus = net.encoder(x[..., :W]), net.encoder(x[..., W:])
    assert net.out_dim == 2 * net.encoder.out_dim == features.shape[1]
    torch.testing.assert_close(features, torch.cat([wide, focus], dim=1))  # not their average
    swapped = torch.cat([x[..., W:], x[..., :W]], dim=3)
    with torch.no_grad():
        assert not torch.allclose(net(swapped), features)  # which view a feature came from is kept
    with pytest.raises(ValueError, match=r"^split_views cannot cut 63-px wide frames into 2 equal views"):
        net(torch.rand(1, 3 * T, H, 63))
