"""Windows never cross episodes, validation is a held-out contiguous tail, batches follow the contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fixtures_data import make_synthetic_store

from mtlfd import names
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.schema import SCHEMA_VERSION
from mtlfd.data.store import DatasetError
from mtlfd.data.windows import load_windows, split_segments, window_ends

LENGTHS = [30, 25, 40]  # frames per synthetic episode; frame t of an episode has pixel value t

N_AFF = len(names.AFFORDANCES)


@pytest.fixture
def dataset(tmp_path):
    return make_synthetic_store(tmp_path / "ds", LENGTHS)


def test_split_holds_out_a_contiguous_tail():
    starts = np.array([0, 30, 55, 95])
    train, val = split_segments(starts, 0.2)  # 19 frames held out: the tail of episode 2
    assert train == [range(0, 30), range(30, 55), range(55, 76)]
    assert val == [range(76, 95)]
    train, val = split_segments(starts, 0.5)
    assert val == [range(47, 55), range(55, 95)]  # 48 held out: cut inside episode 1, then episode 2
    assert train[-1] == range(30, 47)


def test_windows_stay_inside_segments():
    ends = window_ends([range(0, 8), range(8, 10), range(10, 20)], history=6)
    assert ends.tolist() == [5, 6, 7, *range(15, 20)]


def test_no_window_crosses_an_episode_or_the_validation_cut(dataset):
    train, val, _ = load_windows(str(dataset), history=6, val_fraction=0.2, memory_budget_gb=1.0)
    starts = np.cumsum([0, *LENGTHS])
    val_frames = set()
    for split, ds in (("val", val), ("train", train)):
        batch = ds.__getitems__(range(len(ds)))
        frames = batch["frames"][:, :, 0, 0, 0].numpy().astype(int)  # local frame numbers
        assert (np.diff(frames, axis=1) == 1).all(), f"{split}: a window is not consecutive in one episode"
        globals_ = ds.ends[:, None] + np.arange(-5, 1)
        episode = np.searchsorted(starts, globals_, side="right") - 1
        assert (episode == episode[:, :1]).all()
        if split == "val":
            val_frames = set(globals_.ravel())
        else:
            assert not val_frames & set(globals_.ravel()), "a validation frame leaked into training"
    assert len(train) + len(val) == sum(LENGTHS) - 5 * 4  # 3 episodes + the split episode lose 5 each


def test_zarr_fallback_serves_the_same_windows(dataset):
    memory, _, _ = load_windows(str(dataset), 6, 0.2, memory_budget_gb=1.0)
    lazy, _, _ = load_windows(str(dataset), 6, 0.2, memory_budget_gb=0.0)
    idx = [0, 7, len(memory) - 1]
    assert torch.equal(memory.__getitems__(idx)["frames"], lazy.__getitems__(idx)["frames"])


def test_batches_follow_the_contract(dataset):
    dm = DemoDataModule(
        str(dataset), history=6, batch_size=4, val_fraction=0.2, augment={"grayscale": {"p": 1.0}}
    )
    dm.setup("fit")
    raw = next(iter(dm.train_dataloader()))
    batch = dm.on_after_batch_transfer(raw, 0)  # no trainer attached: not training, no augmentation
    assert batch["frames"].shape == (4, 6, 3, 18, 32) and batch["frames"].dtype == torch.float32
    assert batch["frames"].min() >= 0.0 and batch["frames"].max() <= 1.0
    t = batch["frames"][:, :, 0, 0, 0] * 255
    assert torch.all(t[:, 1:] - t[:, :-1] == 1), "frames must be oldest first"
    expect = {
        "speed": ((4,), torch.float32),
        "command": ((4,), torch.int64),
        "controls": ((4, 3), torch.float32),
        "affordances": ((4, N_AFF), torch.float32),
        "affordance_mask": ((4, N_AFF), torch.bool),
        "primitives": ((4, 8), torch.float32),
    }
    for key, (shape, dtype) in expect.items():
        assert batch[key].shape == shape and batch[key].dtype == dtype, key
    labels = {"affordances": list(names.AFFORDANCES), "schema_version": SCHEMA_VERSION}
    assert dm.data_spec == {"history": 6, "height": 18, "width": 32, "camera": {}, **labels}


def test_augmentation_only_in_training(dataset):
    class FakeTrainer:
        training = True

    dm = DemoDataModule(str(dataset), batch_size=4, val_fraction=0.2, augment={"intensity_shift": {"p": 1.0}})
    dm.setup()
    raw = next(iter(dm.val_dataloader()))
    clean = dm.on_after_batch_transfer(raw, 0)["frames"]
    dm.trainer = FakeTrainer()
    augmented = dm.on_after_batch_transfer(raw, 0)["frames"]
    assert not torch.allclose(clean, augmented)


def test_bad_settings_fail_before_loading(tmp_path, dataset):
    with pytest.raises(DatasetError, match="no dataset at"):
        DemoDataModule(str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="history must be >= 1"):
        DemoDataModule(str(dataset), history=0)
    with pytest.raises(ValueError, match="val_fraction"):
        DemoDataModule(str(dataset), val_fraction=1.0)
    dm = DemoDataModule(str(dataset), history=50)
    with pytest.raises(DatasetError, match="no training window of 50 frames"):
        dm.setup()


def test_lightning_calls_the_batch_hook_with_augmentation_in_training_only(dataset):
    import lightning as L

    class Probe(L.LightningModule):
        """Records whether the frames it receives were augmented (synthetic frames: all channels equal)."""

        def __init__(self):
            super().__init__()
            self.layer = torch.nn.Linear(1, 1)
            self.seen = {"train": [], "val": []}

        def _record(self, split, batch):
            frames = batch["frames"]
            assert frames.dtype == torch.float32 and frames.shape[1:3] == (6, 3)
            self.seen[split].append(bool((frames[:, :, 0] != frames[:, :, 1]).any()))

        def training_step(self, batch, _):
            self._record("train", batch)
            return self.layer(batch["speed"][:, None]).sum()

        def validation_step(self, batch, _):
            self._record("val", batch)

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    dm = DemoDataModule(str(dataset), batch_size=4, val_fraction=0.2, augment={"intensity_shift": {"p": 1.0}})
    probe = Probe()
    trainer = L.Trainer(
        max_steps=2, limit_val_batches=2, accelerator="cpu", logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0, val_check_interval=2,
    )  # fmt: skip
    trainer.fit(probe, datamodule=dm)
    assert probe.seen["train"] == [True, True], "training batches must be augmented"
    assert probe.seen["val"] and not any(probe.seen["val"]), "validation batches must not be augmented"
