"""Drawing the aggregate's frames by how much the policy's controls disagreed with the expert's.

With ``dagger.disagreement_weight: w``, a training window is drawn with weight ``1 + w * d``, ``d``
being its current frame's largest ``|policy control - expert control|`` over the controls of
``dagger.disagreement_on`` (default ``[brake]``), capped at 1; 0 on the demonstrations, which no
policy drove. The frames where the policy brakes too little (the traffic cell's rear-end
collisions) or too much (the stops that never start again) then come up more often, as in
Learning by Cheating (Chen et al., 2019), whose replay buffer samples rollout frames in proportion
to the student-teacher disagreement. LBC measures it on the waypoints (steering and speed alike)
and refreshes it with the training loss each epoch; here it is the listed controls, fixed at the
rollout that recorded the frame. On the brake alone the weight replays the frames where the policy
failed to brake more than those where it failed to go (experiments/traffic_levers, the stand-and-go
probe); ``[steer, throttle, brake]`` weighs every control's miss.

The weighting itself is :func:`mtlfd.data.sampling.window_weights`' ``disagreement`` entry;
this module supplies ``d``: :class:`AggregateDataModule` adds it to the training labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mtlfd.dagger.collect import POLICY_CONTROLS
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.sampling import DISAGREEMENT
from mtlfd.data.store import DatasetError, DemoStore
from mtlfd.names import CONTROLS


def disagreement(root: str | Path, controls: Sequence[str] = ("brake",)) -> np.ndarray:
    """The largest ``|policy control - expert control|`` over ``controls`` (of ``names.CONTROLS``),
    capped at 1, of every frame of the dataset at ``root``, episodes back to back in the order
    :meth:`DemoStore.load` lays them; 0 on episodes that are not DAgger rollouts.

    Raises:
        DatasetError: a rollout recorded without :data:`~mtlfd.dagger.collect.POLICY_CONTROLS`.
        ValueError: a control that is not in ``names.CONTROLS``.
    """
    columns = control_columns(controls)
    demos = DemoStore(root)
    parts = []
    for index, frames in demos.lengths().items():
        if demos.attrs(index).get("source") != "dagger":
            parts.append(np.zeros(frames, np.float32))
            continue
        if not (demos.episodes[index] / POLICY_CONTROLS / "zarr.json").is_file():
            raise DatasetError(
                f"{demos.episodes[index]} holds no {POLICY_CONTROLS} (recorded by an older mtlfd), so its "
                "disagreement is unknown; record the run's rollouts again or unset "
                "dagger.disagreement_weight"
            )
        proposed = demos.read(index, POLICY_CONTROLS)[:, columns]
        gap = np.abs(proposed - demos.read(index, "controls")[:, columns]).max(axis=1)
        parts.append(np.minimum(gap, 1.0).astype(np.float32))
    return np.concatenate(parts)


def control_columns(controls: Sequence[str]) -> list[int]:
    """Columns of ``controls`` in a control vector.

    Raises:
        ValueError: none given, or a name that is not in ``names.CONTROLS`` (listing them).
    """
    unknown = [c for c in controls if c not in CONTROLS]
    if unknown or not controls:
        raise ValueError(
            f"dagger.disagreement_on={list(controls)} must list controls of {', '.join(CONTROLS)}"
        )
    return [CONTROLS.index(c) for c in controls]


class AggregateDataModule(DemoDataModule):
    """The aggregate's :class:`DemoDataModule` whose training labels also hold each frame's
    disagreement (:data:`mtlfd.data.sampling.DISAGREEMENT`), for ``data.sampling.disagreement``.

    Args:
        disagreement_on: the controls whose disagreement counts (:func:`disagreement`).
        **kwargs: those of :class:`DemoDataModule`.
    """

    def __init__(self, *args: Any, disagreement_on: Sequence[str] = ("brake",), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        control_columns(disagreement_on)  # refused before any frame is read
        self.disagreement_on = tuple(disagreement_on)

    def setup(self, stage: str | None = None) -> None:
        """Loads the windows (see :meth:`DemoDataModule.setup`) and adds the disagreement labels."""
        super().setup(stage)
        labels = self.train_set.labels
        if DISAGREEMENT not in labels:
            labels[DISAGREEMENT] = disagreement(self.path, self.disagreement_on)
