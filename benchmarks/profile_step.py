"""Where the CPU recipe's training time goes: torch.profiler over a real Lightning fit, split by phase.

The run is the recipe's own (``conf/dagger/drive_cpu.yaml`` composed into ``conf/dagger.yaml``: its
DataModule with augmentation, its MTLfDModule, its Trainer with the default callbacks and CSV logger)
on a dataset you point it at, for ``--steps`` optimizer steps ending in one validation pass. Each phase
is wrapped in a ``torch.profiler.record_function`` range (instance attributes, so no code in ``src/``
changes), and its time is the range's own time minus the labelled ranges inside it:

* window decode: ``WindowDataset.__getitems__`` (the gather of a batch's frames and labels);
* collation: the DataLoader's ``collate_fn``;
* uint8 -> float and augmentation: ``DemoDataModule.on_after_batch_transfer`` and its ``BatchAugment``;
* forward (the network), loss (eq. 3: ``MTLfDModule._step`` less the forward), backward, optimizer
  (``optimizer_step`` less the closure's training step), training_step (the rest of it);
* logging (``self.log`` / ``log_dict`` and the loggers' writes) and each callback class's hooks;
* validation: the whole validation loop, reported per pass and amortised over the recipe's interval
  (its validation set and ``val_check_interval``, from the composed config);
* other: the rest of the profiled wall time (Lightning's loop, the DataLoader's iterator, hooks).

The first ``--warmup`` steps are not profiled; their wall time per step is reported beside the
profiled one, since the profiler adds a few microseconds per op. A second table lists the ops with the
most self CPU time. Make a dataset at the recipe's camera first (a few episodes are enough)::

    .venv/bin/mtlfd-generate sim=tiny data=tiny sim.sensors.rgb.width=128 sim.sensors.rgb.height=72 \\
        data.path=outputs/demos_128x72 data.generate.episodes=4 data.generate.frames=800
    .venv/bin/python benchmarks/profile_step.py --data outputs/demos_128x72 --threads 2 --steps 40

Writes ``<--out>/<--name>.{json,md}`` (default ``benchmarks/results/profile_step.{json,md}``).
"""

from __future__ import annotations

import functools
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import harness
import hydra.utils
import lightning.pytorch as pl
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torch.profiler import ProfilerActivity, profile, record_function

from mtlfd.paths import config_dir
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import build_datamodule, load_components, validate_config

#: Prefix of this script's profiler ranges.
PREFIX = "phase::"
#: Table order of the phases (callbacks are added per class, after logging).
PHASES: tuple[str, ...] = ("window decode", "collation", "uint8 -> float", "augmentation", "forward",
                           "loss", "backward", "optimizer", "training_step", "logging")  # fmt: skip
VALIDATION = "validation"


