"""benchmarks/roofline.py: FLOP counts that agree with torch's counter, and its tables end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch
from fixtures_scripts import load_script
from torch.utils.flop_counter import FlopCounterMode

from mtlfd.paths import REPO_ROOT
from mtlfd.plugins import load_builtins
from mtlfd.registries import ENCODERS

load_builtins("models")
roofline = load_script("benchmarks/roofline.py")


def test_conv_shapes_and_flops_match_torchs_counter() -> None:
    encoder = ENCODERS.build({"type": "mobilenet_v3_small"}, in_channels=18).eval()
    frames = torch.rand(2, 18, 36, 64)
    shapes = roofline.conv_shapes(encoder, frames)
    assert shapes[0]["input"] == [2, 18, 36, 64] and shapes[0]["stride"] == [2, 2]
    assert any(s["groups"] > 1 for s in shapes)  # depthwise layers are recorded with their groups
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        encoder(frames)
    convs = sum(v for op, v in counter.get_flop_counts()["Global"].items() if "convolution" in str(op))
    assert sum(roofline.conv_flops(s) for s in shapes) == convs
    assert not any(m._forward_hooks for m in encoder.modules())  # the hooks are removed


def test_roofline_writes_its_three_tables(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "benchmarks/roofline.py", "--out", str(tmp_path), "--encoders", "small_cnn",
         "small_cnn_s4", "--threads", "1", "--batch", "2", "--height", "36", "--width", "64", "--gemm", "64",
         "--repeats", "2", "--steps", "2", "--warmup", "1", "--rounds", "1"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "roofline.json").read_text())
    kernels = [r["kernel"] for r in result["limits"]]
    assert kernels[0] == "gemm square" and [k for k in kernels if k.startswith("conv")] == [
        f"conv {i}" for i in range(1, 6)
    ]
    flops = {r["encoder"]: r for r in result["flops"]}
    assert (
        flops["small_cnn_s4"]["encoder_mflops_per_sample"] < flops["small_cnn"]["encoder_mflops_per_sample"]
    )
    for row in flops.values():  # the frames need no gradient: counted backward < 2x forward
        assert 0 < row["step_gflops_counted"] < row["step_gflops_3x_forward"]
    steps = result["steps"]
    assert [(r["encoder"], r["threads"]) for r in steps] == [("small_cnn", 1), ("small_cnn_s4", 1)]
    assert all(r["fraction_of_gemm"] > 0 and r["samples_per_s"] > 0 for r in steps)
    table = (tmp_path / "roofline.md").read_text()
    assert "| kernel | shape | threads |" in table and "| small_cnn_s4 | 1 |" in table


def test_roofline_names_the_valid_encoders(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "benchmarks/roofline.py", "--out", str(tmp_path), "--encoders", "mobilenet_v9"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and "unknown encoder 'mobilenet_v9'; valid: efficientnet_b0" in done.stderr
    assert not (tmp_path / "roofline.json").exists()


def test_the_step_work_is_capped_at_three_forwards_for_grouped_convolutions() -> None:
    assert roofline.step_work({"step_gflops_counted": 112.4, "step_gflops_3x_forward": 8.9}) == 8.9
    assert roofline.step_work({"step_gflops_counted": 3.3, "step_gflops_3x_forward": 3.7}) == 3.3
