"""Shape-only synthetic batches for model / module unit tests (never used as driving data).

Integration tests train on a real tiny dataset from ``tests/fixtures_data.py`` instead.
"""

from __future__ import annotations

import lightning.pytorch as pl
import torch
from torch.utils.data import DataLoader, Dataset

from mtlfd import names


def synthetic_batch(
    batch: int = 4, history: int = 6, height: int = 36, width: int = 64, seed: int = 0
) -> dict:
    """A batch with the keys, shapes and dtypes of docs/architecture.md's batch table."""
    g = torch.Generator().manual_seed(seed)
    return {
        "frames": torch.rand(batch, history, 3, height, width, generator=g),
        "speed": torch.rand(batch, generator=g) * 10,
        "command": torch.randint(0, len(names.COMMANDS), (batch,), generator=g),
        "controls": torch.cat(
            [torch.rand(batch, 1, generator=g) * 2 - 1, torch.rand(batch, 2, generator=g)], 1
        ),
        "affordances": torch.rand(batch, len(names.AFFORDANCES), generator=g) * 20,
        "affordance_mask": torch.rand(batch, len(names.AFFORDANCES), generator=g) > 0.3,
        "primitives": (torch.rand(batch, len(names.PRIMITIVES), generator=g) > 0.5).float(),
    }


class _Windows(Dataset):
    def __init__(self, n: int, history: int, height: int, width: int, seed: int) -> None:
        self.items = synthetic_batch(n, history, height, width, seed)

    def __len__(self) -> int:
        return len(self.items["speed"])

    def __getitem__(self, i: int) -> dict:
        return {k: v[i] for k, v in self.items.items()}


class SyntheticDataModule(pl.LightningDataModule):
    """Random windows of the right shapes, with a ``data_spec`` like ``DemoDataModule``'s."""

    def __init__(
        self,
        n_train: int = 32,
        n_val: int = 8,
        batch_size: int = 4,
        history: int = 6,
        height: int = 36,
        width: int = 64,
    ) -> None:
        super().__init__()
        self.train_set = _Windows(n_train, history, height, width, seed=1)
        self.val_set = _Windows(n_val, history, height, width, seed=2)
        self.batch_size = batch_size
        self.data_spec = {"history": history, "height": height, "width": width, "camera": {}}

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.batch_size)


RUNNER = """
import sys
import torch
from hydra import compose, initialize_config_dir
from mtlfd.paths import config_dir
from mtlfd.training.train import load_components, train
sys.path.insert(0, {tests!r})
from fixtures_training import SyntheticDataModule

torch.set_num_threads(1)
load_components()
with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
    cfg = compose("train", overrides={overrides!r} + ["paths.output_dir=" + sys.argv[1]])
train(cfg, datamodule=SyntheticDataModule(n_train=40, n_val=8, batch_size=4, height={height}, width={width}))
"""

#: Overrides of a small, fast CPU run on synthetic windows.
SMALL_RUN = [
    "encoder=small_cnn",
    "encoder.channels=[8,8,16,16,16]",
    "model.feature_dim=32",
    "trainer.val_check_interval=10",
    "trainer.log_every_n_steps=1",
    "trainer.enable_progress_bar=false",
    "trainer.accelerator=cpu",
]


def write_runner(path, overrides: list[str], height: int = 32, width: int = 48):
    """Writes a script that trains ``train(cfg)`` on synthetic windows into ``sys.argv[1]`` (a run folder),
    for tests that must kill or fork a real training process."""
    from pathlib import Path

    path = Path(path)
    path.write_text(
        RUNNER.format(tests=str(Path(__file__).parent), overrides=list(overrides), height=height, width=width)
    )
    return path
