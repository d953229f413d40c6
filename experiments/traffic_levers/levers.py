"""The lever table of issue 23: each lever of the CPU recipe, paired with the recipe, closed loop.

A *variant* is the shipped recipe (``mtlfd-dagger dagger=drive_cpu``) plus one or more levers of
:data:`LEVERS`, joined by ``+`` (``recipe`` is the recipe alone). Every (variant, training seed) is
one ``mtlfd-dagger`` run in ``<out>/runs/<variant>/seed<S>``; its shipped ``policy.ckpt`` is then
scored on each evaluation set of :data:`EVAL_SETS` (seeds >= 60, which no setting was tuned on, both
towns), and the expert once on the same episodes. The table pairs every variant with ``recipe`` at
the same training seed, episode by episode:

* success with its Wilson 95 % interval, and as a multiple of the expert's on the same episodes;
* the paired success difference (variant − recipe) with a percentile-bootstrap 95 % interval over
  the paired episodes, and the same for route completion;
* the run's wall time (the runs go one after another, each alone on the machine).

``--interventions gt shuffle`` adds the guidance test (the paper's title claim): each variant again on
``--guidance-set`` with ``intervention=<mode>`` (the control path fed the true labels, or another
window's predictions), paired by episode with its own predictions (``none``).

Everything resumes: a finished run (``policy.ckpt``) or evaluation (``closed_loop.json``) is kept, a
killed ``mtlfd-dagger`` run continues where it stopped. ``--report-only`` writes the table from what
is finished (and runs nothing).

    python experiments/traffic_levers/levers.py --variants recipe focus+lbc_sampling --seeds 0
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]

#: Each lever: the ``mtlfd-dagger`` overrides it adds to the recipe (docs/dagger.md, docs/training.md).
LEVERS: dict[str, tuple[str, ...]] = {
    "recipe": (),
    # lever 3: the 51-degree focus view beside the wide view, both through small_cnn_s4
    "focus": ("sim.sensors.rgb.type=focus_camera", "sim.sensors.rgb.width=256", "encoder=split_views"),
    # lever 5: LBC's replay weighting by brake disagreement, and no labels for the last 0.5 s before a crash
    "lbc_sampling": ("dagger.disagreement_weight=4", "dagger.drop_before_collision_s=0.5"),
    # lever 5, as LBC weighs its replay: the disagreement in every control, not the brake alone
    "lbc_controls": (
        "dagger.disagreement_weight=4",
        "dagger.drop_before_collision_s=0.5",
        "dagger.disagreement_on=[steer,throttle,brake]",
    ),
    # the go from a standstill (1 % of the frames; go_probe.py) drawn 4x as often: data.sampling's `start`
    "go_sampling": ("+data.sampling.start=4",),
    # the pedals' cross-entropy instead of the MSE through their sigmoid (aux.control; docs/training.md)
    "pedal_bce": ("aux.control=bce_pedals",),
    # lever 5: LBC's beta schedule over the recipe's six iterations
    "lbc_beta": ("dagger.beta=lbc", "dagger.iterations=6"),
    # lever 1: the control head reads the predictions plus a narrow residual, with teacher forcing
    "both": ("model.control_input=both", "model.teacher_forcing=0.5"),
    # a longitudinal path of its own: steer on the features, pedals on the detached predictions
    "split": ("model.control_input=split", "model.aux_detach=true", "model.teacher_forcing=0.5"),
    # the heads on the predictions read the scene's affordances only, not the predicted primitives
    "scene": ("model.control_primitives=false",),
    # the stride-4 stem (issue 26's encoder table)
    "s4": ("encoder=small_cnn_s4",),
    # bf16 autocast in training (issue 26: 1.29-1.41x the fp32 step); weights and optimizer stay fp32
    "bf16": ("trainer.precision=bf16-mixed",),
    # lever 4: the copycat check
    "history3": ("data.history=3",),
}

#: Evaluation sets: name -> ``mtlfd-evaluate`` overrides. Seeds >= 60, one episode per cell and seed.
EVAL_SETS: dict[str, tuple[str, ...]] = {
    "tiny": ("suite=tiny", "suite.seeds=[60,61,62]"),
    "empty": ("suite=town", "suite.seeds=[60,61,62,63,64]", "suite.episodes=1",
              "suite.cells=[[straight,empty],[one_turn,empty],[navigation,empty]]"),
    # the traffic cell: 120 vehicles / 140 pedestrians on the default town (v1's `regular`, ~38 / km)
    "traffic": ("suite=town", "suite.seeds=[60,61,62,63,64,65,66,67,68,69]", "suite.episodes=1",
                "suite.cells=[[navigation_dynamic,paper]]"),
    # NoCrash-regular density (~22 vehicles / 54 pedestrians on this town)
    "regular": ("suite=town", "suite.seeds=[60,61,62,63,64,65,66,67,68,69]", "suite.episodes=1",
                "suite.cells=[[navigation_dynamic,regular]]"),
}  # fmt: skip


def overrides_of(variant: str) -> list[str]:
    """The overrides of a ``+``-joined variant name.

    Raises:
        ValueError: an unknown lever, naming the valid ones.
    """
    unknown = [lever for lever in variant.split("+") if lever not in LEVERS]
    if unknown:
        raise ValueError(f"unknown levers {unknown} in variant {variant!r}; valid: {', '.join(LEVERS)}")
    return [o for lever in variant.split("+") for o in LEVERS[lever]]


def run_logged(cmd: Sequence[str], log: Path) -> float:
    """Runs ``cmd`` from the repository root, output to ``log``; returns its wall time in seconds.

    Raises:
        RuntimeError: the command failed, naming its log.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with open(log, "a") as out:
        done = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "WANDB_MODE": "offline"}, stdout=out,
                              stderr=subprocess.STDOUT)  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {done.returncode}); see {log}")
    return time.perf_counter() - start