def labelled(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` inside a ``record_function`` range called ``PREFIX + name``."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with record_function(PREFIX + name):
            return fn(*args, **kwargs)

    return wrapper


def label(obj: Any, attr: str, name: str) -> None:
    """Replaces ``obj.attr`` by its :func:`labelled` version (an instance attribute)."""
    setattr(obj, attr, labelled(name, getattr(obj, attr)))


class _LabelledAugment:
    """``BatchAugment`` in a range; keeps its truth value (the DataModule checks ``if self.augment``)."""

    def __init__(self, augment: Any) -> None:
        self.augment = augment

    def __bool__(self) -> bool:
        return bool(self.augment)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        with record_function(PREFIX + "augmentation"):
            return self.augment(*args, **kwargs)


#: Callback hooks that the fit calls (any other attribute of a callback is left alone).
CALLBACK_HOOKS = tuple(name for name in dir(pl.Callback) if name.startswith("on_"))


class Probe(pl.Callback):
    """Labels every phase at ``setup`` and runs the profiler from step ``warmup`` to the end of fit."""

    def __init__(self, warmup: int) -> None:
        self.warmup = warmup
        self.profiler: profile | None = None
        self.clock: dict[str, float] = {}

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        dm = trainer.datamodule
        dm.setup(stage)
        for dataset in (dm.train_set, dm.val_set):
            if dataset is not None:
                label(dataset, "__getitems__", "window decode")
        for hook in ("train_dataloader", "val_dataloader"):
            setattr(dm, hook, self._labelled_collation(getattr(dm, hook)))
        label(dm, "on_after_batch_transfer", "uint8 -> float")
        dm.augment = _LabelledAugment(dm.augment)
        label(pl_module.net, "forward", "forward")
        for attr, name in (
            ("_step", "loss"),
            ("backward", "backward"),
            ("optimizer_step", "optimizer"),
            ("training_step", "training_step"),
            ("log", "logging"),
            ("log_dict", "logging"),
        ):
            label(pl_module, attr, name)  # fmt: skip
        for logger in trainer.loggers:
            for attr in ("log_metrics", "log_hyperparams", "save"):
                label(logger, attr, "logging")
        for callback in trainer.callbacks:
            if callback is not self:
                for hook in CALLBACK_HOOKS:
                    if getattr(type(callback), hook) is not getattr(pl.Callback, hook):
                        label(callback, hook, f"callback {type(callback).__name__}")
        label(trainer.fit_loop.epoch_loop.val_loop, "run", VALIDATION)

    @staticmethod
    def _labelled_collation(make_loader: Callable[[], Any]) -> Callable[[], Any]:
        def wrapper() -> Any:
            loader = make_loader()
            if hasattr(loader, "collate_fn"):
                loader.collate_fn = labelled("collation", loader.collate_fn)
            return loader

        return wrapper

    def on_train_batch_start(self, trainer: pl.Trainer, *args: Any) -> None:
        if trainer.global_step == 1:
            self.clock["unprofiled_start"] = time.perf_counter()
        if trainer.global_step == self.warmup:
            self.clock["unprofiled_end"] = self.clock["start"] = time.perf_counter()
            self.profiler = profile(activities=[ProfilerActivity.CPU])
            self.profiler.start()

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self.profiler is not None:
            self.profiler.stop()
            self.clock["end"] = time.perf_counter()


def phase_times(events: Sequence[Any]) -> dict[str, dict[str, float]]:
    """``{phase: {"ms": own time, "calls": n}}`` from profiler events: a range's time less that of the
    labelled ranges inside it. Inside the validation loop only callbacks count on their own (as
    ``"<callback> (at validation)"``: checkpoints are written there); the rest is the loop's time."""

    def phase(event: Any) -> str | None:
        return event.name[len(PREFIX) :] if event.name.startswith(PREFIX) else None

    def inside_validation(event: Any) -> bool:
        parent = event.cpu_parent
        while parent is not None:
            if phase(parent) == VALIDATION:
                return True
            parent = parent.cpu_parent
        return False

    def nested_ms(event: Any, counts: Callable[[str], bool]) -> float:
        """Time of the nearest ranges below ``event`` whose phase ``counts``."""
        total = 0.0
        for child in event.cpu_children:
            name = phase(child)
            total += child.cpu_time_total / 1e3 if name and counts(name) else nested_ms(child, counts)
        return total

    out: dict[str, dict[str, float]] = defaultdict(lambda: {"ms": 0.0, "calls": 0})
    for event in events:
        name = phase(event)
        if name is None:
            continue
        own = event.cpu_time_total / 1e3
        if name == VALIDATION:
            own -= nested_ms(event, lambda n: n.startswith("callback"))
        elif inside_validation(event):
            if not name.startswith("callback"):
                continue
            name = f"{name} (at validation)"
            own -= nested_ms(event, bool)
        else:
            own -= nested_ms(event, bool)
        out[name]["ms"] += own
        out[name]["calls"] += 1
    return dict(out)


def instantiate_all(group: dict[str, Any] | None) -> list[Any]:
    """Every ``_target_`` node of a callbacks / logger group (as ``mtlfd.training.train.train`` does)."""
    return [hydra.utils.instantiate(node) for node in (group or {}).values() if node and "_target_" in node]


def recipe_config(args: Any, run_dir: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """The recipe's composed config on ``args.data`` (plain), and its validation size (batches, after
    ``trainer.limit_val_batches``) and interval (steps)."""
    overrides = [f"dagger={args.recipe}", *args.overrides]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("dagger", overrides=overrides)
    OmegaConf.set_struct(cfg, False)
    val_batches = float(cfg.data.generate.frames) * float(cfg.data.val_fraction) / int(cfg.data.batch_size)
    limit = cfg.trainer.get("limit_val_batches", 1.0)  # Lightning's: a count (int) or a fraction (float)
    recipe = {
        "val_batches": min(val_batches, limit) if isinstance(limit, int) else val_batches * float(limit),
        "val_check_interval": float(cfg.trainer.val_check_interval),
    }
    for key in ("dagger", "suite"):  # not training settings (as dagger.loop.train_cfg drops them)
        cfg.pop(key, None)
    cfg.paths.output_dir = str(run_dir)
    cfg.data.path, cfg.data.generate = str(args.data), None
    cfg.trainer.max_steps = args.steps
    cfg.trainer.val_check_interval = args.steps
    cfg.trainer.enable_progress_bar = False
    return validate_config(cfg), recipe


def fit(plain: dict[str, Any], probe: pl.Callback) -> tuple[pl.Trainer, Any]:
    """One seeded fit of the composed recipe ``plain``, built as ``mtlfd.training.train.train`` builds
    it, with ``probe`` beside the recipe's own callbacks; returns the trainer and the DataModule."""
    pl.seed_everything(int(plain.get("seed", 0)), workers=True)
    trainer: pl.Trainer = hydra.utils.instantiate(
        plain["trainer"],
        callbacks=[*instantiate_all(plain.get("callbacks")), probe],
        logger=instantiate_all(plain.get("logger")) or False,
    )
    dm = build_datamodule(plain["data"], {})
    module = MTLfDModule(plain["model"], plain["aux"], plain.get("optimizer"), plain.get("scheduler"),
                         dict(dm.data_spec))  # fmt: skip
    trainer.fit(module, datamodule=dm)
    return trainer, dm


def run(args: Any) -> dict[str, Any]:
    """One profiled fit; the payload of :func:`render`."""
    with tempfile.TemporaryDirectory(prefix="profile_step_") as tmp:
        plain, recipe = recipe_config(args, Path(tmp))
        probe = Probe(args.warmup)
        _, dm = fit(plain, probe)
    if probe.profiler is None:
        raise RuntimeError(f"the fit ended before step {args.warmup}; raise --steps above --warmup")
    events = probe.profiler.events()
    profiled = args.steps - args.warmup
    wall_ms = (probe.clock["end"] - probe.clock["start"]) * 1e3
    phases = phase_times(events)
    val = phases.pop(VALIDATION, {"ms": 0.0, "calls": 0})
    at_val = {k: phases.pop(k) for k in [k for k in phases if k.endswith("(at validation)")]}
    passes = max(val["calls"], 1)
    val_batches = len(dm.val_dataloader())
    per_batch = val["ms"] / passes / max(val_batches, 1)
    interval = recipe["val_check_interval"]
    rows = [
        {"phase": name, "ms_per_step": phases[name]["ms"] / profiled, "calls": phases[name]["calls"]}
        for name in [*PHASES, *sorted(k for k in phases if k not in PHASES)]
        if name in phases
    ]
    train_ms = (wall_ms - val["ms"] - sum(v["ms"] for v in at_val.values())) / profiled
    rows.append({"phase": "other (Lightning loop, DataLoader iterator)",
                 "ms_per_step": train_ms - sum(r["ms_per_step"] for r in rows), "calls": None})  # fmt: skip
    # validation happens once per `interval` steps in the recipe, over its own (larger) validation set
    rows.append({"phase": "validation (amortised)", "calls": val["calls"],
                 "ms_per_step": per_batch * recipe["val_batches"] / interval})  # fmt: skip
    rows += [{"phase": f"{name} (amortised)", "calls": v["calls"], "ms_per_step": v["ms"] / passes / interval}
             for name, v in sorted(at_val.items())]  # fmt: skip
    total = sum(r["ms_per_step"] for r in rows)
    for row in rows:
        row["share"] = row["ms_per_step"] / total
    ops = sorted(events.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    top = [{"op": e.key, "calls": e.count, "self_ms_per_step": e.self_cpu_time_total / 1e3 / profiled}
           for e in ops if not e.key.startswith(PREFIX)][: args.top]  # fmt: skip
    unprofiled = (
        (probe.clock["unprofiled_end"] - probe.clock["unprofiled_start"]) * 1e3 / max(args.warmup - 1, 1)
    )
    meta = harness.machine(
        threads=args.threads, torch=torch.__version__, lightning=pl.__version__, recipe=args.recipe,
        overrides=args.overrides, data=str(args.data), batch=int(plain["data"]["batch_size"]),
        encoder=plain["model"]["encoder"]["type"], steps=args.steps, warmup=args.warmup,
        profiled_ms_per_step=train_ms, unprofiled_ms_per_step=unprofiled,
        validation={"passes": val["calls"], "batches": val_batches, "ms_per_batch": per_batch, **recipe},
    )  # fmt: skip
    return {"meta": meta, "phases": rows, "top_ops": top}


def render(payload: dict[str, Any]) -> list[str]:
    """The phase table and the top-ops table."""
    meta, v = payload["meta"], payload["meta"]["validation"]
    lines = [
        f"Training step of the `{meta['recipe']}` recipe ({meta['encoder']}, batch {meta['batch']}), "
        f"torch.profiler over steps {meta['warmup'] + 1}-{meta['steps']}, {meta['threads']} thread(s), "
        f"1-min load {meta['load_average_1min']} ({meta['cores']} cores, shared): "
        f"{meta['profiled_ms_per_step']:.1f} ms/step profiled, {meta['unprofiled_ms_per_step']:.1f} ms/step "
        f"in the unprofiled warm-up steps. Validation: {v['ms_per_batch']:.1f} ms per batch, x "
        f"{v['val_batches']:.0f} batches every {v['val_check_interval']:.0f} steps in the recipe.",
        "",
    ]
    lines += harness.table(
        ("phase", "ms/step", "share", "calls"),
        [(r["phase"], f"{r['ms_per_step']:.2f}", f"{100 * r['share']:.1f} %",
          "" if r["calls"] is None else r["calls"]) for r in payload["phases"]],
        ("---", "---:", "---:", "---:"),
    )  # fmt: skip
    lines += ["", "Ops with the most self CPU time (all phases, validation included):", ""]
    lines += harness.table(
        ("op", "calls", "self ms/step"),
        [(f"`{r['op']}`", r["calls"], f"{r['self_ms_per_step']:.2f}") for r in payload["top_ops"]],
        ("---", "---:", "---:"),
    )
    return lines


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--data", type=Path, required=True, help="a dataset folder (mtlfd-generate)")
    parser.add_argument("--recipe", default="drive_cpu", help="conf/dagger/<recipe>.yaml")
    parser.add_argument("--steps", type=int, default=40, help="optimizer steps, warm-up included")
    parser.add_argument("--warmup", type=int, default=8, help="steps before the profiler starts")
    parser.add_argument("--top", type=int, default=12, help="rows of the top-ops table")
    parser.add_argument("--name", default="profile_step", help="results file stem (default: %(default)s)")
    parser.add_argument(
        "overrides", nargs="*", help="Hydra overrides on top of the recipe, e.g. encoder=small_cnn_s4"
    )
    args = parser.parse_args()
    if args.steps <= args.warmup or args.warmup < 2:
        parser.error(f"need --warmup >= 2 and --steps > --warmup, got {args.warmup} and {args.steps}")
    if not (args.data / "card.json").is_file():
        parser.error(f"--data {args.data} is not a dataset folder; make one with mtlfd-generate (see --help)")
    harness.set_threads(args.threads)
    load_components()
    payload = run(args)
    harness.write(args.out, args.name, payload, render(payload))


if __name__ == "__main__":
    main()
