"""Closed-loop driving: behaviour cloning against DAgger at equal training steps and frames, and the
BC-failure options (oversampling, a speed head) against the default, over several training seeds.

Every variant is one ``mtlfd-dagger`` run (BC is the one-iteration run ``dagger.beta=[1.0]``):

* ``dagger``    beta 1, 0.5, 0 with 1200 + 600 + 600 steps on 12 demonstration episodes;
* ``dagger4``   the shipped recipe (``conf/dagger.yaml``): one more iteration, beta 0, 600 steps;
* ``bc``        one iteration of behaviour cloning for the same total steps, on demonstrations with
                as many frames as the DAgger aggregate (a bigger DART dataset, generated once);
* ``sampling``  DAgger with ``data.sampling={start: 4, turn: 2, halt: 2}``;
* ``speed``     DAgger with the CILRS speed head, ``aux.speed=0.05``.

Each run's final policy is scored on the tiny suite with evaluation seeds that no tuning looked at
(``--eval-seeds``); success is pooled over training seeds with a Wilson 95% interval, route completion
with a bootstrap interval over episodes, and per-seed values are listed. Writes
``experiments/bc_vs_dagger/results/dagger_vs_bc.{json,md}``.

    python experiments/bc_vs_dagger/dagger_vs_bc.py --out outputs/dagger_vs_bc --seeds 0,1,2 --lanes 2
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: The tiny recipe, as the quickstart runs it.
CAMERA = ["sim.sensors.rgb.width=128", "sim.sensors.rgb.height=72"]
VARIANTS: dict[str, list[str]] = {
    "dagger": ["dagger.beta=[1.0,0.5,0.0]", "dagger.steps=[1200,600,600]"],
    # the shipped tiny recipe (conf/dagger.yaml): one more iteration of beta = 0
    "dagger4": ["dagger.beta=[1.0,0.5,0.0,0.0]", "dagger.steps=[1200,600,600,600]"],
    "sampling": ["data.sampling={start:4.0,turn:2.0,halt:2.0}"],
    "speed": ["aux.speed=0.05"],
}


def dagger_cmd(run: Path, data: Path, seed: int, eval_seeds: str, extra: Sequence[str]) -> list[str]:
    """One ``mtlfd-dagger`` run in ``run`` on demos ``data``, scored on ``eval_seeds`` only at the end."""
    return [
        sys.executable, "-m", "mtlfd.cli.dagger", f"hydra.run.dir={run}", f"data.path={data}", *CAMERA,
        f"seed={seed}", f"suite.seeds=[{eval_seeds}]", "dagger.evaluate=false", "dagger.workers=1",
        "trainer.enable_progress_bar=false", *extra,
    ]  # fmt: skip


def generate_cmd(data: Path, hydra_dir: Path, targets: Sequence[str]) -> list[str]:
    """``mtlfd-generate`` of tiny-town demonstrations into ``data`` until ``targets`` (episodes/frames)."""
    return [sys.executable, "-m", "mtlfd.cli.generate", "sim=tiny", "data=tiny", f"data.path={data}", *CAMERA,
            *targets, f"hydra.run.dir={hydra_dir}", "progress=false"]  # fmt: skip


def run(cmd: list[str], log: Path) -> float:
    """Runs ``cmd`` (one torch thread), logging to ``log``; returns its wall time. Raises on failure."""
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with open(log, "w") as out:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
        done = subprocess.run(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {done.returncode}); see {log}")
    return time.perf_counter() - start


def shipped_iteration(run_dir: Path) -> int:
    """The iteration a finished run ships (``selected.json``; the last one unless ``dagger.select``)."""
    return int(json.loads((run_dir / "selected.json").read_text())["iteration"])


def final_results(run_dir: Path) -> dict[str, Any]:
    """The shipped iteration's closed-loop result and the run's table rows."""
    rows = list(csv.DictReader((run_dir / "iterations.csv").open()))
    shipped = shipped_iteration(run_dir)
    closed = json.loads((run_dir / f"iter_{shipped}" / "eval" / "closed_loop.json").read_text())
    expert = json.loads((run_dir / "expert_eval" / "closed_loop.json").read_text())
    return {"rows": rows, "episodes": closed["episodes"], "expert": expert["episodes"]}


def final_done(run_dir: Path) -> bool:
    """True when every iteration of the run's schedule (its ``.hydra/config.yaml``) is in its table and
    the shipped one has been scored."""
    from omegaconf import OmegaConf

    table, config = run_dir / "iterations.csv", run_dir / ".hydra" / "config.yaml"
    if not table.is_file() or not config.is_file() or not (run_dir / "selected.json").is_file():
        return False
    rows = list(csv.DictReader(table.open()))
    planned = len(OmegaConf.load(config).dagger.beta)
    shipped = shipped_iteration(run_dir)
    return len(rows) == planned and int(rows[shipped]["episodes"] or 0) > 0


def store_finished(path: Path) -> bool:
    """True when ``path`` holds a dataset whose generation finished."""
    card = path / "card.json"
    return card.is_file() and bool(json.loads(card.read_text()).get("finished"))


def summarize(name: str, per_seed: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """Pooled success (Wilson) and route completion (bootstrap) of a variant, and per-seed rates."""
    from mtlfd.eval.metrics import bootstrap_interval, wilson_interval

    episodes = [e for r in per_seed.values() for e in r["episodes"]]
    wins = sum(bool(e["success"]) for e in episodes)
    completion = [float(e["route_completion"]) for e in episodes]
    expert = [e for r in per_seed.values() for e in r["expert"]]
    return {
        "variant": name,
        "successes": wins,
        "episodes": len(episodes),
        "success": wins / len(episodes),
        "success_ci": wilson_interval(wins, len(episodes)),
        "route_completion": sum(completion) / len(completion),
        "route_completion_ci": bootstrap_interval(completion),
        "per_seed_success": {
            seed: sum(bool(e["success"]) for e in r["episodes"]) / len(r["episodes"])
            for seed, r in per_seed.items()
        },
        "frames": {seed: int(r["rows"][-1]["frames_total"]) for seed, r in per_seed.items()},
        "steps": {seed: sum(int(row["steps"]) for row in r["rows"]) for seed, r in per_seed.items()},
        "expert_success": sum(bool(e["success"]) for e in expert) / max(len(expert), 1),
    }


def markdown(summaries: Sequence[Mapping[str, Any]], args: argparse.Namespace) -> str:
    """The comparison table."""
    lines = [
        f"Closed loop on the tiny suite, evaluation seeds [{args.eval_seeds}] (never used for tuning), "
        f"training seeds [{args.seeds}]; success pooled over seeds with a Wilson 95% interval, route "
        "completion with a bootstrap 95% interval over episodes.\n",
        "| variant | success | 95% CI | success per seed | route completion | 95% CI | frames trained on | steps | expert |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        per_seed = ", ".join(f"s{k} {v:.2f}" for k, v in s["per_seed_success"].items())
        frames = "/".join(str(v) for v in s["frames"].values())
        steps = "/".join(str(v) for v in s["steps"].values())
        lines.append(
            f"| {s['variant']} | {s['successes']}/{s['episodes']} = {s['success']:.2f} | "
            f"[{s['success_ci'][0]:.2f}, {s['success_ci'][1]:.2f}] | {per_seed} | "
            f"{s['route_completion']:.3f} | [{s['route_completion_ci'][0]:.3f}, "
            f"{s['route_completion_ci'][1]:.3f}] | {frames} | {steps} | {s['expert_success']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Generates the demos, runs every (variant, seed) in ``--lanes`` parallel lanes, writes results."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/dagger_vs_bc"))
    parser.add_argument("--seeds", default="0,1,2", help="training seeds")
    parser.add_argument("--eval-seeds", default="10,11,12,13,14", help="tiny-suite seeds to score on")
    parser.add_argument("--variants", default="dagger,bc,dagger4,sampling,speed")
    parser.add_argument("--episodes", type=int, default=12, help="DAgger's demonstration episodes")
    parser.add_argument("--lanes", type=int, default=2, help="runs at a time (one core each)")
    parser.add_argument("--extra", default="", help="space-separated overrides for every run")
    parser.add_argument("--report-only", action="store_true", help="summarize the finished runs, run nothing")
    args = parser.parse_args()
    out = args.out.resolve()
    seeds = [int(s) for s in args.seeds.split(",")]
    variants = args.variants.split(",")
    extra = args.extra.split()
    demos = out / "demos"
    bc_demos = out / "demos_bc"
    bc_ready = threading.Lock()

    def bc_data() -> None:
        """A DART dataset as big as DAgger's seed-0 aggregate + its val set (made once, when that is done)."""
        with bc_ready:
            if store_finished(bc_demos):
                return
            reference = out / "dagger" / f"seed{seeds[0]}"
            while not (reference / "iterations.csv").is_file() or not final_done(reference):
                time.sleep(10)
            rows = final_results(reference)["rows"]
            val_card = json.loads((reference / "val" / "card.json").read_text())
            frames = int(rows[-1]["frames_total"]) + int(val_card["frames"])
            run(
                generate_cmd(bc_demos, out / "gen_bc", ["episodes=null", f"frames={frames}"]),
                out / "logs" / "gen_bc.log",
            )

    def job(variant: str, seed: int) -> None:
        if variant == "bc":
            bc_data()
            steps = sum(int(r["steps"]) for r in final_results(out / "dagger" / f"seed{seeds[0]}")["rows"])
            overrides, data = ["dagger.beta=[1.0]", f"dagger.steps=[{steps}]"], bc_demos
        else:
            overrides, data = VARIANTS[variant], demos
        cmd = dagger_cmd(out / variant / f"seed{seed}", data, seed, args.eval_seeds, [*overrides, *extra])
        run(cmd, out / "logs" / f"{variant}_{seed}.log")

    # priority order (two lanes take jobs in turn): the DAgger / BC comparison first, then the options
    order = [v for v in ("dagger", "bc", "dagger4", "sampling", "speed") if v in variants]
    jobs = [(v, s) for v in order for s in seeds]
    if not args.report_only:
        run(
            generate_cmd(demos, out / "gen", [f"episodes={args.episodes}", "frames=null"]),
            out / "logs" / "gen.log",
        )
        with ThreadPoolExecutor(args.lanes) as pool:
            list(pool.map(lambda vs: job(*vs), jobs))
    finished = {v: [s for s in seeds if final_done(out / v / f"seed{s}")] for v in order}
    summaries = [
        summarize(v, {s: final_results(out / v / f"seed{s}") for s in finished[v]})
        for v in order if finished[v]
    ]  # fmt: skip
    results = HERE / "results"
    results.mkdir(exist_ok=True)
    (results / "dagger_vs_bc.json").write_text(json.dumps(summaries, indent=2))
    (results / "dagger_vs_bc.md").write_text(markdown(summaries, args))
    print(markdown(summaries, args))


if __name__ == "__main__":
    main()
