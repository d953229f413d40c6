"""Policy.from_checkpoint: weights-only loading, the rolling history, and clear errors."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from mtlfd.eval.policy import CheckpointError, Policy
from mtlfd.training.module import MTLfDModule

H, W, T = 36, 64, 3


def _module(encoder: str = "small_cnn", fusion: str = "attention", history: int = T) -> MTLfDModule:
    torch.manual_seed(0)
    enc = {"type": encoder, "channels": [8, 8, 16, 16, 16]} if encoder == "small_cnn" else {"type": encoder}
    model = {"history": history, "encoder": enc, "fusion": {"type": fusion}, "feature_dim": 64}
    spec = {"history": history, "height": H, "width": W}
    return MTLfDModule(model=model, loss={"type": "full"}, data_spec=spec)


def save_checkpoint(module: MTLfDModule, path: Path) -> Path:
    """A checkpoint written by Lightning itself (the same file ``ModelCheckpoint`` writes)."""
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_checkpoint(_module(), tmp_path_factory.mktemp("ckpt") / "last.ckpt")


def _obs(value: int, speed: float = 5.0, command: int = 0) -> dict[str, object]:
    return {
        "rgb": np.full((H, W, 3), value, np.uint8),
        "speed": np.array([speed], np.float32),
        "command": command,
    }


def test_matches_the_module_on_the_same_window(checkpoint: Path) -> None:
    policy = Policy.from_checkpoint(checkpoint)
    module = MTLfDModule.load_from_checkpoint(checkpoint).eval()
    values = [10, 60, 200, 90]
    for v in values:
        controls = policy.act(_obs(v, command=2))
    assert controls.shape == (3,) and controls.dtype == np.float32
    assert -1 <= controls[0] <= 1 and 0 <= controls[1] <= 1 and 0 <= controls[2] <= 1
    # the policy's window is the last T frames, oldest first, in [0, 1]
    frames = torch.stack([torch.full((3, H, W), v / 255.0) for v in values[-T:]]).unsqueeze(0)
    with torch.no_grad():
        expected = module(frames, torch.tensor([5.0]), torch.tensor([2]))["controls"][0].numpy()
    np.testing.assert_allclose(controls, expected, rtol=1e-5, atol=1e-6)


def test_reset_restarts_the_history(checkpoint: Path) -> None:
    policy = Policy.from_checkpoint(checkpoint)
    first = policy.act(_obs(120))
    for v in (0, 255, 30):
        policy.act(_obs(v))
    policy.reset()
    np.testing.assert_array_equal(policy.act(_obs(120)), first)


def test_output_depends_on_command_and_keeps_attention(checkpoint: Path) -> None:
    policy = Policy.from_checkpoint(checkpoint)
    out = [policy.act(_obs(100, command=c)) for c in range(4) if not policy.reset()]
    assert any(not np.allclose(out[0], o) for o in out[1:])
    assert set(policy.last_output["attention"]) == {"speed", "command", "affordances", "primitives"}


def test_bf16_is_close_to_fp32(checkpoint: Path) -> None:
    fp32 = Policy.from_checkpoint(checkpoint).act(_obs(80))
    bf16 = Policy.from_checkpoint(checkpoint, precision="bf16").act(_obs(80))
    np.testing.assert_allclose(bf16, fp32, atol=0.05)


def test_errors_are_one_sentence(checkpoint: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="does not exist"):
        Policy.from_checkpoint(tmp_path / "missing.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read"):
        Policy.from_checkpoint(tmp_path / "junk.ckpt")
    env = SimpleNamespace(observation_space={"rgb": SimpleNamespace(shape=(180, 320, 3))}, unwrapped=None)
    with pytest.raises(CheckpointError, match=r"trained on 64x36 frames, not the 320x180 of the env camera"):
        Policy.from_checkpoint(checkpoint).check_env(env)
    # weights of one encoder under the hparams of another: caught when loading, not at the first step
    ckpt = torch.load(checkpoint, weights_only=True)
    ckpt["hyper_parameters"]["model"]["encoder"] = {"type": "resnet18"}
    torch.save(ckpt, tmp_path / "mismatch.ckpt")
    with pytest.raises(CheckpointError, match="weights do not match its own model config"):
        Policy.from_checkpoint(tmp_path / "mismatch.ckpt")


def test_unknown_encoder_in_hparams_names_the_checkpoint(checkpoint: Path, tmp_path: Path) -> None:
    ckpt = torch.load(checkpoint, weights_only=True)
    ckpt["hyper_parameters"]["model"]["encoder"] = {"type": "resnet51"}
    torch.save(ckpt, tmp_path / "unknown.ckpt")
    with pytest.raises(CheckpointError, match=r"unknown.ckpt: unknown encoder 'resnet51'; valid names"):
        Policy.from_checkpoint(tmp_path / "unknown.ckpt")


def test_history_mismatch_is_one_sentence(checkpoint: Path, tmp_path: Path) -> None:
    ckpt = torch.load(checkpoint, weights_only=True)
    ckpt["hyper_parameters"]["data_spec"]["history"] = 6  # data stacked 6 frames, the encoder takes 3
    torch.save(ckpt, tmp_path / "history.ckpt")
    with pytest.raises(CheckpointError, match="history=6 frames but the encoder takes 3"):
        Policy.from_checkpoint(tmp_path / "history.ckpt")
    ckpt["hyper_parameters"]["data_spec"]["history"] = T
    ckpt["hyper_parameters"]["model"]["encoder"]["in_channels"] = 15
    torch.save(ckpt, tmp_path / "channels.ckpt")
    with pytest.raises(CheckpointError, match="in_channels=15 does not match history=3"):
        Policy.from_checkpoint(tmp_path / "channels.ckpt")


def test_a_checkpoint_of_the_paper_s_13_columns_is_refused_in_one_sentence(
    checkpoint: Path, tmp_path: Path
) -> None:
    from mtlfd.data.schema import SCHEMA_VERSION
    from mtlfd.names import AFFORDANCES, PAPER_AFFORDANCES

    ckpt = torch.load(checkpoint, weights_only=True)
    ckpt["hyper_parameters"]["data_spec"]["affordances"] = list(PAPER_AFFORDANCES)
    torch.save(ckpt, tmp_path / "v2.ckpt")
    said = rf"v2.ckpt was trained on 13 affordances, not the {len(AFFORDANCES)} of this mtlfd's networks "
    with pytest.raises(CheckpointError, match=said + r"\(column 13: nothing against light_red\); retrain"):
        Policy.from_checkpoint(tmp_path / "v2.ckpt")
    ckpt["hyper_parameters"]["data_spec"]["schema_version"] = 2
    torch.save(ckpt, tmp_path / "v2.ckpt")
    with pytest.raises(
        CheckpointError, match=rf"trained on dataset schema v2, not the v{SCHEMA_VERSION} of this mtlfd's"
    ):
        Policy.from_checkpoint(tmp_path / "v2.ckpt")
