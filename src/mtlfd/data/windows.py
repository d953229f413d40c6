"""Training windows: ``history`` consecutive frames of one episode, ending at the labelled current frame.

Episodes are laid back to back in one time axis (``starts`` holds their offsets). The validation set
is the last ``val_fraction`` of that axis — whole episodes at the end plus the tail of the episode
the cut falls in — so, like the paper's held-out 10,000-frame sequence, it is contiguous driving the
training set never sees. Windows are built inside *segments* (an episode, or a part of one split by
the cut), so no window crosses an episode boundary or mixes training and validation frames.

Frames are served from memory (decoded once, uint8) when they fit in ``memory_budget_gb``, else read
from zarr per window. ``__getitems__`` gathers a whole batch with one fancy index, which is what makes
the in-memory path fast (thousands of windows/s on one core).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from mtlfd.data.schema import TRAINING_KEYS, episode_name
from mtlfd.data.store import (
    EPISODES,
    DatasetError,
    DemoStore,
    NonFiniteError,
    describe_frames,
    non_finite_frames,
)

#: Per-frame label arrays of a batch and the dtype they are served in.
LABEL_DTYPES: dict[str, torch.dtype] = {
    "speed": torch.float32,
    "command": torch.int64,
    "controls": torch.float32,
    "affordances": torch.float32,
    "affordance_mask": torch.bool,
    "primitives": torch.float32,
}

#: Where each window's current frame comes from, served with every batch as int64 (B,): the episode
#: index in the store (``ep_000042`` -> 42) and the frame within that episode. Training names them
#: when it meets a non-finite loss (:class:`mtlfd.training.callbacks.StopOnNonFinite`).
ID_KEYS: tuple[str, ...] = ("episode_index", "frame_index")


def split_segments(starts: np.ndarray, val_fraction: float) -> tuple[list[range], list[range]]:
    """Cuts the episodes laid end to end into training and validation segments.

    Args:
        starts: (E+1,) frame offsets of the episodes (episode ``e`` = ``starts[e]:starts[e+1]``).
        val_fraction: share of all frames held out at the end of the time axis, in [0, 1).

    Returns:
        ``(train, val)`` lists of frame ranges, each inside one episode.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    cut = int(starts[-1]) - round(int(starts[-1]) * val_fraction)
    train, val = [], []
    for a, b in zip(starts[:-1].tolist(), starts[1:].tolist(), strict=True):
        if a < cut:
            train.append(range(a, min(b, cut)))
        if b > cut:
            val.append(range(max(a, cut), b))
    return train, val


def window_ends(segments: Sequence[range], history: int) -> np.ndarray:
    """Index of the current (last) frame of every window of ``history`` frames that fits in a segment."""
    ends = [np.arange(seg.start + history - 1, seg.stop) for seg in segments if len(seg) >= history]
    return np.concatenate(ends).astype(np.int64) if ends else np.zeros(0, np.int64)


def split_windows(
    starts: np.ndarray, history: int, val_fraction: float, path: str
) -> tuple[np.ndarray, np.ndarray]:
    """The current-frame indices of the training and validation windows of episodes laid end to end.

    It needs the episode offsets only, so a config is checked against a dataset before any frame is
    decoded. Episodes shorter than ``history`` give no window; only a dataset where *no* window fits
    is refused.

    Args:
        starts: (E+1,) frame offsets of the episodes (as from ``DemoStore.load``).
        history: frames per window.
        val_fraction: share of all frames held out at the end of the time axis, in [0, 1).
        path: the dataset, as the error names it.

    Returns:
        ``(train_ends, val_ends)``, as from :func:`window_ends`.

    Raises:
        DatasetError: one sentence naming ``data.history``: no training window fits in any episode,
            or (``val_fraction > 0``) none fits in the held-out frames.
    """
    train, val = split_segments(starts, val_fraction)
    train_ends, val_ends = window_ends(train, history), window_ends(val, history)
    if len(train_ends) == 0:
        cut = " before the validation cut" if val_fraction > 0 else ""
        raise DatasetError(
            f"data.history={history}: {path} has no training window of {history} frames (its longest "
            f"episode{cut} has {max(map(len, train), default=0)}); lower data.history or generate "
            "longer episodes"
        )
    if val_fraction > 0 and len(val_ends) == 0:
        raise DatasetError(
            f"data.history={history}: data.val_fraction={val_fraction} holds out no {history} "
            f"consecutive frames of one episode of {path} (at most {max(map(len, val), default=0)}); "
            "raise data.val_fraction or lower data.history"
        )
    return train_ends, val_ends


def check_windows(path: str, history: int, val_fraction: float) -> None:
    """:func:`split_windows` on the episode lengths of ``path`` alone (no frame or label is read).

    Raises:
        DatasetError: an unreadable dataset, or the :func:`split_windows` sentence.
    """
    lengths = list(DemoStore(path).lengths().values())
    split_windows(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64), history, val_fraction, path)


