"""``experiments/encoder_choice/encoder_choice.py``: rows within a CPU budget, resized sizes, resuming."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from fixtures_data import make_synthetic_store
from fixtures_scripts import load_script

encoder_choice = load_script("experiments/encoder_choice/encoder_choice.py")

#: CPU seconds per row: a few optimizer steps of the small encoders on 36x64 frames.
BUDGET_S = 1.5
#: Two cheap encoders and a small network, so that a row costs little beyond its budget.
ARGS = ["--encoders", "small_cnn", "small_cnn_s4", "--threads", "1", "--cpu-minutes", str(BUDGET_S / 60),
        "model.feature_dim=32", "data.val_fraction=0.2"]  # fmt: skip


def test_rows_stop_at_the_budget_and_a_rerun_trains_only_the_missing_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # synthetic frames (format only): every lead label is random, but present in about half the frames
    data = make_synthetic_store(tmp_path / "demos", [80, 80], height=36, width=64)
    out = tmp_path / "results"
    common = ["--data", str(data), "--out", str(out), *ARGS]
    encoder_choice.main([*common, "--sizes", "18x32"])  # a size resized from the dataset's 36x64
    first = json.loads((out / "encoder_choice.json").read_text())
    assert [(r["encoder"], r["size"]) for r in first["rows"]] == [
        ("small_cnn", "18x32"),
        ("small_cnn_s4", "18x32"),
    ]
    for row in first["rows"]:
        assert row["steps"] > 0 and row["params"] > row["encoder_params"] > 0
        assert BUDGET_S <= row["cpu_s"] < 2 * BUDGET_S, row  # stopped by the budget, within a step or so
        assert row["samples_per_s"] > 0 and row["val_windows"] > 0
        for key in ("lead_distance_mae_m", "lead_speed_mae_ms", "control_mse"):
            assert math.isfinite(row[key]), (key, row)
    trained = []
    train_row = encoder_choice.train_row
    monkeypatch.setattr(encoder_choice, "train_row", lambda args, encoder, size, *rest: trained.append(
        (encoder, size)) or train_row(args, encoder, size, *rest))  # fmt: skip
    encoder_choice.main([*common, "--encoders", "small_cnn", "--sizes", "18x32", "36x64"])
    assert trained == [("small_cnn", (36, 64))]  # the finished rows were kept, not trained again
    second = json.loads((out / "encoder_choice.json").read_text())
    assert second["rows"][:2] == first["rows"] and second["rows"][2]["size"] == "36x64"
    table = (out / "encoder_choice.md").read_text()
    assert "| small_cnn_s4 | 18x32 | single |" in table and "| small_cnn | 36x64 | single |" in table


def test_on_a_focus_camera_dataset_only_split_views_sees_the_focus_view(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = make_synthetic_store(tmp_path / "demos", [80, 80], height=36, width=64)
    card = json.loads((data / "card.json").read_text())
    card["sim"]["sensors"] = {"rgb": {"type": "focus_camera", "width": 64, "height": 36}}
    (data / "card.json").write_text(json.dumps(card))
    seen = []
    at = encoder_choice.FrameSizes.at
    monkeypatch.setattr(encoder_choice.FrameSizes, "at", lambda self, *a, **k: seen.append(
        at(self, *a, **k)[0].frames.shape[1:3]) or self.windows)  # fmt: skip
    out = tmp_path / "results"
    encoder_choice.main(["--data", str(data), "--out", str(out), *ARGS, "sim.sensors.rgb.type=focus_camera",
                         "--encoders", "small_cnn", "split_views", "--sizes", "36x64"])  # fmt: skip
    rows = json.loads((out / "encoder_choice.json").read_text())["rows"]
    assert [(r["encoder"], r["view"]) for r in rows] == [("small_cnn", "wide"), ("split_views", "wide+focus")]
    assert seen == [(36, 32), (36, 64)]  # the wide view is the left half; split_views gets both


def test_other_settings_and_oversized_frames_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    data = make_synthetic_store(tmp_path / "demos", [80], height=36, width=64)
    out = tmp_path / "results"
    out.mkdir()
    with pytest.raises(SystemExit):
        encoder_choice.main(["--data", str(data), "--out", str(out), "--sizes", "72x128"])
    assert "exceed the dataset's 36x64 frames" in capsys.readouterr().err
    (out / "encoder_choice.json").write_text(json.dumps({"settings": {"cpu_minutes": 99}, "rows": []}))
    with pytest.raises(SystemExit):
        encoder_choice.main(["--data", str(data), "--out", str(out), "--sizes", "36x64"])
    assert "holds rows of other settings" in capsys.readouterr().err
