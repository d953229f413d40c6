"""The copycat check (``data.history_dropout``) and the frame history itself (``data.history``).

Synthetic episodes have every pixel of frame ``t`` equal to ``t``, so a window whose frames all equal
its last one was dropped, and an undropped window counts up by one per frame.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import pytest
import torch
from fixtures_data import make_synthetic_store
from hydra import compose, initialize_config_dir

from mtlfd.cli.errors import UserError
from mtlfd.cli.train import preflight
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.store import DatasetError
from mtlfd.paths import config_dir
from mtlfd.training.train import load_components, train

LENGTHS = [30, 25, 40]  # frames per synthetic episode (18x32 px)
#: A 2-step CPU run on the synthetic dataset (``data.path`` and ``paths.output_dir`` added per test).
SMALL = (
    "encoder=small_cnn", "encoder.channels=[8,8,8,8,8]", "model.feature_dim=16", "data.generate=null",
    "data.batch_size=4", "data.val_fraction=0.2", "trainer=cpu", "trainer.max_steps=2",
    "trainer.val_check_interval=2", "trainer.enable_progress_bar=false", "sim=tiny",
    "++sim.sensors.rgb={type:front_camera,width:32,height:18,fov_deg:100.0}",
)  # fmt: skip


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_synthetic_store(tmp_path_factory.mktemp("copycat") / "ds", LENGTHS)


def _compose(dataset: Path, out: Path, *overrides: str):
    load_components()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(
            "train", overrides=[*SMALL, f"data.path={dataset}", f"paths.output_dir={out}", *overrides]
        )


def _dropped(frames: torch.Tensor) -> torch.Tensor:
    """(B,) bool: every frame of the window equals its last one."""
    return (frames == frames[:, -1:]).flatten(1).all(1)


def _training_epoch(dm: DemoDataModule) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """``(frames, current frame index)`` of every training batch of one epoch, as training sees them."""
    dm.setup("fit")
    dm.trainer = SimpleNamespace(training=True)
    return [
        (dm.on_after_batch_transfer(raw, 0)["frames"], raw["frame_index"]) for raw in dm.train_dataloader()
    ]


def test_dropout_1_drops_every_training_window_and_0_none(dataset: Path) -> None:
    noisy = {"gaussian_noise": {"p": 1.0, "std": [0.05, 0.05]}}
    for augment in (None, noisy):
        epoch = _training_epoch(
            DemoDataModule(str(dataset), batch_size=8, augment=augment, history_dropout=1.0)
        )
        assert all(_dropped(frames).all() for frames, _ in epoch), "every window must be its last frame x6"
    off = DemoDataModule(str(dataset), batch_size=8, augment=None, history_dropout=0.0)
    assert not off.augment, "0 adds no op, so recipes without it keep their random stream"
    for frames, current in _training_epoch(off):
        assert not _dropped(frames).any()
        assert torch.equal(frames[:, :, 0, 0, 0] * 255, (current[:, None] + torch.arange(-5, 1)).float())


def test_validation_never_drops_in_a_real_fit(dataset: Path) -> None:
    class Probe(L.LightningModule):
        """Records, per batch, which windows arrive dropped."""

        def __init__(self) -> None:
            super().__init__()
            self.layer = torch.nn.Linear(1, 1)
            self.seen: dict[str, list[torch.Tensor]] = {"train": [], "val": []}

        def training_step(self, batch, _):
            self.seen["train"].append(_dropped(batch["frames"]))
            return self.layer(batch["speed"][:, None]).sum()

        def validation_step(self, batch, _):
            self.seen["val"].append(_dropped(batch["frames"]))

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    dm = DemoDataModule(str(dataset), batch_size=4, val_fraction=0.2, history_dropout=1.0)
    probe = Probe()
    trainer = L.Trainer(
        max_steps=3, val_check_interval=3, accelerator="cpu", logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
    )  # fmt: skip
    trainer.fit(probe, datamodule=dm)
    assert len(probe.seen["train"]) == 3 and all(d.all() for d in probe.seen["train"])
    assert probe.seen["val"] and not any(d.any() for d in probe.seen["val"])


def test_the_same_seed_drops_the_same_windows(dataset: Path) -> None:
    def drops(seed: int) -> list[tuple[int, bool]]:
        dm = DemoDataModule(str(dataset), batch_size=8, seed=seed, history_dropout=0.5)
        return [
            (int(i), bool(d))
            for frames, current in _training_epoch(dm)
            for i, d in zip(current, _dropped(frames), strict=True)
        ]

    first = drops(3)
    assert first == drops(3)
    assert first != drops(4)
    share = sum(d for _, d in first) / len(first)
    assert 0.25 < share < 0.75, share


@pytest.mark.parametrize("history", [1, 3])
def test_short_histories_train_end_to_end(dataset: Path, tmp_path: Path, history: int) -> None:
    cfg = _compose(dataset, tmp_path, f"data.history={history}", "data.history_dropout=0.5")
    preflight(cfg)
    result = train(cfg)
    assert result["global_step"] == 2
    ckpt = torch.load(result["last_checkpoint"], weights_only=True)
    hparams = ckpt["hyper_parameters"]
    assert hparams["data_spec"]["history"] == history == hparams["model"]["history"]
    stem = next(w for k, w in ckpt["state_dict"].items() if k.startswith("net.encoder") and w.dim() == 4)
    assert stem.shape[1] == 3 * history  # the encoder's first convolution reads 3 channels per frame


@pytest.mark.parametrize("value", [1.5, -0.1])
def test_bad_history_dropout_is_one_sentence(dataset: Path, tmp_path: Path, value: float) -> None:
    sentence = f"data.history_dropout must be in [0, 1], got {value}"
    with pytest.raises(ValueError, match=f"^{re.escape(sentence)}$"):
        DemoDataModule(str(dataset), history_dropout=value)
    with pytest.raises(UserError) as err:
        preflight(_compose(dataset, tmp_path, f"data.history_dropout={value}"))
    assert str(err.value) == sentence


def test_history_that_no_episode_holds_is_refused_before_any_work(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"^data.history=50: .* no training window of 50 frames .*has 30\)"):
        preflight(_compose(dataset, tmp_path, "data.history=50"))
    with pytest.raises(UserError, match=r"^data.history must be <= 64 frames, got 100$"):
        preflight(_compose(dataset, tmp_path, "data.history=100"))
    with pytest.raises(UserError, match=r"^data.history=6: data.val_fraction=0.05 holds out no 6 .*most 5\)"):
        preflight(_compose(dataset, tmp_path, "data.val_fraction=0.05"))
    short = make_synthetic_store(tmp_path / "short", [8, 8])
    with pytest.raises(
        DatasetError, match=f"^data.history=10: {re.escape(str(short))} has no training window"
    ):
        DemoDataModule.from_cfg({"path": str(dataset), "val_path": str(short), "history": 10})
    with pytest.raises(DatasetError, match=r"^data\.history=50: "):
        DemoDataModule(str(dataset), history=50).setup()  # built directly: refused at setup


def test_mtlfd_train_names_data_history_in_one_line(dataset: Path, tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "mtlfd.cli.train", *SMALL, f"data.path={dataset}", "data.history=50",
         f"hydra.run.dir={tmp_path}/run"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mtlfd-train: data.history=50: "), lines
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_a_finished_dataset_with_generation_on_is_checked_before_any_work(tmp_path: Path) -> None:
    from mtlfd.data import store

    finished = make_synthetic_store(tmp_path / "ds", LENGTHS)
    store.update_card(finished, finished=True)  # what mtlfd-generate writes when it is done
    small = [o for o in SMALL if o != "data.generate=null"]  # the default: generate when missing
    run = subprocess.run(
        [sys.executable, "-m", "mtlfd.cli.train", *small, f"data.path={finished}", "data.history=50",
         f"hydra.run.dir={tmp_path}/run"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mtlfd-train: data.history=50: "), lines
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").rglob("*.ckpt"))
