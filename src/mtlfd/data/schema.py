"""The on-disk schema of a demonstration dataset: which arrays an episode holds, their dtypes and chunks.

One episode is a zarr group of arrays with time as the first axis (``T`` recorded frames). The
schema is versioned: a reader refuses a dataset whose ``card.json`` names another version, so a
format change never silently mis-reads old data. See ``docs/dataset.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mtlfd.names import AFFORDANCES, CONTROLS, PRIMITIVES

#: Bump on any change to :data:`ARRAYS` (name, dtype, trailing shape) or to the card layout.
#: 3: the affordances gained the stop-and-go labels (``names.STOP_GO_AFFORDANCES``), 13 -> 22 columns.
#: 4: ``lead_passable``, the lead is a car the expert would pass (22 -> 23 columns).
SCHEMA_VERSION: int = 4

#: Frames per chunk of the image arrays: a 6-frame window touches at most two chunks, so a random
#: window read never decodes a whole episode.
FRAME_CHUNK: int = 8

#: Steps per chunk of the small per-step arrays (labels, poses): one chunk holds most episodes.
STEP_CHUNK: int = 1024

#: Agent slots per step and their columns (kind 0 empty / 1 vehicle / 2 pedestrian).
AGENT_SLOTS: int = 48
AGENT_COLUMNS: tuple[str, ...] = ("kind", "x", "y", "heading", "speed", "length")


@dataclass(frozen=True)
class ArraySpec:
    """One per-step array of an episode.

    Attributes:
        dtype: numpy dtype name stored on disk.
        tail: trailing shape after the time axis; ``None`` entries are image sizes taken from data.
        image: True for frame arrays (chunked by :data:`FRAME_CHUNK` frames, one chunk per frame block).
        doc: what the array holds, with units.
    """

    dtype: str
    tail: tuple[int | None, ...]
    image: bool = False
    doc: str = ""

    def chunks(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        """Chunk shape for an array of ``shape`` (time first)."""
        return ((FRAME_CHUNK if self.image else STEP_CHUNK), *shape[1:])


#: Every array a complete episode holds (annotator outputs such as ``primitives`` included).
ARRAYS: dict[str, ArraySpec] = {
    "rgb": ArraySpec("uint8", (None, None, 3), True, "front camera, (T, H, W, 3) RGB"),
    "bev": ArraySpec("uint8", (None, None, 3), True, "heading-aligned bird's-eye view, (T, h, w, 3)"),
    "speed": ArraySpec("float32", (), doc="ego speed, m/s"),
    "command": ArraySpec("int8", (), doc="route command, index into names.COMMANDS"),
    "controls": ArraySpec("float32", (len(CONTROLS),), doc="clean expert steer/throttle/brake (the label)"),
    "executed": ArraySpec("float32", (len(CONTROLS),), doc="noisy controls actually driven"),
    "noise": ArraySpec("bool", (), doc="True while injected noise perturbs the executed controls"),
    "affordances": ArraySpec("float32", (len(AFFORDANCES),), doc="names.AFFORDANCES: m, m/s, fractions, flags"),
    "affordance_mask": ArraySpec("bool", (len(AFFORDANCES),), doc="True = the affordance is present"),
    "primitives": ArraySpec("bool", (len(PRIMITIVES),), doc="8 action primitives (multi-label)"),
    "ego_pose": ArraySpec("float32", (4,), doc="x m, y m (down), heading rad (+ right), speed m/s"),
    "lane_offset": ArraySpec("float32", (), doc="lateral offset from the lane centre, m, + right"),
    "yaw_rate": ArraySpec("float32", (), doc="heading rate, rad/s, + right"),
    "in_junction": ArraySpec("bool", (), doc="True inside an intersection"),
    "manoeuvre": ArraySpec("int8", (), doc="expert lane manoeuvre, index into names.MANOEUVRES"),
    "stop_reason": ArraySpec("int8", (), doc="why the ego stands still, index into names.STOP_REASONS"),
    "agents": ArraySpec("float32", (AGENT_SLOTS, len(AGENT_COLUMNS)), doc="nearest agents, AGENT_COLUMNS"),
    "time": ArraySpec("float32", (), doc="simulated time since reset, s"),
}

#: Arrays a training batch reads (the rest are kept for labels, analysis and re-annotation).
TRAINING_KEYS: tuple[str, ...] = (
    "rgb",
    "speed",
    "command",
    "controls",
    "affordances",
    "affordance_mask",
    "primitives",
)


def episode_name(index: int) -> str:
    """The group name of episode ``index`` (``ep_000042``); indices are seed offsets from ``base_seed``."""
    if index < 0:
        raise ValueError(f"episode index must be >= 0, got {index}")
    return f"ep_{index:06d}"


def episode_index(name: str) -> int | None:
    """Inverse of :func:`episode_name`; ``None`` for any other name (temp folders, stray files)."""
    if not name.startswith("ep_") or not name[3:].isdigit():
        return None
    return int(name[3:])


def validate_episode(arrays: Mapping[str, np.ndarray]) -> int:
    """Checks that ``arrays`` form one episode of this schema; returns its length ``T``.

    Raises:
        ValueError: naming the first missing, mis-shaped or empty array.
    """
    missing = [name for name in ARRAYS if name not in arrays]
    if missing:
        raise ValueError(f"episode is missing arrays {missing}")
    length = len(arrays["speed"])
    if length == 0:
        raise ValueError("episode has no frames")
    for name, spec in ARRAYS.items():
        shape = np.shape(arrays[name])
        tail_ok = len(shape) == 1 + len(spec.tail) and all(
            want is None or want == got for want, got in zip(spec.tail, shape[1:], strict=True)
        )
        if shape[0] != length or not tail_ok:
            raise ValueError(f"episode array '{name}' has shape {shape}; expected ({length}, {spec.tail})")
    return length
