"""The LightningDataModule that serves demonstration windows to the MT-LfD network.

Batches leave the DataLoader small (frames uint8, channels last) and are finished on the device in
:meth:`DemoDataModule.on_after_batch_transfer`: converted to float (B, T, 3, H, W) in [0, 1] and, in
training only, augmented batched (same parameters for all frames of a window). The result follows
the batch table in ``docs/architecture.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import lightning as L
import torch
from torch.utils.data import DataLoader, WeightedRandomSampler

from mtlfd.data.augment import BatchAugment
from mtlfd.data.sampling import check_sampling, window_weights
from mtlfd.data.spec import DataSpec
from mtlfd.data.store import read_card
from mtlfd.data.windows import WindowDataset, check_windows, collate_batch, load_windows

#: The longest ``data.history`` accepted, in frames: ~10 s at the recorder's 6 fps, ten times the
#: paper's stack. A batch of 32 such 320x180 windows is 1.4 GB of float frames on the device, and the
#: encoder stem reads all of them at once; a longer memory wants a recurrent model, not a wider stem.
MAX_HISTORY = 64


def frames_to_float(frames: torch.Tensor) -> torch.Tensor:
    """uint8 (B, T, H, W, 3) -> float32 (B, T, 3, H, W) in [0, 1] (the model's frame layout), contiguous.

    The permute and the cast are one copy into contiguous memory: a plain ``.float()`` keeps the
    permuted (channels-interleaved) strides, so the augmentations then walk strided memory and the
    network's ``flatten(1, 2)`` copies the batch again. Same values either way; measured on the CPU
    recipe's batch (16 x 6 x 72 x 128, 1 thread) this halves the conversion and augmentation time.
    """
    return frames.permute(0, 1, 4, 2, 3).to(torch.float32, memory_format=torch.contiguous_format).div_(255.0)


class DemoDataModule(L.LightningDataModule):
    """Windows of ``history`` frames from a demonstration dataset, split into training and validation.

    Args:
        path: dataset folder (made by ``mtlfd-generate`` or :func:`mtlfd.data.generate.ensure_dataset`).
        history: frames per window, current frame included (paper: 6 = 5 history + current), at
            most :data:`MAX_HISTORY`.
        batch_size: windows per batch.
        val_fraction: share of frames held out as one contiguous tail (paper: 10k of 150k ~ 0.07).
        num_workers: DataLoader worker processes (0 is fastest when frames are in memory).
        augment: ``{name: kwargs}`` of AUGMENTATIONS entries applied in training, or ``None``.
        seed: seed of the shuffling and augmentation generators.
        memory_budget_gb: decode all frames into memory when they fit in this many GB, else read zarr.
        pin_memory: pin host batches (useful with a GPU).
        val_path: a separate dataset to validate on (all of it); ``path`` is then trained on whole.
            DAgger uses it so that every iteration is validated on the same demonstrations.
        sampling: ``{event: weight}`` oversampling of rare training events (see
            :mod:`mtlfd.data.sampling`), or ``None`` for uniform sampling.
        history_dropout: probability that a training window has every past frame replaced by its
            current frame (:class:`~mtlfd.data.augment.HistoryDropout`, the copycat check); 0 is off.
            Validation and inference never drop.

    Raises:
        DatasetError: if ``path`` is not a readable dataset (checked here, before any training).
        ValueError: for a history outside [1, MAX_HISTORY], a non-positive batch size, or a
            val_fraction outside [0, 1) or history_dropout outside [0, 1].
    """

    def __init__(
        self,
        path: str,
        history: int = 6,
        batch_size: int = 32,
        val_fraction: float = 0.07,
        num_workers: int = 0,
        augment: Mapping[str, Any] | None = None,
        seed: int = 0,
        memory_budget_gb: float = 8.0,
        pin_memory: bool = False,
        val_path: str | None = None,
        sampling: Mapping[str, float] | None = None,
        history_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        for name, value in dict(history=history, batch_size=batch_size).items():
            if int(value) < 1:
                raise ValueError(f"data.{name} must be >= 1, got {value}")
        if int(history) > MAX_HISTORY:
            raise ValueError(f"data.history must be <= {MAX_HISTORY} frames, got {history}")
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"data.val_fraction must be in [0, 1), got {val_fraction}")
        if not 0.0 <= history_dropout <= 1.0:
            raise ValueError(f"data.history_dropout must be in [0, 1], got {history_dropout}")
        if num_workers < 0:
            raise ValueError(f"data.num_workers must be >= 0, got {num_workers}")
        self.path, self.history, self.batch_size = str(path), int(history), int(batch_size)
        self.val_fraction, self.num_workers, self.seed = float(val_fraction), int(num_workers), int(seed)
        self.memory_budget_gb, self.pin_memory = float(memory_budget_gb), bool(pin_memory)
        self.augment = BatchAugment(augment, seed=seed, history_dropout=float(history_dropout))
        self.sampling = dict(sampling) if sampling else None
        check_sampling(self.sampling)  # unknown events / bad weights fail here, before any loading
        self.card = read_card(self.path)
        self.val_path = str(val_path) if val_path else None
        if self.val_path is not None:
            read_card(self.val_path)
        self.train_set: WindowDataset | None = None
        self.val_set: WindowDataset | None = None

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any], **extra: Any) -> DemoDataModule:
        """Builds from a ``conf/data/*.yaml`` mapping (its ``generate:`` section is ignored here) and
        runs :meth:`check_windows`, so ``mtlfd-train`` refuses a ``data.history`` that no episode
        holds before any work (built directly, the module checks it in :meth:`setup`). ``extra``
        goes to the constructor too (a subclass's own arguments)."""
        kwargs = {k: v for k, v in dict(cfg).items() if k != "generate"}
        datamodule = cls(**kwargs, **extra)
        datamodule.check_windows()
        return datamodule

    def check_windows(self) -> None:
        """Checks from the episode lengths alone (no frame is read) that training and validation
        each get at least one window of ``history`` frames.

        Raises:
            DatasetError: one sentence naming ``data.history`` (:func:`~mtlfd.data.windows.split_windows`).
        """
        if self.val_path is None:
            check_windows(self.path, self.history, self.val_fraction)
        else:
            check_windows(self.path, self.history, 0.0)
            check_windows(self.val_path, self.history, 0.0)

    def setup(self, stage: str | None = None) -> None:
        """Decodes the dataset into memory once and builds the window datasets (idempotent)."""
        if self.train_set is not None:
            return
        if self.val_path is None:
            self.train_set, self.val_set, _ = load_windows(
                self.path, self.history, self.val_fraction, self.memory_budget_gb
            )
        else:
            self.train_set = load_windows(self.path, self.history, 0.0, self.memory_budget_gb)[0]
            self.val_set = load_windows(self.val_path, self.history, 0.0, self.memory_budget_gb)[0]

    @property
    def data_spec(self) -> dict[str, Any]:
        """What a policy trained on this data has seen (:class:`~mtlfd.data.spec.DataSpec`: history,
        frame size, camera, affordance columns, schema version), as plain values for the checkpoint."""
        return DataSpec.from_dataset(self.path, self.history).to_dict()

    def _loader(self, dataset: WindowDataset | None, train: bool) -> DataLoader:
        if dataset is None:
            raise RuntimeError("DemoDataModule.setup() must run before asking for a dataloader")
        generator = torch.Generator().manual_seed(self.seed)
        sampler = None
        if train and self.sampling:
            weights = window_weights(dataset.labels, dataset.ends, self.sampling)
            sampler = WeightedRandomSampler(weights, len(weights), replacement=True, generator=generator)
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=train and sampler is None,
            sampler=sampler,
            drop_last=train and len(dataset) > self.batch_size,
            num_workers=self.num_workers,
            collate_fn=collate_batch,
            generator=generator,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, train=True)

    def val_dataloader(self) -> DataLoader | list:
        if self.val_fraction == 0 and self.val_path is None:
            return []
        return self._loader(self.val_set, train=False)

    def on_after_batch_transfer(self, batch: dict[str, torch.Tensor], dataloader_idx: int) -> dict:
        """Frames to float (B, T, 3, H, W) in [0, 1]; augmented only while the trainer is training."""
        batch = dict(batch)
        frames = frames_to_float(batch["frames"])
        training = self.trainer is not None and self.trainer.training
        batch["frames"] = self.augment(frames, inplace=True) if training and self.augment else frames
        return batch
