"""Batched image augmentation on the device: the paper's blur, noise, pixel dropout, grayscale,
contrast and intensity shift.

Every augmentation works on a whole batch of windows ``(B, T, 3, H, W)`` float in [0, 1] at once
(on the GPU when the batch is there), instead of per sample in CPU workers: measured on this CPU,
per-sample torchvision costs ~60 ms per 320x180 window. Each window draws its own parameters and
applies them to all of its T frames, so the motion between frames stays real; only the pixel-level
draws of noise and dropout differ per frame, as sensor noise does.

An augmentation is an :data:`mtlfd.registries.AUGMENTATIONS` entry, built from
``{"type": name, "p": probability, ...}``; its ``__call__(frames, generator)`` returns the augmented
batch. A config lists them as ``{name: kwargs}``, applied in that order by :class:`BatchAugment`;
:class:`HistoryDropout` (``data.history_dropout``, the copycat check) comes after them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torchvision.transforms.v2 import functional as tvf

from mtlfd.registries import AUGMENTATIONS

#: ITU-R 601 luma weights (torchvision's ``rgb_to_grayscale``).
_LUMA = torch.tensor([0.2989, 0.587, 0.114])


def _uniform(
    shape: tuple[int, ...], bounds: Sequence[float], like: torch.Tensor, gen: torch.Generator | None
):
    lo, hi = float(bounds[0]), float(bounds[1])
    return lo + (hi - lo) * torch.rand(shape, generator=gen, device=like.device, dtype=like.dtype)


def _per_window(values: torch.Tensor) -> torch.Tensor:
    """(B,) or (B, C) per-window values broadcast over (B, T, C, H, W)."""
    return values.reshape(values.shape[0], 1, -1, 1, 1)


class _Augmentation:
    """Applies :meth:`apply` to a random subset of windows, each chosen with probability ``p``."""

    def __init__(self, p: float) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{type(self).__name__} probability p must be in [0, 1], got {p}")
        self.p = p

    @staticmethod
    def _check_range(name: str, bounds: Sequence[float], lo: float, hi: float) -> tuple[float, float]:
        if len(bounds) != 2 or not lo <= bounds[0] <= bounds[1] <= hi:
            raise ValueError(
                f"{name} must be [low, high] with {lo} <= low <= high <= {hi}, got {list(bounds)}"
            )
        return float(bounds[0]), float(bounds[1])

    def __call__(self, frames: torch.Tensor, gen: torch.Generator | None = None) -> torch.Tensor:
        """Augments the chosen windows of ``frames`` (B, T, 3, H, W) IN PLACE and returns ``frames``."""
        chosen = torch.nonzero(torch.rand(frames.shape[0], generator=gen, device=frames.device) < self.p)[
            :, 0
        ]
        if len(chosen) == len(frames):  # every window: no gather / scatter copies
            result = self.apply(frames, gen).clamp_(0.0, 1.0)
            return result if result is frames else frames.copy_(result)
        if len(chosen):
            result = self.apply(frames.index_select(0, chosen), gen).clamp_(0.0, 1.0)
            frames.index_copy_(0, chosen, result)
        return frames

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        """Returns the augmented windows (unclamped); may reuse ``frames``' memory."""
        raise NotImplementedError


@AUGMENTATIONS.register("gaussian_blur")
class GaussianBlur(_Augmentation):
    """Separable Gaussian blur with a per-window sigma (pixels) drawn from ``sigma``, kernel ``kernel`` px."""

    def __init__(self, p: float = 0.3, sigma: Sequence[float] = (0.3, 1.5), kernel: int = 5) -> None:
        super().__init__(p)
        self.sigma = self._check_range("gaussian_blur sigma", sigma, 1e-3, 10.0)
        if kernel < 3 or kernel % 2 == 0:
            raise ValueError(f"gaussian_blur kernel must be an odd size >= 3 pixels, got {kernel}")
        self.kernel = kernel

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        b, t, c, h, w = frames.shape
        sigma = _uniform((b,), self.sigma, frames, gen)
        x = torch.arange(self.kernel, device=frames.device, dtype=frames.dtype) - self.kernel // 2
        taps = torch.exp(-0.5 * (x[None] / sigma[:, None]) ** 2)
        taps = (taps / taps.sum(dim=1, keepdim=True)).repeat_interleave(t * c, dim=0)  # (B*T*C, k)
        pad = self.kernel // 2
        # one channel group per (window, frame, colour): every window gets its own kernel in one conv
        flat = frames.reshape(1, b * t * c, h, w)
        flat = torch.nn.functional.pad(flat, (pad, pad, pad, pad), mode="reflect")
        flat = torch.nn.functional.conv2d(flat, taps[:, None, None, :], groups=b * t * c)
        flat = torch.nn.functional.conv2d(flat, taps[:, None, :, None], groups=b * t * c)
        return flat.reshape(b, t, c, h, w)


@AUGMENTATIONS.register("gaussian_noise")
class GaussianNoise(_Augmentation):
    """Additive Gaussian noise; its standard deviation (intensity units, [0, 1] scale) is drawn per window."""

    def __init__(self, p: float = 0.3, std: Sequence[float] = (0.0, 0.05)) -> None:
        super().__init__(p)
        self.std = self._check_range("gaussian_noise std", std, 0.0, 1.0)

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        std = _per_window(_uniform((frames.shape[0],), self.std, frames, gen))
        noise = torch.randn(frames.shape, generator=gen, device=frames.device, dtype=frames.dtype)
        return frames.add_(noise.mul_(std))


