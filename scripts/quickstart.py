"""`make quickstart`: the whole pipeline, CPU-sized, through the same commands a user types.

1. ``mtlfd-generate``  expert demonstrations with DART noise in the tiny town (resumable);
2. ``mtlfd-dagger``    behaviour cloning on them (iteration 0), then 3 DAgger iterations: the policy
                       drives, the privileged expert labels every frame it sees, the frames join the
                       data and the policy is fine-tuned; the shipped iteration (``policy.ckpt``, the
                       last one) is scored closed-loop on the tiny suite next to the expert
                       (``iterations.md`` / ``.png``);
3. ``mtlfd-evaluate``  the final policy once more with an overlay video of one episode.

Each step is a subprocess running the public command line, so what runs here is what the README
shows. Rerunning continues where it stopped: the generator and DAgger resume from what is on disk.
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
    """Runs the steps into ``--out`` and ends with the headline: the policy's success next to the expert's."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--out", default="outputs/quickstart", help="folder for everything it writes")
    parser.add_argument("--episodes", type=int, default=12, help="demonstration episodes")
    parser.add_argument("--beta", default="1.0,0.5,0.0,0.0", help="DAgger beta schedule (iteration 0 first)")
    # iteration 0 needs the most: 300 steps never start the car (BC's inertia), 600 drive a little
    parser.add_argument("--steps", default="1200,600,600,600", help="training steps per DAgger iteration")
    parser.add_argument(
        "--evaluate-all",
        action="store_true",
        help="score every iteration, not only the shipped one (+~40 s each)",
    )
    parser.add_argument("--rollouts", type=int, default=12, help="DAgger rollout episodes per iteration")
    args = parser.parse_args()
    out = (ROOT / args.out).resolve()
    data, dagger = out / "data", out / "dagger"
    # a 128x72 camera: the small CNN trains ~6x faster than on 320x180 frames
    camera = ["sim.sensors.rgb.width=128", "sim.sensors.rgb.height=72"]
    common = ["sim=tiny", "data=tiny", f"data.path={data}", *camera]
    timings = {
        "generate": run(
            "generate",
            [PYTHON, "-m", "mtlfd.cli.generate", *common, f"episodes={args.episodes}",
             f"hydra.run.dir={out}/generate"],
        ),
        "dagger": run(
            "dagger",
            [PYTHON, "-m", "mtlfd.cli.dagger", *common, f"dagger.beta=[{args.beta}]",
             f"dagger.steps=[{args.steps}]", f"dagger.episodes={args.rollouts}",
             f"dagger.evaluate={str(args.evaluate_all).lower()}", "trainer.enable_progress_bar=false",
             f"hydra.run.dir={dagger}"],
        ),
    }  # fmt: skip
    checkpoint = dagger / "policy.ckpt"
    timings["video"] = run(
        "overlay video",
        [PYTHON, "-m", "mtlfd.cli.evaluate", "suite=tiny", f"checkpoint={checkpoint}", "video=true",
         "suite.cells=[[one_turn,empty]]", "suite.seeds=[0]", "workers=1",
         f"hydra.run.dir={out}/video"],
    )  # fmt: skip
    (out / "timings.json").write_text(json.dumps(timings, indent=2))
    print(
        "\n[quickstart] done in {:.0f} s ({})".format(
            sum(timings.values()), ", ".join(f"{k} {v:.0f} s" for k, v in timings.items())
        )
    )
    print(f"  dataset      {data}  (mtlfd-dataset info {dagger / 'data'}: demonstrations + rollouts)")
    print(f"  checkpoint   {checkpoint}")
    print(f"  metrics      {dagger}/iter_<k>/train/metrics.csv")
    print(f"  closed loop  {dagger}/iter_<k>/eval/closed_loop.md, the expert: {dagger}/expert_eval/")
    print(f"  video        {out}/video/videos/")
    print(f"  report       {dagger / 'iterations.md'} (+ iterations.png)")
    print(headline(dagger))


def headline(dagger: Path) -> str:
    """The shipped policy's success x/N next to the expert's y/N on the same episodes, and the report."""
    from mtlfd.dagger.loop import closed_scores

    shipped = json.loads((dagger / "selected.json").read_text())["iteration"]
    policy, expert = (
        closed_scores(json.loads((folder / "closed_loop.json").read_text()))
        for folder in (dagger / f"iter_{shipped}" / "eval", dagger / "expert_eval")
    )
    return (
        f"\n[quickstart] policy success {policy['successes']}/{policy['episodes']} "
        f"(route completion {policy['route_completion']:.2f}), "
        f"expert {expert['successes']}/{expert['episodes']} on the same tiny-suite episodes; "
        f"report: {dagger / 'iterations.md'}"
    )


if __name__ == "__main__":
    main()
