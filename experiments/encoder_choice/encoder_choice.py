"""Which encoder, at which frame size, to train the CPU recipe with: accuracy per CPU-second (issue 26).

For every encoder of ``--encoders`` at every frame size of ``--sizes`` (height x width), the
``drive_cpu`` recipe's network (``conf/dagger.yaml`` with ``dagger=drive_cpu``, composed as
``benchmarks/profile_step.py`` composes it, with ``encoder=<name>``) trains on one dataset until the
training process has spent ``--cpu-minutes`` of CPU time (``time.process_time()``, every thread of the
process: 2 threads spend 2 CPU-s per wall second). Each row then reports:

* samples/s: windows trained per wall second over the fit, data path (window gather, collation,
  uint8 -> float, augmentation) included, on ``--threads`` torch threads; the machine is shared, so
  the rows also keep samples per CPU-second and the 1-min load average;
* the optimizer steps done within the budget;
* validation errors on the dataset's held-out tail (``data.val_fraction``), computed by the recipe's
  own ``Figure3Metrics`` (``MTLfDModule.validation_step``): the mean absolute error of
  ``lead_distance`` (m) and ``lead_speed`` (m/s) where the lead is present (``affordance_mask``), in
  raw units (the network predicts ``raw / names.affordance_scales()``; the metric multiplies back),
  and the control MSE. Validation runs after the budget is spent and costs none of it.

Frame sizes: the dataset is rendered once, at the largest size, and every smaller size is made from
it by resizing all its decoded frames once before training (``torchvision.transforms.v2.functional
.resize``, bilinear with antialiasing), so that every size trains on the same episodes, labels and
held-out tail, and no resize is paid inside the budget or the samples/s. A camera rendering at the
smaller size directly would sample the scene slightly differently; this study compares encoders and
sizes on equal data rather than renderers. A size larger than the dataset's frames is refused.

The focus view (issue 23): on a dataset of ``sim.sensors.rgb.type=focus_camera`` (the wide view
and the focus view side by side), ``split_views`` reads both views and every other encoder reads the
wide (left) view alone, cut from the same frames: the same episodes, labels and held-out tail with and
without the focus view. The row's ``view`` says which (``single`` on a one-view dataset).

Make a dataset at the largest size first (the recipe's own demonstrations at a larger camera), e.g.::

    .venv/bin/mtlfd-generate sim.sensors.rgb.width=192 sim.sensors.rgb.height=108 \\
        path=outputs/demos_108x192 frames=18000 max_frames=600 workers=2
    .venv/bin/python experiments/encoder_choice/encoder_choice.py --data outputs/demos_108x192 \\
        --sizes 108x192 72x128 --cpu-minutes 10

Writes ``<--out>/encoder_choice.{json,md}`` (default ``experiments/encoder_choice/results``) after
every row. A rerun with the same settings (recipe, dataset, budget, threads, overrides) keeps the
finished (encoder, size) rows and trains only the missing ones, so a killed run continues where it
stopped; other settings are refused rather than mixed into one table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import hydra.utils
import lightning.pytorch as pl
import numpy as np
import torch
from torchvision.transforms.v2 import functional as tvf

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import harness
from profile_step import recipe_config

from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.store import DemoStore
from mtlfd.data.windows import WindowDataset
from mtlfd.models.mtlfd import count_parameters
from mtlfd.registries import ENCODERS
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import build_datamodule, load_components

RESULTS = Path(__file__).parent / "results"
STEM = "encoder_choice"
#: The encoders compared by default: the recipe's, its stride-4 stem, and four torchvision trunks.
DEFAULT_ENCODERS = (
    "small_cnn",
    "small_cnn_s4",
    "mobilenet_v3_small",
    "mobilenet_v3_large",
    "regnet_y_400mf",
    "efficientnet_b0",
)
#: Trainer settings of every fit and validation here: on the CPU (the budget is its time), nothing
#: written, nothing drawn.
TRAINER_SETTINGS = {
    "accelerator": "cpu",
    "enable_checkpointing": False,
    "enable_progress_bar": False,
    "enable_model_summary": False,
}
#: Frames resized per call, so that one call's temporary tensors stay small.
RESIZE_CHUNK = 512

Size = tuple[int, int]


def parse_size(text: str) -> Size:
    """``"72x128"`` -> ``(72, 128)``: height x width in pixels (argparse type)."""
    try:
        height, width = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"a frame size is HEIGHTxWIDTH in pixels, e.g. 72x128; got {text!r}"
        ) from None
    if height < 1 or width < 1:
        raise argparse.ArgumentTypeError(f"a frame size needs positive sides, got {text!r}")
    return height, width


def size_label(size: Size) -> str:
    """``(72, 128)`` -> ``"72x128"``, the ``size`` key of a row."""
    return f"{size[0]}x{size[1]}"


class CpuBudget(pl.Callback):
    """Stops the fit once the process has spent ``seconds`` of CPU time since the training started.

    The check runs after every optimizer step, so a fit overruns its budget by less than one step.
    ``cpu_s`` and ``wall_s`` hold what the fit spent, from ``on_train_start`` to ``on_train_end``.
    """

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.cpu_s = self.wall_s = 0.0
        self._cpu = self._wall = 0.0

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._cpu, self._wall = time.process_time(), time.perf_counter()

    def on_train_batch_end(self, trainer: pl.Trainer, *args: Any) -> None:
        if time.process_time() - self._cpu >= self.seconds:
            trainer.should_stop = True

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.cpu_s = time.process_time() - self._cpu
        self.wall_s = time.perf_counter() - self._wall


def resize_frames(frames: np.ndarray, size: Size) -> np.ndarray:
    """(N, H, W, 3) uint8 frames at ``size`` (bilinear, antialiased); the same array at its own size.

    Raises:
        ValueError: the frames are read from disk (the dataset exceeds ``data.memory_budget_gb``), so
            they cannot be resized once in memory.
    """
    if not isinstance(frames, np.ndarray):
        raise ValueError(
            "the dataset's frames do not fit data.memory_budget_gb and are read from disk; raise it "
            "(an override such as data.memory_budget_gb=16) to resize them in memory"
        )
    if tuple(frames.shape[1:3]) == size:
        return frames
    out = np.empty((len(frames), *size, 3), np.uint8)
    for start in range(0, len(frames), RESIZE_CHUNK):
        chunk = torch.from_numpy(frames[start : start + RESIZE_CHUNK]).permute(0, 3, 1, 2)
        out[start : start + len(chunk)] = tvf.resize(chunk, list(size), antialias=True).permute(0, 2, 3, 1)
    return out


class FrameSizes:
    """The dataset's training and validation windows, decoded once, at the frame size of each row.

    The first row's DataModule decodes the frames (``setup``); a size's resized frames (and their wide
    view, on a focus-camera dataset) are kept while its rows train (rows come size by size), so each
    size is resized once.
    """

    def __init__(self) -> None:
        self.base: tuple[WindowDataset, WindowDataset] | None = None
        self.key: tuple[Size, bool] | None = None
        self.windows: tuple[WindowDataset, WindowDataset] | None = None

    def at(self, dm: DemoDataModule, size: Size, wide_only: bool) -> tuple[WindowDataset, WindowDataset]:
        """The (training, validation) windows at ``size``, their left half alone if ``wide_only``;
        ``dm`` decodes them if nothing has yet."""
        if self.base is None:
            dm.setup("fit")
            self.base = dm.train_set, dm.val_set
        if self.key != (size, wide_only):
            frames = resize_frames(self.base[0].frames, size)  # both sets share one frame array
            if wide_only:
                frames = np.ascontiguousarray(frames[:, :, : size[1] // 2])
            train, val = (WindowDataset(frames, d.labels, d.ends, d.history, d.ids) for d in self.base)
            self.key, self.windows = (size, wide_only), (train, val)
        return self.windows


def view_of(encoder: str, focus: bool) -> str:
    """What an encoder sees of a frame: ``single`` (a one-view camera), ``wide`` (a focus camera's left
    half, for an encoder that does not split views) or ``wide+focus`` (``split_views``)."""
    if not focus:
        return "single"
    return "wide+focus" if encoder == "split_views" else "wide"


def camera_type(card: dict[str, Any]) -> str:
    """The ``sim.sensors.rgb.type`` a dataset was recorded with (``front_camera`` when not recorded)."""
    return str((((card.get("sim") or {}).get("sensors") or {}).get("rgb") or {}).get("type", "front_camera"))


def settings_of(args: argparse.Namespace) -> dict[str, Any]:
    """What a row's figures depend on beyond its encoder and size: rows of other settings never mix."""
    return {
        "recipe": args.recipe,
        "data": str(args.data.resolve()),
        "cpu_minutes": args.cpu_minutes,
        "threads": args.threads,
        "overrides": list(args.overrides),
    }


