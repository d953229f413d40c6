"""The CPU recipe's real fit at a baseline commit beside the working tree: ms/step, samples/s, losses.

Each variant is one Lightning fit of the recipe as ``benchmarks/profile_step.py`` composes and runs it
(``conf/dagger/<recipe>.yaml`` in ``conf/dagger.yaml``: its DataModule with augmentation, its
MTLfDModule, its Trainer with the default callbacks and CSV logger), for ``--steps`` optimizer steps
and one validation pass, on the dataset given. Every fit runs in its own Python process with
``PYTHONPATH=<tree>/src`` and ``MTLFD_CONFIG_DIR=<tree>/conf``, so it runs that tree's code and that
tree's recipe: ``--baseline REV`` is checked out into a temporary ``git worktree``, the other tree is
this checkout as it is on disk (uncommitted edits included), with ``--current`` overrides of its own
(``--baseline HEAD --current trainer.precision=bf16-mixed`` compares one commit's fp32 and bf16
fits). The rounds are interleaved and alternate
their order (``harness.interleaved``), so both variants see the same machine load.

Per fit it records the wall and process-CPU time of the training steps after ``--warmup`` (validation
excluded), the validation pass per batch (amortised over the recipe's ``val_check_interval`` and its
validation batches after ``trainer.limit_val_batches``), and the first ``--losses`` training losses.
Both variants start from the same seed, so their losses differ by float noise at most when a change
keeps what is computed; the largest difference is reported. Make a dataset at the recipe's camera::

    .venv/bin/mtlfd-generate sim=tiny data=tiny sim.sensors.rgb.width=128 sim.sensors.rgb.height=72 \\
        data.path=outputs/demos_128x72 data.generate.episodes=4 data.generate.frames=800
    .venv/bin/python benchmarks/recipe_step.py --data outputs/demos_128x72 --baseline HEAD~3 --threads 2

Writes ``<--out>/<--name>.{json,md}`` (default ``benchmarks/results/recipe_step.{json,md}``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import harness
import lightning.pytorch as pl

#: The checkout this script belongs to (the working tree variant).
ROOT = Path(__file__).resolve().parent.parent
#: Variant names, in the order of the first round.
VARIANTS = ("baseline", "current")


class Clock(pl.Callback):
    """Times the training steps from step ``warmup`` to the first validation (wall and process-CPU ms)
    and that validation, and keeps the first ``losses`` training losses."""

    def __init__(self, warmup: int, losses: int) -> None:
        self.warmup, self.max_losses = warmup, losses
        self.losses: list[float] = []
        self.start: tuple[float, float] | None = None
        self.train: tuple[float, float] | None = None
        self.val: tuple[float, float] | None = None

    @staticmethod
    def _now() -> tuple[float, float]:
        return time.perf_counter(), time.process_time()

    def _since(self, start: tuple[float, float]) -> tuple[float, float]:
        now = self._now()
        return (now[0] - start[0]) * 1e3, (now[1] - start[1]) * 1e3

    def on_train_batch_start(self, trainer: pl.Trainer, *args: Any) -> None:
        if trainer.global_step == self.warmup and self.start is None:
            self.start = self._now()

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: Any, outputs: Any, *args: Any) -> None:
        if len(self.losses) < self.max_losses:
            self.losses.append(float(outputs["loss"]))

    def on_validation_start(self, trainer: pl.Trainer, pl_module: Any) -> None:
        if self.start is not None and self.train is None:
            self.train, self.start = self._since(self.start), self._now()

    def on_validation_end(self, trainer: pl.Trainer, pl_module: Any) -> None:
        if self.train is not None and self.val is None:
            self.val = self._since(self.start)


def worker(args: argparse.Namespace) -> dict[str, Any]:
    """One timed fit with the ``mtlfd`` on ``sys.path`` (the variant's tree); what :func:`fit` reads."""
    import profile_step
    import torch

    import mtlfd

    harness.set_threads(args.threads)
    profile_step.load_components()
    with tempfile.TemporaryDirectory(prefix="recipe_step_") as tmp:
        plain, recipe = profile_step.recipe_config(args, Path(tmp))
        clock = Clock(args.warmup, args.losses)
        trainer, _ = profile_step.fit(plain, clock)
    if clock.train is None or clock.val is None:
        raise RuntimeError(f"the fit ended before step {args.warmup}; raise --steps above --warmup")
    steps = args.steps - args.warmup
    val_batches = max(sum(trainer.num_val_batches), 1)
    val_ms_per_step = clock.val[0] / val_batches * recipe["val_batches"] / recipe["val_check_interval"]
    train_ms = clock.train[0] / steps
    return {
        "train_ms_per_step": train_ms,
        "train_cpu_ms_per_step": clock.train[1] / steps,
        "val_ms_per_batch": clock.val[0] / val_batches,
        "ms_per_step": train_ms + val_ms_per_step,
        "batch": int(plain["data"]["batch_size"]),
        "losses": clock.losses,
        "torch": torch.__version__,
        "mtlfd": str(Path(mtlfd.__file__).parent),  # which tree's code ran
        "recipe_validation": recipe,
    }


def git(*argv: str) -> str:
    """``git -C ROOT argv`` stripped stdout (raises on a failing command)."""
    return subprocess.run(
        ["git", "-C", str(ROOT), *argv], capture_output=True, text=True, check=True
    ).stdout.strip()


def fit(tree: Path, args: argparse.Namespace, out: Path, extra: list[str]) -> dict[str, Any]:
    """:func:`worker` run in a subprocess on ``tree``'s ``src/`` and ``conf/``, with the overrides and
    ``extra`` (this variant's own); its result."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "MTLFD_CONFIG_DIR": str(tree / "conf"),
           "OMP_NUM_THREADS": str(args.threads)}  # fmt: skip
    argv = [sys.executable, __file__, "--worker", str(out), "--data", str(Path(args.data).resolve()),
            "--recipe", args.recipe, "--steps", str(args.steps), "--warmup", str(args.warmup),
            "--losses", str(args.losses), "--threads", str(args.threads),
            *args.overrides, *extra]  # fmt: skip
    done = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=tree)
    if done.returncode != 0:
        raise RuntimeError(f"the fit on {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(out.read_text())


def summary(fits: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians over one variant's rounds, and the losses of its first round."""
    ms = statistics.median(f["ms_per_step"] for f in fits)
    train_ms = statistics.median(f["train_ms_per_step"] for f in fits)
    batch = fits[0]["batch"]
    return {
        "ms_per_step": ms,
        "train_ms_per_step": train_ms,
        "train_cpu_ms_per_step": statistics.median(f["train_cpu_ms_per_step"] for f in fits),
        "val_ms_per_batch": statistics.median(f["val_ms_per_batch"] for f in fits),
        "samples_per_s": batch * 1e3 / ms,
        "train_samples_per_s": batch * 1e3 / train_ms,
        "rounds_ms_per_step": [f["ms_per_step"] for f in fits],
        "losses": fits[0]["losses"],
        "mtlfd": fits[0]["mtlfd"],
        "validation": fits[0]["recipe_validation"],  # this tree's recipe: batches, interval
        "losses_repeat_max_abs_diff": max(
            (abs(a - b) for f in fits[1:] for a, b in zip(f["losses"], fits[0]["losses"], strict=True)),
            default=0.0,
        ),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Both variants, ``--rounds`` interleaved fits each; the payload of :func:`render`."""
    with tempfile.TemporaryDirectory(prefix="recipe_step_") as tmp:
        base = Path(tmp) / "baseline"
        git("worktree", "add", "--detach", str(base), args.baseline)
        try:
            trees = {"baseline": base, "current": ROOT}
            extra = {"baseline": [], "current": list(args.current)}
            timings = harness.interleaved(
                {name: lambda r, name=name: fit(trees[name], args, Path(tmp) / f"{name}_{r}.json",
                                                extra[name])
                 for name in VARIANTS},
                repeats=args.rounds,
                alternate=True,
            )  # fmt: skip
        finally:
            git("worktree", "remove", "--force", str(base))
    variants = {name: summary(timings[name].outputs) for name in VARIANTS}
    losses = [variants[name]["losses"] for name in VARIANTS]
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    first = timings["current"].outputs[0]
    meta = harness.machine(
        threads=args.threads, recipe=args.recipe, overrides=args.overrides, current_overrides=args.current,
        data=str(args.data),
        steps=args.steps, warmup=args.warmup, rounds=args.rounds, batch=first["batch"], torch=first["torch"],
        baseline=git("rev-parse", "--short", args.baseline),
        current=git("rev-parse", "--short", "HEAD") + ("+uncommitted" if dirty else "")
        + "".join(f" {o}" for o in args.current),
    )  # fmt: skip
    return {
        "meta": meta,
        "variants": variants,
        "speedup": variants["baseline"]["ms_per_step"] / variants["current"]["ms_per_step"],
        "train_speedup": variants["baseline"]["train_ms_per_step"] / variants["current"]["train_ms_per_step"],
        "losses_max_abs_diff": max(abs(a - b) for a, b in zip(*losses, strict=True)),
    }


def render(payload: dict[str, Any]) -> list[str]:
    """The side-by-side table and the loss comparison."""
    meta, variants = payload["meta"], payload["variants"]
    lines = [
        f"Training fit of the `{meta['recipe']}` recipe (batch {meta['batch']}), {meta['rounds']} "
        f"interleaved rounds of {meta['steps']} steps ({meta['warmup']} untimed), {meta['threads']} "
        f"thread(s), 1-min load {meta['load_average_1min']} ({meta['cores']} cores, shared). ms/step = "
        "training step + validation amortised over each tree's recipe ("
        + ", ".join(
            f"{name}: {v['validation']['val_batches']:.0f} batches every "
            f"{v['validation']['val_check_interval']:.0f} steps"
            for name, v in variants.items()
        )
        + "); medians over rounds.",
        "",
    ]
    labels = {"baseline": f"baseline `{meta['baseline']}`", "current": f"current `{meta['current']}`"}
    keys = ("ms_per_step", "samples_per_s", "train_ms_per_step", "train_cpu_ms_per_step", "val_ms_per_batch")
    lines += harness.table(
        ("variant", "ms/step", "samples/s", "train ms/step", "train CPU ms/step", "val ms/batch"),
        [(labels[name], *(f"{v[k]:.1f}" for k in keys)) for name, v in variants.items()],
        ("---", "---:", "---:", "---:", "---:", "---:"),
    )
    n = len(variants["current"]["losses"])
    lines += [
        "",
        f"Speed-up (baseline / current ms per step): {payload['speedup']:.2f}x with validation, "
        f"{payload['train_speedup']:.2f}x training steps only. First {n} training losses, same seed: max "
        f"|difference| {payload['losses_max_abs_diff']:.3g}.",
    ]
    return lines


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--data", type=Path, required=True, help="a dataset folder (mtlfd-generate)")
    parser.add_argument("--baseline", default="HEAD", help="git revision to compare against (default: HEAD)")
    parser.add_argument("--recipe", default="drive_cpu", help="conf/dagger/<recipe>.yaml")
    parser.add_argument("--steps", type=int, default=60, help="optimizer steps per fit, warm-up included")
    parser.add_argument("--warmup", type=int, default=10, help="steps before the clock starts")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved fits per variant")
    parser.add_argument("--losses", type=int, default=10, help="training losses compared")
    parser.add_argument("--name", default="recipe_step", help="results file stem (default: %(default)s)")
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # one fit, its JSON written there
    parser.add_argument(
        "--current", action="append", default=[], metavar="OVERRIDE",
        help="a Hydra override for the current variant only (repeat for more), "
        "e.g. trainer.precision=bf16-mixed",
    )  # fmt: skip
    parser.add_argument("overrides", nargs="*", help="Hydra overrides on top of the recipe (both variants)")
    args = parser.parse_args()
    if args.steps <= args.warmup or args.warmup < 1 or args.losses > args.steps or args.rounds < 1:
        parser.error("need --warmup >= 1, --steps > --warmup, --losses <= --steps and --rounds >= 1")
    if not (args.data / "card.json").is_file():
        parser.error(f"--data {args.data} is not a dataset folder; make one with mtlfd-generate (see --help)")
    if args.worker is not None:
        args.worker.write_text(json.dumps(worker(args)))
        return
    payload = run(args)
    harness.write(args.out, args.name, payload, render(payload))


if __name__ == "__main__":
    main()
