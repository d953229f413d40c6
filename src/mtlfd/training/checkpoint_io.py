"""Checkpoint writing that a SIGKILL cannot corrupt: write to a temporary file, then rename.

Lightning writes a checkpoint straight to its final name, so a kill during the write leaves a
truncated ``last.ckpt`` that the next ``ckpt_path=last`` cannot load. ``os.replace`` is atomic on a
local filesystem: readers see the previous checkpoint or the new one, never half of one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` with write-to-temp-then-rename saves."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any = None
    ) -> None:
        """Saves ``checkpoint`` to ``path`` atomically (``<path>.tmp`` first, fsynced, then renamed)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("wb") as file:
            torch.save(checkpoint, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
