"""AttentionClipCallback inside a real Lightning validation loop (shape-level batches)."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from mtlfd.names import AFFORDANCES, PRIMITIVES
from mtlfd.training.callbacks import AttentionClipCallback
from mtlfd.training.module import MTLfDModule

H, W, T = 36, 64, 3


class _Windows(Dataset):
    """Windows with the post-transfer batch layout of docs/architecture.md."""

    def __len__(self) -> int:
        return 10

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(i)
        return {
            "frames": torch.rand(T, 3, H, W, generator=g),
            "speed": torch.tensor(float(i)),
            "command": torch.tensor(i % 4),
            "controls": torch.tensor([0.0, 0.5, 0.0]),
            "affordances": torch.full((len(AFFORDANCES),), 10.0),
            "affordance_mask": torch.ones(len(AFFORDANCES), dtype=torch.bool),
            "primitives": torch.zeros(len(PRIMITIVES)),
        }


def test_clip_written_each_validation(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = {"history": T, "encoder": {"type": "small_cnn", "channels": [8, 8, 8, 8, 8]}, "feature_dim": 32}
    module = MTLfDModule(model={**model, "fusion": {"type": "attention", "slots": 4}}, loss={"type": "full"})
    callback = AttentionClipCallback(frames=6, dirpath=str(tmp_path / "clips"))
    trainer = pl.Trainer(
        max_epochs=2,
        limit_train_batches=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        callbacks=[callback],
        default_root_dir=tmp_path,
        num_sanity_val_steps=0,
    )
    loader = DataLoader(_Windows(), batch_size=4)
    trainer.fit(module, loader, loader)
    clips = sorted((tmp_path / "clips").glob("*.gif"))
    assert [c.name for c in clips] == ["epoch000_step000001.gif", "epoch001_step000002.gif"]
    frames = iio.imread(clips[-1])
    assert frames.shape[0] == 6  # spans two batches of 4
    assert frames.std(axis=0).mean() > 1  # the frames differ (inputs, speed, command change)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="frames >= 1"):
        AttentionClipCallback(frames=0)


def test_callback_config_composes_with_the_training_callbacks() -> None:
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from mtlfd.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["callbacks=[default,attention_clip]"])
    assert "best_checkpoint" in cfg.callbacks  # the defaults stay
    assert isinstance(instantiate(cfg.callbacks.attention_clip), AttentionClipCallback)