@AUGMENTATIONS.register("pixel_dropout")
class PixelDropout(_Augmentation):
    """Sets random pixels (all channels) to black; the dropout rate is drawn per window from ``rate``."""

    def __init__(self, p: float = 0.2, rate: Sequence[float] = (0.0, 0.05)) -> None:
        super().__init__(p)
        self.rate = self._check_range("pixel_dropout rate", rate, 0.0, 1.0)

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        b, t, _, h, w = frames.shape
        rate = _per_window(_uniform((b,), self.rate, frames, gen))
        keep = torch.rand((b, t, 1, h, w), generator=gen, device=frames.device, dtype=frames.dtype) >= rate
        return frames.mul_(keep)


@AUGMENTATIONS.register("grayscale")
class Grayscale(_Augmentation):
    """Replaces the colour by its luma (ITU-R 601 weights, torchvision's ``rgb_to_grayscale``)."""

    def __init__(self, p: float = 0.1) -> None:
        super().__init__(p)

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        return frames.copy_(tvf.rgb_to_grayscale(frames).expand_as(frames))


@AUGMENTATIONS.register("contrast")
class Contrast(_Augmentation):
    """Scales each frame's deviation from its mean luma by a per-window ``factor`` (1 = unchanged)."""

    def __init__(self, p: float = 0.3, factor: Sequence[float] = (0.6, 1.4)) -> None:
        super().__init__(p)
        self.factor = self._check_range("contrast factor", factor, 0.0, 10.0)

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        factor = _per_window(_uniform((frames.shape[0],), self.factor, frames, gen))
        # mean luma of each frame = luma of the channel means (one pass instead of a grayscale image)
        channel_means = frames.mean(dim=(-2, -1))  # (B, T, 3)
        mean = (channel_means * _LUMA.to(frames)).sum(-1)[..., None, None, None]
        return frames.sub_(mean).mul_(factor).add_(mean)


@AUGMENTATIONS.register("intensity_shift")
class IntensityShift(_Augmentation):
    """Adds a per-window offset (per colour channel if ``per_channel``) drawn from ``shift``, [0, 1] units."""

    def __init__(
        self, p: float = 0.3, shift: Sequence[float] = (-0.1, 0.1), per_channel: bool = True
    ) -> None:
        super().__init__(p)
        self.shift = self._check_range("intensity_shift shift", shift, -1.0, 1.0)
        self.per_channel = per_channel

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        shape = (frames.shape[0], 3 if self.per_channel else 1)
        return frames.add_(_per_window(_uniform(shape, self.shift, frames, gen)))


class HistoryDropout(_Augmentation):
    """Replaces every past frame of a chosen window by its current (last) frame: the copycat check.

    After Wen et al. 2021, "Fighting Copycat Agents in Behavioral Cloning from Observation
    Histories": with the speed already an input, a frame stack lets the network read the past action
    off the motion between frames and copy it. A dropped window carries no motion cue, so its control
    must come from the current scene, the speed and the command. It is also what a policy sees at an
    episode start, where :class:`mtlfd.eval.policy.Policy` fills its history with the first frame.

    Not an AUGMENTATIONS entry: ``data.history_dropout`` sets it, and :class:`BatchAugment` applies it
    after the image augmentations, so the frames of a dropped window are exact copies.
    """

    def apply(self, frames: torch.Tensor, gen: torch.Generator | None) -> torch.Tensor:
        frames[:, :-1] = frames[:, -1:]
        return frames


class BatchAugment:
    """The configured augmentations applied in order to a batch of windows, then history dropout.

    Args:
        cfg: ``{name: kwargs}`` of AUGMENTATIONS entries (``None`` or a null kwargs entry disables it).
        seed: seed of the generator (one per device), so an augmented epoch is reproducible.
        history_dropout: probability per window of :class:`HistoryDropout`; 0 adds no op and draws
            no random number, so a recipe without it keeps its random stream.

    Raises:
        RegistryError: for an unknown augmentation name, listing the valid ones.
    """

    def __init__(
        self, cfg: Mapping[str, Mapping | None] | None, seed: int = 0, history_dropout: float = 0.0
    ) -> None:
        self.ops = [
            AUGMENTATIONS.build({"type": name, **dict(kwargs)})
            for name, kwargs in (cfg or {}).items()
            if kwargs is not None
        ]
        if history_dropout > 0:
            self.ops.append(HistoryDropout(history_dropout))
        self.seed = seed
        self._generators: dict[str, torch.Generator] = {}

    def generator(self, device: torch.device) -> torch.Generator:
        """The generator for ``device`` (made on first use, seeded with ``seed``)."""
        key = str(device)
        if key not in self._generators:
            self._generators[key] = torch.Generator(device=device).manual_seed(self.seed)
        return self._generators[key]

    def __call__(self, frames: torch.Tensor, inplace: bool = False) -> torch.Tensor:
        """Augments ``frames`` (B, T, 3, H, W) float in [0, 1], in place if ``inplace`` (saves a copy)."""
        if frames.ndim != 5 or frames.shape[2] != 3:
            raise ValueError(f"augmentation expects frames (B, T, 3, H, W), got {tuple(frames.shape)}")
        gen = self.generator(frames.device)
        frames = frames if inplace else frames.clone()
        for op in self.ops:
            frames = op(frames, gen)
        return frames

    def __bool__(self) -> bool:
        return bool(self.ops)
