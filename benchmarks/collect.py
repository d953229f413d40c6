"""Collects every benchmark's markdown table from ``benchmarks/results/`` into ``docs/speed.md``.

Run the benchmark scripts first (each writes ``results/<name>.{json,md}``), then:

    python benchmarks/collect.py

so that every speed figure in the docs is one a script printed: a script in this folder, or a study's
in ``experiments/`` whose summary of several runs lives in its own ``results/`` (the encoder table).
"""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: (results file stem, section title, the script that writes it), in data-flow order. A script named
#: by its path from the repository root keeps its results in ``<its folder>/results/``; a bare name
#: is a script in ``benchmarks/``.
SECTIONS = (
    ("sim_speed", "Simulation (town, traffic, pedestrians) vs stock highway-env", "sim_speed.py"),
    ("render_speed", "Sensors: front camera and bird's-eye view", "render_speed.py"),
    ("data_pipeline", "Dataset on disk and the DataModule", "data_pipeline.py"),
    ("train_step", "Training step: Lightning vs a hand-written PyTorch loop", "train_step.py"),
    ("roofline", "The machine's limit: roofline, FLOPs per encoder, the bare step's share", "roofline.py"),
    (
        "profile_step_before",
        "Where the recipe's training step went: the profile before issue 26's changes",
        "profile_step.py",
    ),
    ("profile_step", "Where the recipe's training step goes: the profile now", "profile_step.py"),
    (
        "recipe_step",
        "The recipe's training step, side by side with the commit before the changes (2 threads)",
        "recipe_step.py",
    ),
    ("recipe_step_1thread", "The same, 1 thread, with other jobs on the machine", "recipe_step.py"),
    (
        "recipe_step_bf16_1thread",
        "The recipe's step in bf16 autocast beside fp32, one commit (1 thread, a loaded machine)",
        "recipe_step.py",
    ),
    (
        "recipe_step_bf16",
        "The recipe's step in bf16 autocast, side by side with the commit before the changes (2 threads)",
        "recipe_step.py",
    ),
    (
        "recipe_step_s4_bf16",
        "The stride-4 stem in bf16, side by side with the commit before the changes (2 threads)",
        "recipe_step.py",
    ),
    (
        "quickstart_wall",
        "`make quickstart` before and after issue 26's changes, one after the other",
        "quickstart_wall.py",
    ),
    ("summary", "Encoders by accuracy per CPU-second", "experiments/encoder_choice/encoder_choice.py"),
    ("policy_latency_cpu", "Policy step latency vs bare model forward", "policy_latency.py"),
    ("export_runtime_cpu", "Exported policies: onnxruntime vs torch eager", "export_runtime.py"),
    ("gpu_train", "GPU training throughput, policy latency and memory", "gpu_train.py"),
)
#: What a section says while its script has not run (default: ``_not run yet_``).
NOT_RUN = {
    "gpu_train": "**Not measured: no GPU was available to the sessions that prepared this script.** "
    "`benchmarks/gpu_train.py` is ready (at most ~8 minutes on one GPU; its `--smoke` mode runs every "
    "code path on a CPU in `tests/test_training_gpu_path.py`). The target it checks: at least 3,000 "
    "samples/s for ResNet-50 on 18x180x320 inputs on one H100 with the data pipeline included, with "
    "the data-only rows well above the pipeline rows (data loading never the bottleneck).",
}


def results_file(stem: str, script: str) -> Path:
    """Where ``script`` writes the results file ``stem``.md (see :data:`SECTIONS`)."""
    folder = (ROOT / script).parent if "/" in script else HERE
    return folder / "results" / f"{stem}.md"


def collect() -> str:
    """The docs page text: one section per benchmark, its table as the script wrote it."""
    parts = [
        "# Speed benchmarks\n",
        "Every figure below was printed by a script in `benchmarks/` (run with one torch thread on the "
        "2-core CPU machine the project is developed on; no GPU was available for these runs). "
        "The machine was shared with other jobs while several of them ran, so absolute numbers are "
        "pessimistic; each script runs its baseline side by side, so the ratios are the figures to trust. "
        "The scripts share `benchmarks/harness.py` (arguments, interleaved timing rounds, JSON + markdown); "
        "the studies that are not speed measurements are in `experiments/`; what the training-speed figures "
        "mean for the recipes (the ceiling of the fp32 step, the DAgger loop's own time, the faster step's "
        "closed-loop pair) is in [experiments/throughput](../experiments/throughput/README.md). "
        "Regenerate this page with `python benchmarks/collect.py`.\n",
    ]
    for stem, title, script in SECTIONS:
        table = results_file(stem, script)
        body = table.read_text().strip() if table.is_file() else NOT_RUN.get(stem, "_not run yet_")
        command = script if "/" in script else f"benchmarks/{script}"
        parts.append(f"## {title}\n\n`python {command}` -> `{table.relative_to(ROOT)}`\n\n{body}\n")
    return "\n".join(parts)


def main() -> None:
    """Writes docs/speed.md."""
    out = ROOT / "docs" / "speed.md"
    out.write_text(collect())
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
