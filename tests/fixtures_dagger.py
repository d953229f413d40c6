"""A DAgger run small enough for a test: 4 demonstration episodes, 10 + 6 training steps, 3 rollouts."""

from __future__ import annotations

import sys
from pathlib import Path

from fixtures_data import SMALL_CAMERA


def tiny_dagger_command(run: Path, *extra: str) -> list[str]:
    """``mtlfd-dagger`` on the tiny town with a 64x36 camera into ``run`` (demos next to it), plus ``extra``
    overrides."""
    return [
        sys.executable, "-m", "mtlfd.cli.dagger", f"hydra.run.dir={run}", f"data.path={run.parent / 'demos'}",
        f"++sim.sensors.rgb={SMALL_CAMERA}", "data.generate.episodes=4", "data.generate.max_frames=40",
        "data.generate.frames=null", "dagger.beta=[1.0,0.5]", "dagger.steps=[10,6]", "dagger.episodes=3",
        "dagger.max_frames=30", "dagger.workers=1", "suite.cells=[[straight,empty]]", "suite.seeds=[0]",
        "trainer.val_check_interval=5", "trainer.enable_progress_bar=false", "model.feature_dim=64", *extra,
    ]  # fmt: skip
