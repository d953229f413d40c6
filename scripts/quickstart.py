"""`make quickstart`: the whole pipeline, CPU-sized, through the same commands a user types.

1. ``mtlfd-generate``  expert demonstrations with DART noise in the tiny town (resumable);
2. ``train.py -m``     the MT-LfD network (attention fusion, full auxiliary supervision) on them, as a
                       one-job multirun (``--fusions attention,concat`` adds the no-attention baseline);
3. ``mtlfd-evaluate``  each checkpoint, and the expert as the reference, closed-loop on the tiny suite;
4. ``mtlfd-report``    the Figure 3 plots and a table with the closed-loop scores.

Each step is a subprocess running the public command line, so what runs here is what the README
shows. Rerunning continues: finished data is kept (the generator resumes), training restarts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

PYTHON = sys.executable
ROOT = Path(__file__).resolve().parents[1]


def run(step: str, args: list[str]) -> float:
    """Runs one command line, echoing it; returns its wall time (s). Exits on failure."""
    print(f"\n[quickstart] {step}: {' '.join(args)}", flush=True)
    start = time.perf_counter()
    result = subprocess.run(args, cwd=ROOT, env={**os.environ, "WANDB_MODE": "offline"})
    if result.returncode != 0:
        raise SystemExit(f"[quickstart] step '{step}' failed with exit code {result.returncode}")
    return time.perf_counter() - start


def main() -> None:
    """Runs the four steps into ``--out`` and prints where everything is."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--out", default="outputs/quickstart", help="folder for everything it writes")
    # 300 steps learn the mean control (the policy never starts: behaviour cloning's inertia); 600 drive
    parser.add_argument("--steps", type=int, default=600, help="training steps per variant")
    parser.add_argument("--fusions", default="attention", help="comma-separated fusion variants to train")
    parser.add_argument("--episodes", type=int, default=12, help="demonstration episodes")
    args = parser.parse_args()
    out = (ROOT / args.out).resolve()
    data, multirun = out / "data", out / "train"
    # a 128x72 camera: the small CNN trains ~6x faster than on 320x180 frames
    camera = ["sim.sensors.rgb.width=128", "sim.sensors.rgb.height=72"]
    common = ["sim=tiny", "data=tiny", f"data.path={data}", *camera]
    timings = {
        "generate": run(
            "generate",
            [
                PYTHON,
                "-m",
                "mtlfd.cli.generate",
                *common,
                f"episodes={args.episodes}",
                f"hydra.run.dir={out}/generate",
            ],
        ),
        "train": run(
            "train",
            [
                PYTHON,
                "train.py",
                "-m",
                *common,
                "encoder=small_cnn",
                f"fusion={args.fusions}",
                "aux=full",
                f"trainer.max_steps={args.steps}",
                "trainer.val_check_interval=100",
                "data.generate=null",
                "trainer.enable_progress_bar=false",
                f"hydra.sweep.dir={multirun}",
            ],
        ),
    }
    jobs = sorted(p for p in multirun.iterdir() if (p / "checkpoints" / "last.ckpt").is_file())
    start = time.perf_counter()
    for job in jobs:
        run(
            "evaluate",
            [
                PYTHON,
                "-m",
                "mtlfd.cli.evaluate",
                "suite=tiny",
                f"checkpoint={job}/checkpoints/last.ckpt",
                "video=true",
                f"hydra.run.dir={job}/eval",
            ],
        )
    run(
        "evaluate expert",
        [
            PYTHON,
            "-m",
            "mtlfd.cli.evaluate",
            "suite=tiny",
            "policy=expert",
            f"hydra.run.dir={out}/expert_eval",
        ],
    )
    timings["evaluate"] = time.perf_counter() - start
    timings["report"] = run(
        "report",
        [
            PYTHON,
            "-m",
            "mtlfd.cli.report",
            f"multirun={multirun}",
            f"out_dir={out}/report",
            f"hydra.run.dir={out}/report_run",
        ],
    )
    (out / "timings.json").write_text(json.dumps(timings, indent=2))
    print(
        "\n[quickstart] done in {:.0f} s ({})".format(
            sum(timings.values()), ", ".join(f"{k} {v:.0f} s" for k, v in timings.items())
        )
    )
    print(f"  dataset      {data}  (mtlfd-dataset info {data})")
    for job in jobs:
        print(f"  checkpoint   {job}/checkpoints/last.ckpt")
        print(f"  metrics      {job}/metrics.csv")
        print(f"  closed loop  {job}/eval/")
    print(f"  expert       {out}/expert_eval/")
    print(f"  report       {out}/report/report.md (+ Figure 3 PNGs)")


if __name__ == "__main__":
    main()
