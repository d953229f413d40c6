"""DataSpec: what a policy was trained on, read from datasets and envs, and the one compatibility check."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from fixtures_data import make_synthetic_store

from mtlfd.data.schema import SCHEMA_VERSION
from mtlfd.data.spec import DataSpec
from mtlfd.names import AFFORDANCES

TRAINED = DataSpec(
    history=6, height=36, width=64, camera={"type": "front_camera", "fov_deg": 100.0},
    affordances=("lead_distance", "lead_speed"), schema_version=3,
)  # fmt: skip


def test_round_trips_through_plain_values_and_reads_old_checkpoints() -> None:
    assert DataSpec.from_dict(TRAINED.to_dict()) == TRAINED
    assert TRAINED.to_dict()["affordances"] == ["lead_distance", "lead_speed"]  # JSON-ready
    old = DataSpec.from_dict(
        {"history": 6, "height": 36, "width": 64, "camera": {}}
    )  # before labels were kept
    assert (old.affordances, old.schema_version, old.fov_deg) == (None, None, None)
    assert old.to_dict() == {"history": 6, "height": 36, "width": 64, "camera": {}}
    assert DataSpec.from_dict(None) == DataSpec()


def test_reads_what_a_dataset_holds(tmp_path: Path) -> None:
    path = make_synthetic_store(tmp_path / "demos", [12, 9], height=18, width=32)
    spec = DataSpec.from_dataset(path, history=4)
    assert (spec.history, spec.height, spec.width) == (4, 18, 32)
    assert (spec.affordances, spec.schema_version) == (AFFORDANCES, SCHEMA_VERSION)


def test_reads_what_an_env_renders() -> None:
    env = SimpleNamespace(
        observation_space={"rgb": SimpleNamespace(shape=(72, 128, 3))},
        unwrapped=SimpleNamespace(
            cfg=SimpleNamespace(sensors={"rgb": {"type": "front_camera", "fov_deg": 90.0}})
        ),
    )
    spec = DataSpec.from_env(env)
    assert (spec.height, spec.width, spec.fov_deg, spec.history) == (72, 128, 90.0, None)


def test_the_one_check_names_the_first_mismatch_in_one_sentence() -> None:
    def mismatch(**given: object) -> str | None:
        return TRAINED.mismatch(DataSpec(**given), "ckpt", "the env camera")

    assert mismatch(height=36, width=64, camera={"fov_deg": 100.0}) is None
    assert mismatch() is None  # nothing known: nothing to compare
    assert (
        mismatch(height=180, width=320)
        == "ckpt was trained on 64x36 frames, not the 320x180 of the env camera"
    )
    assert mismatch(camera={"type": "focus_camera"}) == (
        "ckpt was trained with a front_camera camera, not the focus_camera of the env camera"
    )
    assert mismatch(history=3) == "ckpt was trained on windows of 6 frames, not the 3 of the env camera"
    assert mismatch(camera={"fov_deg": 70}) == (
        "ckpt was trained with a 100.0 deg camera, not the 70.0 deg of the env camera"
    )
    assert mismatch(schema_version=2) == "ckpt was trained on dataset schema v3, not the v2 of the env camera"
    assert mismatch(affordances=("lead_distance",)) == (
        "ckpt was trained on 2 affordances, not the 1 of the env camera "
        "(column 1: lead_speed against nothing)"
    )
