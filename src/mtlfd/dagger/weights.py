"""Drawing the aggregate's frames by how much the policy's brake disagreed with the expert's.

With ``dagger.disagreement_weight: w``, a training window is drawn with weight ``1 + w * d``, ``d``
being its current frame's ``|policy brake - expert brake|`` (0 on the demonstrations, which no
policy drove). The frames where the policy brakes too little (the traffic cell's rear-end
collisions) or too much (the stops that never start again) then come up more often, as in
Learning by Cheating (Chen et al., 2019), whose replay buffer samples rollout frames in proportion
to the student-teacher disagreement. LBC measures it on the waypoints and refreshes it with the
training loss each epoch; here it is the brake, fixed at the rollout that recorded the frame.

The weighting itself is :func:`mtlfd.data.sampling.window_weights`' ``brake_disagreement`` entry;
this module supplies ``d``: :class:`AggregateDataModule` adds it to the training labels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mtlfd.dagger.collect import POLICY_CONTROLS
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.sampling import DISAGREEMENT
from mtlfd.data.store import DatasetError, DemoStore
from mtlfd.names import BRAKE


def brake_disagreement(root: str | Path) -> np.ndarray:
    """``|policy brake - expert brake|`` of every frame of the dataset at ``root``, episodes back to
    back in the order :meth:`DemoStore.load` lays them; 0 on episodes that are not DAgger rollouts.

    Raises:
        DatasetError: a rollout recorded without :data:`~mtlfd.dagger.collect.POLICY_CONTROLS`.
    """
    demos = DemoStore(root)
    parts = []
    for index, frames in demos.lengths().items():
        if demos.attrs(index).get("source") != "dagger":
            parts.append(np.zeros(frames, np.float32))
            continue
        if not (demos.episodes[index] / POLICY_CONTROLS / "zarr.json").is_file():
            raise DatasetError(
                f"{demos.episodes[index]} holds no {POLICY_CONTROLS} (recorded by an older mtlfd), so its "
                "brake disagreement is unknown; record the run's rollouts again or unset "
                "dagger.disagreement_weight"
            )
        proposed = demos.read(index, POLICY_CONTROLS)[:, BRAKE]
        parts.append(np.abs(proposed - demos.read(index, "controls")[:, BRAKE]))
    return np.concatenate(parts)


class AggregateDataModule(DemoDataModule):
    """The aggregate's :class:`DemoDataModule` whose training labels also hold each frame's brake
    disagreement (:data:`mtlfd.data.sampling.DISAGREEMENT`), for ``data.sampling.brake_disagreement``.

    Args: those of :class:`DemoDataModule`.
    """

    def setup(self, stage: str | None = None) -> None:
        """Loads the windows (see :meth:`DemoDataModule.setup`) and adds the disagreement labels."""
        super().setup(stage)
        labels = self.train_set.labels
        if DISAGREEMENT not in labels:
            labels[DISAGREEMENT] = brake_disagreement(self.path)
