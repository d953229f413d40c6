"""The DataModule's oversampling of rare events and its separate validation dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from fixtures_data import make_synthetic_store

from mtlfd.data.datamodule import DemoDataModule


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_synthetic_store(tmp_path_factory.mktemp("sampling") / "demos", [60, 60])


def _braking_share(dm: DemoDataModule) -> float:
    dm.setup()
    torch.manual_seed(0)
    brakes = [batch["controls"][:, 2] > 0.1 for _ in range(3) for batch in dm.train_dataloader()]
    return float(torch.cat(brakes).float().mean())


def test_oversampling_draws_the_weighted_event_more_often(demos: Path) -> None:
    uniform = DemoDataModule(str(demos), history=2, batch_size=8, val_fraction=0.0)
    weighted = DemoDataModule(str(demos), history=2, batch_size=8, val_fraction=0.0, sampling={"brake": 20.0})
    # synthetic brake labels are uniform in [0, 1]: ~90% of frames "brake"; a weight of 20 on them
    # leaves the rest at ~1/(1 + 20 * 9) of the draws
    assert _braking_share(uniform) < 0.97
    assert _braking_share(weighted) > 0.98


def test_bad_sampling_fails_before_loading(demos: Path) -> None:
    with pytest.raises(ValueError, match=r"data\.sampling: unknown event 'stops'"):
        DemoDataModule(str(demos), sampling={"stops": 2.0})
    with pytest.raises(ValueError, match=r"data\.sampling\.turn=0\.0 must be > 0"):
        DemoDataModule(str(demos), sampling={"turn": 0.0})


def test_val_path_validates_on_another_dataset_and_trains_on_all_of_path(demos: Path, tmp_path: Path) -> None:
    val = make_synthetic_store(tmp_path / "val", [30])
    dm = DemoDataModule(str(demos), history=2, batch_size=4, val_fraction=0.5, val_path=str(val))
    dm.setup()
    assert len(dm.train_set) == 2 * (60 - 1)  # every window of both episodes: no tail held out
    assert len(dm.val_set) == 30 - 1
    assert np.isclose(float(dm.val_set.labels["speed"][29]), 2.9)  # the val episode's own labels
