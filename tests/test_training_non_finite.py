"""No silent non-finite value: the writer, the loader and training each stop with one sentence."""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from fixtures_data import make_synthetic_store, synthetic_episode

from mtlfd.data import store
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.windows import ID_KEYS
from mtlfd.training.callbacks import NonFiniteError, StopOnNonFinite
from mtlfd.training.module import MTLfDModule

torch.set_num_threads(1)

MODEL = {"history": 2, "encoder": {"type": "small_cnn", "channels": [8, 8, 8, 8, 8]},
         "fusion": {"type": "concat", "embed_dim": 8}, "feature_dim": 16}  # fmt: skip


def _module() -> MTLfDModule:
    return MTLfDModule(MODEL, {"type": "full"}, {"_target_": "torch.optim.Adam", "lr": 1e-3}, None,
                       {"history": 2, "height": 36, "width": 64})  # fmt: skip


def _trainer(tmp_path: Path, steps: int = 4) -> tuple[pl.Trainer, Path]:
    checkpoints = tmp_path / "checkpoints"
    trainer = pl.Trainer(
        max_steps=steps, default_root_dir=tmp_path, logger=False, enable_progress_bar=False,
        enable_model_summary=False, val_check_interval=2, check_val_every_n_epoch=None,
        num_sanity_val_steps=0, accelerator="cpu",
        callbacks=[StopOnNonFinite(),
                   pl.callbacks.ModelCheckpoint(dirpath=checkpoints, monitor=None, every_n_train_steps=1)],
    )  # fmt: skip
    return trainer, checkpoints


@pytest.fixture()
def datamodule(tmp_path: Path) -> DemoDataModule:
    root = make_synthetic_store(tmp_path / "demos", [20, 20], height=36, width=64)
    dm = DemoDataModule(str(root), history=2, batch_size=4, val_fraction=0.25)
    dm.setup()
    return dm


def test_writer_refuses_a_non_finite_label_naming_episode_and_frame(tmp_path: Path) -> None:
    root = make_synthetic_store(tmp_path / "demos", [5])
    arrays = synthetic_episode(12, seed=1)
    arrays["controls"][7, 1] = np.inf
    with pytest.raises(
        store.NonFiniteError, match=r"episode ep_000003, seed 3 .*'controls'.*\(inf\) at frame 7$"
    ):
        store.write_episode(root, 3, arrays, {"seed": 3})
    assert 3 not in store.complete_episodes(root)
    assert not any((root / store.PARTIAL).iterdir()), "nothing is written, not even under .partial/"


def test_loader_names_the_episode_and_array(tmp_path: Path) -> None:
    root = make_synthetic_store(tmp_path / "demos", [20, 20])
    folder = store.complete_episodes(root)[1]
    import zarr

    aff = zarr.open_array(folder / "affordances", mode="r+")
    aff[4, 2] = np.nan  # damage after writing, as a flipped bit or a buggy tool would
    with pytest.raises(
        store.NonFiniteError, match=r"ep_000001: array 'affordances' .* frame 4; run mtlfd-dataset"
    ):
        DemoDataModule(str(root), history=2, batch_size=4).setup()


def test_batches_carry_episode_and_frame_ids(datamodule: DemoDataModule) -> None:
    batch = next(iter(datamodule.val_dataloader()))
    assert all(batch[key].dtype == torch.int64 for key in ID_KEYS)
    # val = the last quarter of 40 frames = the second half of episode 1; windows end at frame >= 11
    assert batch["episode_index"].tolist() == [1, 1, 1, 1]
    assert batch["frame_index"].tolist() == [11, 12, 13, 14]
    frames = datamodule.val_set.frames[batch["frame_index"] + 20]
    assert (batch["frames"][:, -1] == torch.from_numpy(frames)).all(), "ids point at the window's frame"


def test_nan_label_stops_training_before_any_checkpoint(tmp_path: Path, datamodule: DemoDataModule) -> None:
    datamodule.train_set.labels["controls"][:] = np.nan  # past the loader's check
    trainer, checkpoints = _trainer(tmp_path)
    with pytest.raises(NonFiniteError, match=r"step 0: the loss is nan on the batch of ep_00000\d frame \d+"):
        trainer.fit(_module(), datamodule=datamodule)
    assert not checkpoints.exists() or not any(checkpoints.iterdir())


def test_nan_gradient_stops_before_the_optimizer_step(tmp_path: Path, datamodule: DemoDataModule) -> None:
    module = _module()
    weight = module.net.project[0].weight
    before = weight.detach().clone()
    weight.register_hook(lambda grad: grad * float("nan"))
    trainer, checkpoints = _trainer(tmp_path)
    with pytest.raises(NonFiniteError, match=r"step 0: the gradient of .* is not finite on the batch of ep_"):
        trainer.fit(module, datamodule=datamodule)
    assert torch.equal(weight.detach(), before), "the NaN gradient never reached the weights"
    assert not checkpoints.exists() or not any(checkpoints.iterdir())


def test_nan_weights_are_never_checkpointed(tmp_path: Path, datamodule: DemoDataModule) -> None:
    trainer, checkpoints = _trainer(tmp_path, steps=2)
    module = _module()
    trainer.fit(module, datamodule=datamodule)
    assert any(checkpoints.iterdir())
    with torch.no_grad():
        next(module.parameters()).fill_(float("nan"))
    with pytest.raises(NonFiniteError, match=r"weights .* are not finite"):
        trainer.save_checkpoint(tmp_path / "nan.ckpt")
    assert not (tmp_path / "nan.ckpt").exists()


def test_the_default_callbacks_include_the_guard() -> None:
    from omegaconf import OmegaConf

    from mtlfd.paths import config_dir

    group = OmegaConf.load(config_dir() / "callbacks" / "default.yaml")
    assert group.stop_on_non_finite._target_ == "mtlfd.training.callbacks.StopOnNonFinite"