class WindowDataset(Dataset):
    """Windows of ``history`` frames (oldest first) with the labels of the last frame.

    An item is a dict: ``frames`` uint8 (T, H, W, 3) plus the labels of :data:`LABEL_DTYPES`; a
    batch from :meth:`__getitems__` has a leading batch axis. Conversion to float (B, T, 3, H, W)
    and augmentation happen after the transfer to the device (see ``DemoDataModule``).

    Args:
        frames: (N, H, W, 3) uint8 in memory, or a :class:`ZarrFrames` reading from disk.
        labels: per-frame label arrays of length N.
        ends: current-frame indices of the windows (from :func:`window_ends`).
        history: frames per window.
        ids: per-frame arrays of :data:`ID_KEYS` (length N), served with each batch; ``None``
            serves none.
    """

    def __init__(
        self,
        frames: np.ndarray | ZarrFrames,
        labels: Mapping[str, np.ndarray],
        ends: np.ndarray,
        history: int,
        ids: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        self.frames, self.labels, self.ends, self.history = frames, dict(labels), ends, history
        self.ids = dict(ids or {})
        self._offsets = np.arange(-history + 1, 1, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.ends)

    def __getitems__(self, indices: Sequence[int]) -> dict[str, torch.Tensor]:
        """A whole batch at once: one gather for the frames, one per label."""
        ends = self.ends[np.asarray(indices, dtype=np.int64)]
        batch = {"frames": torch.from_numpy(self.frames[ends[:, None] + self._offsets])}
        for key, dtype in LABEL_DTYPES.items():
            batch[key] = torch.from_numpy(np.ascontiguousarray(self.labels[key][ends])).to(dtype)
        for key, values in self.ids.items():
            batch[key] = torch.from_numpy(values[ends])
        return batch

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.__getitems__([index]).items()}


def collate_batch(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``collate_fn`` for a dataset whose ``__getitems__`` already returns a batch."""
    return batch


class ZarrFrames:
    """Frames read from the store per window when the dataset does not fit in memory (~2.5 ms/window).

    Indexing with an (B, T) array of global frame indices returns (B, T, H, W, 3) uint8; each row must
    lie inside one episode (windows never cross one), so a row is one contiguous zarr slice.
    """

    def __init__(self, store: DemoStore, starts: np.ndarray) -> None:
        self.store, self.starts = store, starts
        self.episodes = list(store.episodes)

    def __getitem__(self, rows: np.ndarray) -> np.ndarray:
        out = []
        for row in np.atleast_2d(rows):
            e = int(np.searchsorted(self.starts, row[0], side="right") - 1)
            local = slice(int(row[0] - self.starts[e]), int(row[-1] - self.starts[e]) + 1)
            out.append(self.store.read(self.episodes[e], "rgb", local))
        return np.stack(out)


def frame_ids(episodes: Sequence[int], starts: np.ndarray) -> dict[str, np.ndarray]:
    """The :data:`ID_KEYS` arrays of episodes laid back to back (``starts`` as from ``DemoStore.load``)."""
    lengths = np.diff(starts)
    episode = np.repeat(np.asarray(episodes, np.int64), lengths)
    frame = np.arange(int(starts[-1]), dtype=np.int64) - np.repeat(starts[:-1], lengths)
    return {"episode_index": episode, "frame_index": frame}


def check_labels_finite(labels: Mapping[str, np.ndarray], ids: Mapping[str, np.ndarray], path: str) -> None:
    """Raises :class:`NonFiniteError` for the first label array holding a NaN or an infinity.

    The message names the episode folder, the array and its frames, so the damage can be found
    (``mtlfd-dataset verify`` lists all of it) instead of being learnt as a ``nan`` loss.
    """
    for key, values in labels.items():
        bad = non_finite_frames(values)
        if len(bad):
            episode = int(ids["episode_index"][bad[0]])
            frames = ids["frame_index"][bad[ids["episode_index"][bad] == episode]]
            raise NonFiniteError(
                f"{path}/{EPISODES}/{episode_name(episode)}: array '{key}' holds non-finite values at "
                f"{describe_frames(frames)}; run mtlfd-dataset verify {path} to list every damaged file"
            )


def load_labels(store: DemoStore) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, np.ndarray]]:
    """The training labels of every episode, checked finite (small: no frames are decoded).

    Returns:
        ``(labels, starts, ids)``: label arrays back to back, the (E+1,) episode offsets and the
        :data:`ID_KEYS` arrays.

    Raises:
        DatasetError: a missing or damaged label chunk. NonFiniteError: a NaN or an infinity.
    """
    labels, starts = store.load([k for k in TRAINING_KEYS if k != "rgb"])
    ids = frame_ids(list(store.episodes), starts)
    check_labels_finite(labels, ids, str(store.root))
    return labels, starts, ids


def load_windows(
    path: str, history: int, val_fraction: float, memory_budget_gb: float
) -> tuple[WindowDataset, WindowDataset, DemoStore]:
    """Opens the dataset at ``path`` and builds the training and validation window datasets.

    Raises:
        DatasetError: if the dataset is unreadable, or too short for one window of ``history`` frames
            (checked before any frame is decoded).
        NonFiniteError: if a label holds a NaN or an infinity, naming the episode and the array.
    """
    store = DemoStore(path)
    labels, starts, ids = load_labels(store)
    train_ends, val_ends = split_windows(starts, history, val_fraction, path)  # before any frame
    height, width = store.image_shape()
    frame_bytes = int(starts[-1]) * height * width * 3
    frames: np.ndarray | ZarrFrames
    if frame_bytes <= memory_budget_gb * 1e9:
        frames = store.load(["rgb"])[0]["rgb"]
    else:
        frames = ZarrFrames(store, starts)
    return (
        WindowDataset(frames, labels, train_ends, history, ids),
        WindowDataset(frames, labels, val_ends, history, ids),
        store,
    )