def load_rows(path: Path, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """The finished rows of an earlier run with the same settings (none if ``path`` does not exist).

    Raises:
        ValueError: ``path`` holds rows measured with other settings.
    """
    if not path.is_file():
        return []
    earlier = json.loads(path.read_text())
    if earlier["settings"] != settings:
        raise ValueError(
            f"{path} holds rows of other settings ({earlier['settings']}, now {settings}); "
            "pass another --out, or delete it to start over"
        )
    return earlier["rows"]


def finite_or_none(value: Any) -> float | None:
    """A metric as a float; ``None`` for NaN (e.g. no lead in the held-out tail), so the JSON is strict."""
    number = float(value)
    return number if math.isfinite(number) else None


def train_row(
    args: argparse.Namespace, encoder: str, size: Size, frames: FrameSizes, view: str = "single"
) -> dict[str, Any]:
    """One (encoder, size) row: a fit of the recipe's network within the CPU budget, then validation;
    ``view="wide"`` trains on the left half of each frame (a focus camera's wide view)."""
    with tempfile.TemporaryDirectory(prefix="encoder_choice_") as tmp:
        # steps=-1: no step limit, the budget ends the fit
        compose_args = SimpleNamespace(recipe=args.recipe, overrides=[f"encoder={encoder}", *args.overrides],
                                       data=args.data, steps=-1)  # fmt: skip
        plain, _ = recipe_config(compose_args, Path(tmp))
        # recipe_config set val_check_interval to the steps (-1); no batch is validated in the fit (that
        # would spend budget), so any count does: the held-out tail is scored after it
        trainer_cfg = {**plain["trainer"], **TRAINER_SETTINGS, "val_check_interval": 1}
        fit_cfg = {**trainer_cfg, "limit_val_batches": 0}
        pl.seed_everything(int(plain.get("seed", 0)), workers=True)
        dm = build_datamodule(plain["data"], {})
        # DemoDataModule.setup keeps the sets it has
        dm.train_set, dm.val_set = frames.at(dm, size, wide_only=view == "wide")
        module = MTLfDModule(plain["model"], plain["aux"], plain.get("optimizer"), plain.get("scheduler"))
        budget = CpuBudget(60.0 * args.cpu_minutes)
        trainer: pl.Trainer = hydra.utils.instantiate(fit_cfg, callbacks=[budget], logger=False)
        trainer.fit(module, datamodule=dm)
        validator: pl.Trainer = hydra.utils.instantiate(trainer_cfg, callbacks=[], logger=False)
        (metrics,) = validator.validate(module, datamodule=dm, verbose=False)
    params = count_parameters(module.net)
    samples = trainer.global_step * dm.batch_size
    return {
        "encoder": encoder,
        "size": size_label(size),
        "view": view,
        "params": params["total"],
        "encoder_params": params["encoder"],
        "batch": dm.batch_size,
        "steps": trainer.global_step,
        "cpu_s": budget.cpu_s,
        "wall_s": budget.wall_s,
        "samples_per_s": samples / budget.wall_s,
        "samples_per_cpu_s": samples / budget.cpu_s,
        "load_average_1min": harness.machine()["load_average_1min"],
        "val_windows": len(dm.val_set),
        "lead_distance_mae_m": finite_or_none(metrics["val/affordance_mae_lead_distance"]),
        "lead_speed_mae_ms": finite_or_none(metrics["val/affordance_mae_lead_speed"]),
        "control_mse": finite_or_none(metrics["val/control_mse"]),
    }


def render(payload: dict[str, Any]) -> list[str]:
    """The results table, one row per (encoder, size), with what it was measured on."""
    settings, meta = payload["settings"], payload["meta"]

    def number(value: float | None, digits: int) -> str:
        return "n/a" if value is None else f"{value:.{digits}f}"

    lines = [
        f"The `{settings['recipe']}` recipe's network per encoder and frame size (height x width), each "
        f"trained for {settings['cpu_minutes']:g} CPU-min on {settings['threads']} thread(s) on "
        f"`{settings['data']}` ({meta['frames']} frames at {meta['dataset_size']}; smaller sizes resized "
        f"from it), batch {payload['rows'][0]['batch']}, overrides {settings['overrides'] or 'none'}. "
        f"samples/s is wall time on a shared {meta['cores']}-core machine (each row's load average and "
        "samples per CPU-s are in the JSON). Errors on the held-out tail: lead MAEs where a lead is "
        "present, raw units.",
        "",
    ]
    lines += harness.table(
        ("encoder", "size", "view", "params", "samples/s", "steps", "CPU-min", "lead-distance MAE (m)",
         "lead-speed MAE (m/s)", "control MSE"),
        [(r["encoder"], r["size"], r.get("view", "single"), f"{r['params']:,}", f"{r['samples_per_s']:.1f}",
          r["steps"],
          f"{r['cpu_s'] / 60:.2f}", number(r["lead_distance_mae_m"], 2), number(r["lead_speed_mae_ms"], 2),
          number(r["control_mse"], 4)) for r in payload["rows"]],
        ("---", "---", "---", "---:", "---:", "---:", "---:", "---:", "---:", "---:"),
    )  # fmt: skip
    return lines


def run(args: argparse.Namespace, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Trains every (encoder, size) row missing from ``rows`` (the finished ones), writing the results
    after each; returns the payload."""
    settings, store = settings_of(args), DemoStore(str(args.data))
    meta = harness.machine(
        torch=torch.__version__, lightning=pl.__version__,
        dataset_size=size_label(store.image_shape()), frames=int(store.card["frames"]),
    )  # fmt: skip
    payload = {"settings": settings, "meta": meta, "rows": rows}
    done = {(row["encoder"], row["size"]) for row in rows}
    frames, focus = FrameSizes(), camera_type(store.card) == "focus_camera"
    for size in args.sizes:
        for encoder in args.encoders:
            if (encoder, size_label(size)) not in done:
                rows.append(train_row(args, encoder, size, frames, view_of(encoder, focus)))
                harness.write(args.out, STEM, payload, render(payload))
    return payload


def main(argv: Sequence[str] | None = None) -> None:
    """Parses the command line (see the module docstring), checks it, and runs the study."""
    parser = harness.parser(__doc__)
    parser.set_defaults(out=RESULTS, threads=2)
    parser.add_argument("--data", type=Path, required=True, help="a dataset folder at the largest size")
    parser.add_argument("--encoders", nargs="+", default=list(DEFAULT_ENCODERS), help="ENCODERS names")
    parser.add_argument(
        "--sizes", nargs="+", type=parse_size, default=[(72, 128)],
        help="frame sizes HEIGHTxWIDTH, none above the dataset's (default: 72x128)",
    )  # fmt: skip
    parser.add_argument(
        "--cpu-minutes", type=float, default=10.0,
        help="CPU time of each row's fit, all threads together (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--recipe", default="drive_cpu", help="conf/dagger/<recipe>.yaml")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides on top of the recipe, e.g. seed=1")
    args = parser.parse_args(argv)
    if not (args.data / "card.json").is_file():
        parser.error(f"--data {args.data} is not a dataset folder; make one with mtlfd-generate (see --help)")
    if not args.cpu_minutes > 0:
        parser.error(f"--cpu-minutes must be > 0, got {args.cpu_minutes}")
    load_components()
    unknown = [name for name in args.encoders if name not in ENCODERS]
    if unknown:
        parser.error(f"unknown encoders {unknown}; valid: {ENCODERS.valid_names()}")
    height, width = DemoStore(str(args.data)).image_shape()
    too_large = [size_label(s) for s in args.sizes if s[0] > height or s[1] > width]
    if too_large:
        parser.error(f"sizes {too_large} exceed the dataset's {height}x{width} frames; render it larger")
    try:
        rows = load_rows(args.out / f"{STEM}.json", settings_of(args))
    except ValueError as err:
        parser.error(str(err))
    harness.set_threads(args.threads)
    run(args, rows)


if __name__ == "__main__":
    main()
