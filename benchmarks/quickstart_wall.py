"""`make quickstart` at two commits, one after the other on this machine: wall time and headline score.

Each commit is checked out into a temporary ``git worktree`` (the committed files, no ``outputs/``:
what a fresh clone holds) and runs its own ``scripts/quickstart.py`` into a fresh folder, with
``PYTHONPATH=<tree>/src`` and ``MTLFD_CONFIG_DIR=<tree>/conf`` and this environment's Python, so
both commits share the installed packages and differ only in their code and configs. The install a
fresh clone's ``make quickstart`` does first is left out: it costs the same at both commits.

The rounds alternate their order (``harness.interleaved``), so with ``--rounds 2`` each commit runs
once first. Per run it records the wall time, the quickstart's own step times (``timings.json``)
and its headline (``policy success x/N ... expert y/N``). Arguments after ``--`` go to both
quickstarts (``-- --episodes 2 --steps 40,20`` for a short check)::

    .venv/bin/python benchmarks/quickstart_wall.py --baseline 59b6dff --current HEAD

Writes ``<--out>/<--name>.{json,md}`` (default ``benchmarks/results/quickstart_wall.{json,md}``).
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import harness

#: The checkout this script belongs to.
ROOT = Path(__file__).resolve().parent.parent
#: Variant names, in the order of the first round.
VARIANTS = ("baseline", "current")
#: The quickstart's last line: the shipped policy's success next to the expert's.
HEADLINE = re.compile(r"policy success (\d+)/(\d+) \(route completion ([0-9.]+)\), expert (\d+)/(\d+)")


def git(*argv: str) -> str:
    """``git -C ROOT argv`` (:func:`harness.git`)."""
    return harness.git(ROOT, *argv)


def quickstart(tree: Path, out: Path, extra: list[str]) -> dict[str, Any]:
    """Runs ``tree``'s quickstart into ``out``; its wall time, step times and headline score.

    Raises:
        RuntimeError: when the quickstart fails or prints no headline (with the end of its output).
    """
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "MTLFD_CONFIG_DIR": str(tree / "conf"),
           "WANDB_MODE": "offline"}  # fmt: skip
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "scripts/quickstart.py", "--out", str(out), *extra],
        env=env, cwd=tree, capture_output=True, text=True,
    )  # fmt: skip
    wall_s = time.perf_counter() - start
    match = HEADLINE.search(done.stdout)
    if done.returncode != 0 or match is None:
        raise RuntimeError(
            f"the quickstart of {tree} failed (exit {done.returncode}):\n{done.stderr[-3000:]}"
        )
    successes, episodes, completion, expert, expert_episodes = match.groups()
    return {
        "wall_s": wall_s,
        "steps_s": json.loads((out / "timings.json").read_text()),
        "successes": int(successes),
        "episodes": int(episodes),
        "route_completion": float(completion),
        "expert_successes": int(expert),
        "expert_episodes": int(expert_episodes),
    }


def run(args: Any) -> dict[str, Any]:
    """Both commits' quickstarts, ``--rounds`` alternating rounds; the payload of :func:`render`."""
    revisions = {"baseline": args.baseline, "current": args.current}
    with tempfile.TemporaryDirectory(prefix="quickstart_wall_") as tmp:
        trees = {name: Path(tmp) / name for name in VARIANTS}
        for name in VARIANTS:
            git("worktree", "add", "--detach", str(trees[name]), revisions[name])
        try:
            timings = harness.interleaved(
                {name: lambda r, name=name: quickstart(trees[name], Path(tmp) / f"out_{name}_{r}",
                                                       args.quickstart)
                 for name in VARIANTS},
                repeats=args.rounds,
                alternate=True,
            )  # fmt: skip
        finally:
            for tree in trees.values():
                git("worktree", "remove", "--force", str(tree))
    variants = {name: timings[name].outputs for name in VARIANTS}
    medians = {name: statistics.median(r["wall_s"] for r in runs) for name, runs in variants.items()}
    meta = harness.machine(
        rounds=args.rounds, quickstart_args=args.quickstart,
        **{name: git("rev-parse", "--short", revisions[name]) for name in VARIANTS},
    )  # fmt: skip
    return {"meta": meta, "variants": variants, "median_wall_s": medians,
            "speedup": medians["baseline"] / medians["current"]}  # fmt: skip


def render(payload: dict[str, Any]) -> list[str]:
    """One row per run, in the order they ran, and the ratio of the median wall times."""
    meta = payload["meta"]
    lines = [
        f"`scripts/quickstart.py` at two commits, each in a clean worktree, {meta['rounds']} alternating "
        f"round(s), threads as `make quickstart` sets them, 1-min load {meta['load_average_1min']} at "
        f"the end ({meta['cores']} cores). Install time excluded (the same for both).",
        "",
    ]
    rows = []
    for name in VARIANTS:
        for run_ in payload["variants"][name]:
            steps = ", ".join(f"{step} {s:.0f} s" for step, s in run_["steps_s"].items())
            rows.append((f"{name} `{meta[name]}`", f"{run_['wall_s']:.0f}", steps,
                         f"{run_['successes']}/{run_['episodes']}", f"{run_['route_completion']:.2f}",
                         f"{run_['expert_successes']}/{run_['expert_episodes']}"))  # fmt: skip
    lines += harness.table(
        ("commit", "wall (s)", "steps", "policy success", "route completion", "expert"),
        rows,
        ("---", "---:", "---", "---:", "---:", "---:"),
    )
    lines += ["", f"Speed-up (baseline / current median wall time): {payload['speedup']:.2f}x."]
    return lines


def main() -> None:
    parser = harness.parser(__doc__, threads=False)  # the quickstart sets its own threads
    parser.add_argument("--baseline", required=True, help="git revision before the change")
    parser.add_argument("--current", default="HEAD", help="git revision after it (default: HEAD)")
    parser.add_argument("--rounds", type=int, default=1, help="alternating rounds (default: 1)")
    parser.add_argument("--name", default="quickstart_wall", help="results file stem (default: %(default)s)")
    parser.add_argument("quickstart", nargs="*", help="after --: arguments for both quickstarts")
    args = parser.parse_args()
    for revision in (args.baseline, args.current):
        verify = ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{revision}^{{commit}}"]
        if subprocess.run(verify, capture_output=True).returncode != 0:
            parser.error(f"{revision!r} is not a commit of {ROOT}")
    payload = run(args)
    harness.write(args.out, args.name, payload, render(payload))


if __name__ == "__main__":
    main()