def train(out: Path, variant: str, seed: int) -> Path:
    """The variant's ``mtlfd-dagger dagger=drive_cpu`` run at ``seed`` (resumed if it was killed);
    returns the run folder. Its wall time accumulates in ``wall.json``."""
    run_dir = out / "runs" / variant / f"seed{seed}"
    if not (run_dir / "policy.ckpt").is_file():
        cmd = [sys.executable, "-m", "mtlfd.cli.dagger", "dagger=drive_cpu", f"seed={seed}",
               f"hydra.run.dir={run_dir}", f"data.path={run_dir / 'demos'}",
               "trainer.enable_progress_bar=false", *overrides_of(variant)]  # fmt: skip
        wall = run_logged(cmd, out / "logs" / f"{variant}_seed{seed}.log")
        timing = run_dir / "wall.json"
        before = json.loads(timing.read_text())["wall_s"] if timing.is_file() else 0.0
        timing.write_text(json.dumps({"wall_s": before + wall, "command": cmd[2:]}))
    return run_dir


def evaluate(
    out: Path, name: str, eval_set: str, policy: Sequence[str], run: bool = True
) -> list[dict[str, Any]] | None:
    """The episodes of ``policy`` (``checkpoint=...`` or ``policy=expert``) on an evaluation set;
    ``None`` when it is not finished and ``run`` is False."""
    result = out / "eval" / name / eval_set
    if not (result / "closed_loop.json").is_file():
        if not run:
            return None
        cmd = [sys.executable, "-m", "mtlfd.cli.evaluate", *EVAL_SETS[eval_set], *policy, "workers=2",
               "progress=false", f"out_dir={result}", f"hydra.run.dir={result}/hydra"]  # fmt: skip
        run_logged(cmd, out / "logs" / f"eval_{name.replace('/', '_')}_{eval_set}.log")
    return json.loads((result / "closed_loop.json").read_text())["episodes"]


