"""Batched augmentations: per-window parameters shared by all frames, ranges respected, errors clear."""

from __future__ import annotations

import pytest
import torch

from mtlfd.data.augment import BatchAugment
from mtlfd.registries import AUGMENTATIONS
from mtlfd.registry import RegistryError

PAPER_SET = ("gaussian_blur", "gaussian_noise", "pixel_dropout", "grayscale", "contrast", "intensity_shift")


def windows(b: int = 8, t: int = 6, h: int = 12, w: int = 16) -> torch.Tensor:
    """Identical frames in every window so that any frame-to-frame difference comes from augmentation."""
    frame = torch.rand(1, 1, 3, h, w, generator=torch.Generator().manual_seed(0))
    return frame.expand(b, t, 3, h, w).contiguous()


@pytest.mark.parametrize("name", PAPER_SET)
def test_every_augmentation_changes_frames_and_stays_in_range(name):
    frames = windows()
    out = BatchAugment({name: {"p": 1.0}}, seed=1)(frames)
    assert out.shape == frames.shape and out.dtype == frames.dtype
    assert out.min() >= 0.0 and out.max() <= 1.0
    assert not torch.allclose(out, frames)


@pytest.mark.parametrize("name", ["gaussian_blur", "grayscale", "contrast", "intensity_shift"])
def test_deterministic_augmentations_treat_all_frames_of_a_window_alike(name):
    out = BatchAugment({name: {"p": 1.0}}, seed=2)(windows())
    assert torch.allclose(out, out[:, :1].expand_as(out), atol=1e-6), "frames of one window differ"
    if name != "grayscale":  # the only one without a parameter
        assert not torch.allclose(out[0], out[1]), "windows should draw their own parameters"


def test_noise_strength_is_shared_within_a_window():
    out = BatchAugment({"gaussian_noise": {"p": 1.0, "std": [0.0, 0.2]}}, seed=3)(
        torch.full((16, 6, 3, 32, 32), 0.5)
    )
    std = (out - 0.5).std(dim=(2, 3, 4))  # (B, T)
    assert (std.std(dim=1) < 0.02).all()
    assert std.mean(dim=1).std() > 0.02


def test_probability_zero_is_identity_and_seed_reproduces():
    frames = windows()
    assert torch.equal(BatchAugment({"contrast": {"p": 0.0}})(frames), frames)
    cfg = {name: {"p": 0.5} for name in PAPER_SET}
    assert torch.equal(BatchAugment(cfg, seed=4)(frames), BatchAugment(cfg, seed=4)(frames))
    assert not BatchAugment(None)


def test_registry_holds_the_paper_set_and_bad_config_fails():
    assert set(PAPER_SET) <= set(AUGMENTATIONS.names())
    with pytest.raises(RegistryError, match="valid names"):
        BatchAugment({"blurr": {}})
    with pytest.raises(ValueError, match="probability p must be in"):
        BatchAugment({"grayscale": {"p": 2}})
    with pytest.raises(ValueError, match="contrast factor must be"):
        BatchAugment({"contrast": {"factor": [1.5, 0.5]}})
    with pytest.raises(ValueError, match=r"expects frames \(B, T, 3, H, W\)"):
        BatchAugment({"grayscale": {}})(torch.zeros(2, 3, 8, 8))
