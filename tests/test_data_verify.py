"""``mtlfd-dataset verify``: every damaged file listed with what is wrong; ``info`` and ``merge``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr
from fixtures_data import make_synthetic_store, synthetic_episode

from mtlfd.cli.dataset import main
from mtlfd.data import store


def _sound_store(root: Path) -> Path:
    """A synthetic dataset whose values are in the verified ranges (fractions in [0, 1])."""
    store.create_store(
        root, {"sim": {"synthetic": True}, "base_seed": 0, "annotators": None, "max_frames": None}
    )
    for index, length in enumerate([20, 12]):
        arrays = synthetic_episode(length, seed=index)
        arrays["affordances"] = np.clip(arrays["affordances"] / 50.0, 0, 1).astype(np.float32)
        store.write_episode(root, index, arrays, {"seed": index})
    store.refresh_card(root)
    return root


def _cli(*args: str) -> subprocess.CompletedProcess:
    code = "import sys; from mtlfd.cli.dataset import main; main(sys.argv[1:])"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)


def test_a_sound_dataset_verifies_and_info_says_so(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = _sound_store(tmp_path / "ds")
    assert store.verification_status(root).startswith("not verified")
    main(["verify", str(root)])
    assert "2 episodes, 32 frames verified" in capsys.readouterr().out
    assert store.verification_status(root).startswith("verified at")
    store.write_episode(root, 2, synthetic_episode(8), {"seed": 2})  # an episode added afterwards
    assert store.verification_status(root).startswith("not verified since the last change")


def test_every_damaged_file_is_listed(tmp_path: Path) -> None:
    root = _sound_store(tmp_path / "ds")
    ep0, ep1 = (root / "episodes" / name for name in ("ep_000000", "ep_000001"))
    (ep0 / "speed" / "c" / "0").unlink()  # a deleted chunk
    chunk = ep0 / "rgb" / "c" / "1" / "0" / "0" / "0"
    chunk.write_bytes(chunk.read_bytes()[:20])  # a truncated chunk
    controls = zarr.open_array(ep1 / "controls", mode="r+")
    controls[3, 0] = np.nan  # a NaN label
    controls[5, 2] = 1.5  # brake out of range
    import shutil

    shutil.rmtree(ep1 / "primitives")  # a deleted array
    meta = json.loads((ep1 / "time" / "zarr.json").read_text())
    meta["data_type"] = "float64"  # metadata rewritten by another tool
    (ep1 / "time" / "zarr.json").write_text(json.dumps(meta))

    _, problems = store.verify(root)
    text = "\n".join(problems)
    assert f"{ep0}/speed/c/0: chunk file is missing" in text
    assert f"{chunk}: chunk is corrupt or truncated" in text
    assert f"{ep1}/controls: non-finite values at frame 3" in text
    assert f"{ep1}/controls: brake outside [0.0, 1.0] at frame 5 (e.g. 1.5)" in text
    assert f"{ep1}/primitives: array is missing" in text
    assert f"{ep1}/time: dtype float64, the schema says float32" in text
    run = _cli("verify", str(root))
    assert run.returncode == 1, run.stdout
    assert run.stdout.splitlines()[-1].endswith(
        "7 problems in 6 files; regenerate or delete the damaged episodes"
    )
    assert store.verification_status(root).startswith("FAILED")


def test_camera_size_is_checked_against_the_card(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    store.create_store(root, {"sim": {"sensors": {"rgb": {"width": 64, "height": 36}}}, "base_seed": 0})
    store.write_episode(root, 0, synthetic_episode(10), {"seed": 0})  # 18 x 32 frames
    _, problems = store.verify(root)
    assert any(p.endswith("rgb: frames are 18x32, the card's camera is 36x64") for p in problems)


def test_not_a_dataset_is_one_sentence_with_exit_code_2(tmp_path: Path) -> None:
    run = _cli("verify", str(tmp_path / "nope"))
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"mtlfd-dataset: no dataset at {tmp_path / 'nope'}: the folder does not exist "
        "(make it with mtlfd-generate)"
    ]


def test_merge_refuses_a_mistyped_source_before_creating_anything(tmp_path: Path) -> None:
    good = make_synthetic_store(tmp_path / "s0", [10])
    run = _cli("merge", str(tmp_path / "all"), str(good), str(tmp_path / "s1_typo"))
    assert run.returncode == 2 and "s1_typo: the folder does not exist" in run.stderr
    assert not (tmp_path / "all").exists() and not (tmp_path / "s1_typo").exists()
