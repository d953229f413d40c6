"""``benchmarks/harness.py``, the speed benchmarks' shared harness, and the scripts on it end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures_scripts import load_script

from mtlfd.paths import REPO_ROOT

harness = load_script("benchmarks/harness.py")


def test_interleaved_runs_every_variant_each_round_and_drops_the_warmup() -> None:
    order: list[tuple[str, int]] = []
    calls = {name: (lambda i, name=name: order.append((name, i)) or f"{name}{i}") for name in ("a", "b")}
    timed = harness.interleaved(calls, repeats=2, warmup=1)
    assert order == [("a", 0), ("b", 0), ("a", 1), ("b", 1), ("a", 2), ("b", 2)]
    assert timed["a"].outputs == ["a1", "a2"] and timed["b"].outputs == ["b1", "b2"]
    assert len(timed["a"].wall_ms) == len(timed["a"].cpu_ms) == 2
    assert all(ms >= 0 for ms in timed["a"].wall_ms)


def test_alternate_reverses_the_order_every_other_round() -> None:
    order: list[str] = []
    calls = {name: (lambda _, name=name: order.append(name)) for name in ("hand", "lightning")}
    harness.interleaved(calls, repeats=3, alternate=True)
    assert order == ["hand", "lightning", "lightning", "hand", "hand", "lightning"]


def test_sync_runs_inside_each_timed_call() -> None:
    synced: list[int] = []
    harness.interleaved({"a": lambda i: i}, repeats=3, warmup=1, sync=lambda: synced.append(1))
    assert len(synced) == 4


def test_interleaved_refuses_no_rounds() -> None:
    with pytest.raises(ValueError, match="repeats must be >= 1"):
        harness.interleaved({"a": lambda i: i}, repeats=0)


def test_stopwatch_counts_wall_and_cpu_time() -> None:
    with harness.Stopwatch() as watch:
        sum(range(200_000))
    assert watch.wall_ms > 0 and watch.cpu_ms > 0


def test_table_and_its_shape_errors() -> None:
    assert harness.table(("n", "ms"), [(1, "2.0")], align=["---:", "---:"]) == [
        "| n | ms |",
        "|---:|---:|",
        "| 1 | 2.0 |",
    ]
    with pytest.raises(ValueError, match="a row has 1 cells for 2 columns"):
        harness.table(("n", "ms"), [(1,)])
    with pytest.raises(ValueError, match="2 columns but 1 alignments"):
        harness.table(("n", "ms"), [], align=["---"])


def test_write_puts_json_and_markdown_in_the_out_folder(tmp_path: Path) -> None:
    json_path, md_path = harness.write(tmp_path / "r", "bench", {"rows": [{"ms": 1.5}]}, ["| a |", "|---|"])
    assert json.loads(json_path.read_text()) == {"rows": [{"ms": 1.5}]}
    assert md_path.read_text() == "| a |\n|---|\n"


def test_parser_has_out_and_threads_unless_a_gpu_benchmark_leaves_threads() -> None:
    args = harness.parser("A benchmark.\n\nmore").parse_args([])
    assert args.out == harness.RESULTS and args.threads == 1
    assert not hasattr(harness.parser("GPU.", threads=False).parse_args([]), "threads")


def _bench(script: str, out: Path, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, f"benchmarks/{script}", "--out", str(out), *args],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_policy_latency_writes_its_table_through_the_harness(tmp_path: Path) -> None:
    _bench("policy_latency.py", tmp_path, "--encoders", "small_cnn", "--precisions", "fp32",
           "--height", "36", "--width", "64", "--repeats", "2", "--warmup", "1")  # fmt: skip
    rows = json.loads((tmp_path / "policy_latency_cpu.json").read_text())["rows"]
    assert [(r["encoder"], r["precision"]) for r in rows] == [("small_cnn", "fp32")]
    table = (tmp_path / "policy_latency_cpu.md").read_text()
    assert "| encoder | precision | policy step | bare forward | overhead | ratio | policy Hz |" in table
    assert "| small_cnn | fp32 |" in table


def test_render_speed_writes_its_table_through_the_harness(tmp_path: Path) -> None:
    _bench("render_speed.py", tmp_path, "--frames", "2", "--agents", "10")
    result = json.loads((tmp_path / "render_speed.json").read_text())
    assert [row["agents"] for row in result["rows"]] == [10, 10]  # the town and the crowded row
    assert "| 10 | town |" in (tmp_path / "render_speed.md").read_text()


@pytest.mark.slow  # two Lightning fits of a few steps
def test_train_step_writes_the_named_results(tmp_path: Path) -> None:
    _bench("train_step.py", tmp_path, "--encoders", "small_cnn", "--precisions", "fp32", "--size", "36x64",
           "--batch", "2", "--steps", "3", "--warmup", "1", "--rounds", "2", "--name", "ts")  # fmt: skip
    rows = json.loads((tmp_path / "ts.json").read_text())["rows"]
    assert len(rows[0]["rounds_ms"]["hand"]) == len(rows[0]["rounds_ms"]["lightning"]) == 2
