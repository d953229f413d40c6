"""DAgger refuses demonstrations recorded with another camera than its rollouts render."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fixtures_data import make_synthetic_store

from mtlfd.dagger.loop import check_demo_camera


def _demos(tmp_path: Path, camera: dict) -> Path:
    root = make_synthetic_store(tmp_path / "demos", [20], height=36, width=64)
    card = json.loads((root / "card.json").read_text())
    card["sim"]["sensors"] = {"rgb": camera}
    (root / "card.json").write_text(json.dumps(card))
    return root


def test_the_recording_camera_passes(tmp_path: Path) -> None:
    camera = {"type": "front_camera", "width": 64, "height": 36, "fov_deg": 100.0}
    check_demo_camera(_demos(tmp_path, camera), {"sensors": {"rgb": camera}})


@pytest.mark.parametrize(
    ("rollout_camera", "message"),
    [
        ({"type": "focus_camera", "width": 128, "height": 36}, "recorded on 64x36 frames, not the 128x36 of"),
        ({"type": "focus_camera", "width": 64, "height": 36}, "recorded with a front_camera camera, not the"),
        ({"type": "front_camera", "width": 64, "height": 36, "fov_deg": 70.0}, "with a 100.0 deg camera"),
    ],
)
def test_another_camera_is_refused_in_one_sentence(
    tmp_path: Path, rollout_camera: dict, message: str
) -> None:
    demos = _demos(tmp_path, {"type": "front_camera", "width": 64, "height": 36, "fov_deg": 100.0})
    with pytest.raises(ValueError, match=message) as err:
        check_demo_camera(demos, {"sensors": {"rgb": rollout_camera}})
    assert str(err.value).startswith(f"data.path {demos} ") and str(err.value).endswith("with it")
    assert str(err.value).count(". ") == 0