def paired_bootstrap(
    a: Sequence[float], b: Sequence[float], resamples: int = 4000
) -> tuple[float, float, float]:
    """Mean of ``a - b`` over paired episodes and its 95 % percentile-bootstrap interval."""
    d = np.asarray(a, float) - np.asarray(b, float)
    means = d[np.random.default_rng(0).integers(0, d.size, (resamples, d.size))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    return float(d.mean()), float(low), float(high)


def compare(
    episodes: Mapping[str, Sequence[Mapping[str, Any]]],
    baseline: Sequence[Mapping[str, Any]],
    expert: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """One table cell set: a variant's episodes against the recipe's and the expert's, paired by id."""
    from mtlfd.eval.metrics import wilson_interval

    mine = {e["id"]: e for e in episodes}
    theirs, reference = {e["id"]: e for e in baseline}, {e["id"]: e for e in expert}
    ids = sorted(set(mine) & set(theirs) & set(reference))

    def column(source: Mapping[str, Mapping[str, Any]], key: str) -> list[float]:
        return [float(source[i][key]) for i in ids]

    wins, expert_wins = sum(column(mine, "success")), sum(column(reference, "success"))
    return {
        "episodes": len(ids),
        "successes": int(wins),
        "success_ci": wilson_interval(wins, len(ids)),
        "expert_successes": int(expert_wins),
        "x_expert": wins / expert_wins if expert_wins else None,
        "route_completion": float(np.mean(column(mine, "route_completion"))),
        "success_diff": paired_bootstrap(column(mine, "success"), column(theirs, "success")),
        "completion_diff": paired_bootstrap(
            column(mine, "route_completion"), column(theirs, "route_completion")
        ),
        "collisions": int(sum(column(mine, "collision_vehicle")) + sum(column(mine, "collision_pedestrian"))),
        "stuck_causes": stuck_causes([mine[i] for i in ids]),
    }


def stuck_causes(episodes: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """How many of the episodes ended ``stuck``, by ``stuck_cause`` (``unrecorded`` in older results)."""
    causes: dict[str, int] = {}
    for e in episodes:
        if e.get("end_reason") == "stuck":
            cause = str(e.get("stuck_cause") or "unrecorded")
            causes[cause] = causes.get(cause, 0) + 1
    return dict(sorted(causes.items()))


def interval(values: Sequence[float]) -> str:
    """``mean [low, high]`` of a paired difference, signed."""
    return f"{values[0]:+.2f} [{values[1]:+.2f}, {values[2]:+.2f}]"


def guidance_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The guidance table: one line per (variant, seed, intervention), against the policy's own."""
    lines = [
        "| variant | seed | intervention | success | Δ success vs own | Δ route completion vs own |",
        "|---|---:|---|---:|---|---|",
    ]
    for r in rows:
        c = r["cell"]
        lines.append(
            f"| {r['variant']} | {r['seed']} | {r['mode']} | {c['successes']}/{c['episodes']} | "
            f"{interval(c['success_diff'])} | {interval(c['completion_diff'])} |"
        )
    return "\n".join(lines) + "\n"


def stuck_text(causes: Mapping[str, int]) -> str:
    """``9: green_light 3, vehicle 6``, or ``0``."""
    total = sum(causes.values())
    return f"{total}: " + ", ".join(f"{k} {n}" for k, n in causes.items()) if total else "0"


def markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The lever table: one line per (variant, seed, evaluation set)."""
    lines = [
        "| variant | seed | set | success | 95% CI | x expert | Δ success vs recipe | Δ route completion | "
        "route completion | collisions | stuck: cause | wall (min) |",
        "|---|---:|---|---:|---|---:|---|---|---:|---:|---|---:|",
    ]
    for r in rows:
        c = r["cell"]
        x_expert = "–" if c["x_expert"] is None else f"{c['x_expert']:.2f}"
        lines.append(
            f"| {r['variant']} | {r['seed']} | {r['set']} | {c['successes']}/{c['episodes']} "
            f"(expert {c['expert_successes']}) | [{c['success_ci'][0]:.2f}, {c['success_ci'][1]:.2f}] | "
            f"{x_expert} | {interval(c['success_diff'])} | {interval(c['completion_diff'])} | "
            f"{c['route_completion']:.2f} | {c['collisions']} | {stuck_text(c.get('stuck_causes', {}))} | "
            f"{r['wall_s'] / 60:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    """Trains and scores every (variant, seed), then writes ``levers.{json,md}`` into ``--results``."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=["recipe"], help="+-joined LEVERS names")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="training seeds")
    parser.add_argument("--sets", nargs="+", default=list(EVAL_SETS), help=f"of {', '.join(EVAL_SETS)}")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "outputs" / "traffic_levers", help="runs and evaluations"
    )
    parser.add_argument("--results", type=Path, default=HERE / "results", help="where the table goes")
    parser.add_argument("--interventions", nargs="*", default=[], help="e.g. gt shuffle (the guidance test)")
    parser.add_argument("--guidance-set", default="traffic", help="the evaluation set of the interventions")
    parser.add_argument("--report-only", action="store_true", help="tabulate what is finished, run nothing")
    args = parser.parse_args(argv)
    variants = list(dict.fromkeys(["recipe", *args.variants]))  # every variant is paired with the recipe
    try:
        for variant in variants:
            overrides_of(variant)
    except ValueError as err:
        parser.error(str(err))
    unknown_sets = [s for s in args.sets if s not in EVAL_SETS]
    if unknown_sets:
        parser.error(f"unknown evaluation sets {unknown_sets}; valid: {', '.join(EVAL_SETS)}")
    rows, guidance = [], []
    run = not args.report_only
    for seed in args.seeds:
        runs = {}
        for variant in variants:
            run_dir = args.out / "runs" / variant / f"seed{seed}"
            if run:
                train(args.out, variant, seed)
            if (run_dir / "policy.ckpt").is_file():
                runs[variant] = run_dir
        for eval_set in args.sets:
            if "recipe" not in runs:
                continue
            expert = evaluate(args.out, "expert", eval_set, ["policy=expert"], run)
            scored = {v: evaluate(args.out, f"{v}/seed{seed}", eval_set, [f"checkpoint={d / 'policy.ckpt'}"],
                                  run)
                      for v, d in runs.items()}  # fmt: skip
            if expert is None or scored["recipe"] is None:
                continue
            for variant, episodes in scored.items():
                if episodes is None:
                    continue
                wall = json.loads((runs[variant] / "wall.json").read_text())["wall_s"]
                cell = compare(episodes, scored["recipe"], expert)
                rows.append({"variant": variant, "seed": seed, "set": eval_set, "wall_s": wall, "cell": cell,
                             "overrides": overrides_of(variant)})  # fmt: skip
        for variant, run_dir in runs.items() if args.interventions else ():
            policy = [f"checkpoint={run_dir / 'policy.ckpt'}"]
            own = evaluate(args.out, f"{variant}/seed{seed}", args.guidance_set, policy, run)
            expert = evaluate(args.out, "expert", args.guidance_set, ["policy=expert"], run)
            if own is None or expert is None:
                continue
            for mode in args.interventions:
                name = f"{variant}/seed{seed}/{mode}"
                fed = evaluate(args.out, name, args.guidance_set, [*policy, f"intervention={mode}"], run)
                if fed is None:
                    continue
                guidance.append({"variant": variant, "seed": seed, "mode": mode, "set": args.guidance_set,
                                 "cell": compare(fed, own, expert)})  # fmt: skip
    args.results.mkdir(parents=True, exist_ok=True)
    payload = {"eval_sets": EVAL_SETS, "rows": rows, "guidance": guidance}
    (args.results / "levers.json").write_text(json.dumps(payload, indent=1))
    text = markdown(rows) + (
        f"\nGuidance ({args.guidance_set}):\n\n" + guidance_markdown(guidance) if guidance else ""
    )
    (args.results / "levers.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
