"""GPU training throughput with the real data pipeline, the model alone, policy latency and peak memory.

One prepared script (at most ~8 minutes on one H100) that measures what ``trainer=gpu`` turns on:

* **pipeline**: ``Trainer.fit`` of ``MTLfDModule`` on the real ``DemoDataModule`` — zarr dataset
  decoded in memory, windows gathered on the host, pinned, copied with ``non_blocking``, converted
  and augmented (the default recipe's six augmentations) on the GPU — in samples/s;
* **data only**: the same DataLoader + transfer + augmentation with no model, so "data loading is
  never the bottleneck" is a measured statement (data-only samples/s >> pipeline samples/s);
* **model only**: forward + eq. 3 + backward + Adam on one batch already on the GPU;
* each for ResNet-50 (fp32, bf16-mixed, + channels_last, + torch.compile), ResNet-18 and small_cnn
  at 18x180x320 inputs (6 frames of 320x180);
* **policy latency**: ``Policy.act`` at batch 1 (fp32 and bf16), as in closed-loop driving;
* **peak memory**: ``torch.cuda.max_memory_allocated`` of each row.

The dataset is written through the real store (``mtlfd.data.store``) with synthetic frames and
labels, so no simulator time is spent: throughput does not depend on what the pixels show.

    python benchmarks/gpu_train.py                       # on a GPU machine: all rows, ~6-8 min
    python benchmarks/gpu_train.py --no-compile          # skip the torch.compile row (~1-2 min of it)
    python benchmarks/gpu_train.py --smoke --out /tmp/x  # seconds on a CPU: every code path, tiny sizes

Writes ``<out>/gpu_train.json`` and ``<out>/gpu_train.md`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import harness
import lightning.pytorch as pl
import numpy as np
import torch

from mtlfd import names
from mtlfd.data import store
from mtlfd.data.datamodule import DemoDataModule
from mtlfd.data.schema import ARRAYS
from mtlfd.eval.policy import Policy
from mtlfd.models import build_network
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import load_components

#: The default recipe's augmentations (conf/data/default.yaml).
AUGMENT = {
    "gaussian_blur": {"p": 0.2, "sigma": [0.3, 1.5], "kernel": 5},
    "gaussian_noise": {"p": 0.2, "std": [0.0, 0.04]},
    "pixel_dropout": {"p": 0.1, "rate": [0.0, 0.03]},
    "grayscale": {"p": 0.1},
    "contrast": {"p": 0.3, "factor": [0.7, 1.3]},
    "intensity_shift": {"p": 0.3, "shift": [-0.08, 0.08], "per_channel": True},
}
#: (encoder, precision, channels_last, compile) rows, in order of importance (the budget cuts the tail).
VARIANTS: tuple[tuple[str, str, bool, bool], ...] = (
    ("resnet50", "bf16-mixed", True, False),
    ("resnet50", "32-true", False, False),
    ("resnet50", "bf16-mixed", False, False),
    ("resnet18", "bf16-mixed", True, False),
    ("small_cnn", "bf16-mixed", True, False),
    ("resnet50", "bf16-mixed", True, True),
)


def write_dataset(root: Path, frames: int, height: int, width: int, episode: int = 500) -> Path:
    """A schema-complete dataset of synthetic episodes (moving gradients, random labels)."""
    rng = np.random.default_rng(0)
    camera = {"width": width, "height": height}
    identity = {"sim": {"synthetic": True, "sensors": {"rgb": camera}}, "base_seed": 0, "annotators": None}
    store.create_store(root, {**identity, "max_frames": episode})
    x = np.linspace(0, 255, width, dtype=np.float32)[None, :, None]
    for index, start in enumerate(range(0, frames, episode)):
        length = min(episode, frames - start)
        arrays: dict[str, np.ndarray] = {}
        for key, spec in ARRAYS.items():
            tail = tuple(16 if dim is None else dim for dim in spec.tail)
            arrays[key] = np.zeros((length, *tail), spec.dtype)
        shift = np.arange(length, dtype=np.float32)[:, None, None, None] * 3
        arrays["rgb"] = ((x + shift) % 256 + np.zeros((1, height, 1, 3), np.float32)).astype(np.uint8)
        arrays["speed"] = rng.uniform(0, 12, length).astype(np.float32)
        arrays["command"] = rng.integers(0, len(names.COMMANDS), length).astype(np.int8)
        arrays["controls"] = rng.uniform(0, 1, (length, 3)).astype(np.float32)
        arrays["affordances"] = rng.uniform(0, 40, (length, len(names.AFFORDANCES))).astype(np.float32)
        arrays["affordance_mask"] = rng.uniform(size=(length, len(names.AFFORDANCES))) > 0.3
        arrays["primitives"] = rng.uniform(size=(length, len(names.PRIMITIVES))) > 0.5
        arrays["time"] = (np.arange(length) / 6.0).astype(np.float32)
        store.write_episode(root, index, arrays, {"seed": index})
    store.refresh_card(root)
    return root


class StepTimer(pl.Callback):
    """Wall time of optimizer steps ``warmup`` .. ``warmup + steps`` (CUDA-synchronised)."""

    def __init__(self, warmup: int, steps: int, sync: Callable[[], None]) -> None:
        self.warmup, self.steps, self.sync = warmup, steps, sync
        self.start: float | None = None
        self.seconds: float | None = None

    def on_train_batch_end(self, trainer: pl.Trainer, *args: Any) -> None:
        if trainer.global_step == self.warmup:
            self.sync()
            self.start = time.perf_counter()
        elif trainer.global_step == self.warmup + self.steps and self.start is not None:
            self.sync()
            self.seconds = time.perf_counter() - self.start


def module_for(encoder: str, channels_last: bool, compile_: bool, history: int, size: tuple[int, int]):
    """The paper's network (attention fusion, full aux) with one encoder; small_cnn at its defaults."""
    model = {"history": history, "encoder": {"type": encoder}, "fusion": {"type": "attention"},
             "feature_dim": 512, "channels_last": channels_last, "compile": compile_}  # fmt: skip
    spec = {"history": history, "height": size[0], "width": size[1], "camera": {}}
    return MTLfDModule(model, {"type": "full"}, {"_target_": "torch.optim.Adam", "lr": 3e-4}, None, spec)


def pipeline_row(dm: DemoDataModule, variant: Sequence[Any], args: argparse.Namespace, sync) -> dict:
    """Samples/s of ``Trainer.fit`` on the real DataModule (transfer and GPU augmentation included)."""
    encoder, precision, channels_last, compile_ = variant
    module = module_for(encoder, channels_last, compile_, args.history, (args.height, args.width))
    timer = StepTimer(args.warmup + (args.compile_warmup if compile_ else 0), args.steps, sync)
    trainer = pl.Trainer(
        accelerator=args.accelerator, devices=1, precision=precision, max_steps=timer.warmup + args.steps,
        logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        limit_val_batches=0, num_sanity_val_steps=0, callbacks=[timer],
    )  # fmt: skip
    trainer.fit(module, datamodule=dm)
    if timer.seconds is None:
        raise RuntimeError(f"{variant}: the dataset ran out before {timer.warmup + args.steps} steps")
    return {"samples_s": args.batch * args.steps / timer.seconds, "step_ms": 1e3 * timer.seconds / args.steps}


def model_only_row(variant: Sequence[Any], args: argparse.Namespace, device: torch.device, sync) -> dict:
    """Samples/s of forward + eq. 3 + backward + Adam on one batch already on the device."""
    encoder, precision, channels_last, compile_ = variant
    module = module_for(encoder, channels_last, compile_, args.history, (args.height, args.width))
    module = module.to(device).train()
    optimizer = torch.optim.Adam(module.parameters(), lr=3e-4)
    g = torch.Generator(device="cpu").manual_seed(0)
    b, t, h, w = args.batch, args.history, args.height, args.width
    batch = {
        "frames": torch.rand(b, t, 3, h, w, generator=g),
        "speed": torch.rand(b, generator=g) * 10,
        "command": torch.randint(0, 4, (b,), generator=g),
        "controls": torch.rand(b, 3, generator=g),
        "affordances": torch.rand(b, len(names.AFFORDANCES), generator=g) * 20,
        "affordance_mask": torch.rand(b, len(names.AFFORDANCES), generator=g) > 0.3,
        "primitives": (torch.rand(b, len(names.PRIMITIVES), generator=g) > 0.5).float(),
    }
    batch = {k: v.to(device) for k, v in batch.items()}
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision.startswith("bf16"))

    def step() -> None:
        with autocast:
            loss = module._step(batch)[1]["loss"]
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    for _ in range(args.warmup + (args.compile_warmup if compile_ else 0)):
        step()
    sync()
    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    sync()
    seconds = time.perf_counter() - start
    return {"samples_s": args.batch * args.steps / seconds, "step_ms": 1e3 * seconds / args.steps}


def data_only_row(
    dm: DemoDataModule, workers: int, args: argparse.Namespace, device: torch.device, sync
) -> dict:
    """Samples/s of the DataLoader (``workers`` processes) + host-to-device copy + conversion +
    augmentation, no model."""
    dm.setup("fit")
    dm.num_workers = workers
    loader = dm.train_dataloader()
    dm.num_workers = args.num_workers
    training = type("Training", (), {"training": True})()  # what on_after_batch_transfer reads
    dm.trainer = training  # type: ignore[assignment]
    batches = iter(loader)
    for _ in range(args.warmup):
        next(batches)
    sync()
    start = time.perf_counter()
    for _ in range(args.steps):
        batch = {k: v.to(device, non_blocking=True) for k, v in next(batches).items()}
        dm.on_after_batch_transfer(batch, 0)
    sync()
    dm.trainer = None  # type: ignore[assignment]
    return {"samples_s": args.batch * args.steps / (time.perf_counter() - start)}


def latency_rows(args: argparse.Namespace, device: torch.device, sync) -> list[dict]:
    """Median ms of ``Policy.act`` at batch 1 for each encoder, fp32 and bf16."""
    rows = []
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (args.height, args.width, 3), np.uint8) for _ in range(8)]
    spec = {"history": args.history, "height": args.height, "width": args.width}
    for encoder in args.encoders:
        net = build_network(
            {"history": args.history, "encoder": {"type": encoder}, "fusion": {"type": "attention"}}
        )
        for precision in ("32", "bf16"):
            policy = Policy(net, spec, name=encoder, device=str(device), precision=precision)
            sync()
            act = {
                "act": lambda i, policy=policy: policy.act(
                    {"rgb": frames[i % 8], "speed": [5.0], "command": i % 4}
                )
            }
            timed = harness.interleaved(act, args.latency_steps, warmup=5, sync=sync)["act"]
            rows.append({"encoder": encoder, "precision": precision, "step_ms": timed.median_wall_ms})
    return rows


def _peak_gib(device: torch.device) -> float | None:
    return torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Every row that fits in ``args.budget_s``; returns ``{"meta", "training", "latency", "skipped"}``."""
    began = time.perf_counter()
    device = torch.device("cuda" if args.accelerator == "gpu" else "cpu")
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
    load_components()
    variants = [v for v in VARIANTS if v[0] in args.encoders and (args.compile or not v[3])]
    rows, skipped = [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = write_dataset(Path(tmp) / "demos", args.frames, args.height, args.width)
        dm = DemoDataModule(str(path), history=args.history, batch_size=args.batch, val_fraction=0.0,
                            num_workers=args.num_workers, augment=AUGMENT, pin_memory=device.type == "cuda",
                            memory_budget_gb=64.0)  # fmt: skip
        dm.setup("fit")
        for workers in args.data_workers:
            data = data_only_row(dm, workers, args, device, sync)
            rows.append({"row": f"data only, {workers} workers", "encoder": "-", "precision": "-",
                         "channels_last": "-", "compile": "-", **data, "peak_gib": None})  # fmt: skip
            print(json.dumps(rows[-1]))
        for variant in variants:
            if time.perf_counter() - began > args.budget_s:
                skipped.append(list(variant))
                continue
            for kind, measure in (
                ("pipeline", lambda v=variant: pipeline_row(dm, v, args, sync)),
                ("model only", lambda v=variant: model_only_row(v, args, device, sync)),
            ):
                if device.type == "cuda":
                    torch.cuda.empty_cache()
                    torch.cuda.reset_peak_memory_stats(device)
                result = measure()
                encoder, precision, channels_last, compile_ = variant
                rows.append({"row": kind, "encoder": encoder, "precision": precision,
                             "channels_last": channels_last, "compile": compile_, **result,
                             "peak_gib": _peak_gib(device)})  # fmt: skip
                print(json.dumps(rows[-1]))
    latency = latency_rows(args, device, sync)
    meta = {
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor(),
        "input": f"{args.batch} x {args.history} x 3 x {args.height} x {args.width}",
        "steps": args.steps, "warmup": args.warmup, "num_workers": args.num_workers,
        "torch": torch.__version__, "wall_s": time.perf_counter() - began,
    }  # fmt: skip
    return {"meta": meta, "training": rows, "latency": latency, "skipped": skipped}


def markdown(results: dict[str, Any]) -> str:
    """The results as the tables docs/speed.md quotes."""
    meta = results["meta"]
    lines = [
        f"Training throughput, batch {meta['input']}, {meta['device']}, torch {meta['torch']}, "
        f"{meta['steps']} timed steps after {meta['warmup']} (wall {meta['wall_s']:.0f} s). "
        "pipeline = Trainer.fit on DemoDataModule (pinned host batches, GPU augmentation); "
        "model only = one batch already on the device.",
        "",
        "| row | encoder | precision | channels_last | compile | samples/s | step ms | peak GiB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["training"]:
        step = f"{r['step_ms']:.1f}" if "step_ms" in r else "-"
        peak = f"{r['peak_gib']:.1f}" if r.get("peak_gib") is not None else "-"
        lines.append(
            f"| {r['row']} | {r['encoder']} | {r['precision']} | {r['channels_last']} | {r['compile']} | "
            f"{r['samples_s']:.0f} | {step} | {peak} |"
        )
    lines += ["", "Policy step (`Policy.act`, batch 1) latency, median ms:", "",
              "| encoder | precision | ms |", "|---|---|---|"]  # fmt: skip
    lines += [f"| {r['encoder']} | {r['precision']} | {r['step_ms']:.2f} |" for r in results["latency"]]
    if results["skipped"]:
        lines += ["", f"Skipped (time budget): {results['skipped']}"]
    return "\n".join(lines) + "\n"


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = harness.parser(__doc__, threads=False)
    parser.add_argument("--encoders", nargs="+", default=["resnet50", "resnet18", "small_cnn"])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--height", type=int, default=180)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--history", type=int, default=6)
    parser.add_argument("--frames", type=int, default=6000, help="dataset size (frames)")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--compile-warmup", type=int, default=3, help="extra warm-up steps when compiling")
    parser.add_argument("--latency-steps", type=int, default=50)
    parser.add_argument("--num-workers", type=int, default=6, help="DataLoader workers of the pipeline rows")
    parser.add_argument("--data-workers", type=int, nargs="+", default=[0, 6], help="of the data-only rows")
    parser.add_argument("--no-compile", dest="compile", action="store_false")
    parser.add_argument("--budget-s", type=float, default=400.0, help="start no new row after this")
    parser.add_argument("--accelerator", default="gpu", choices=["gpu", "cpu"])
    parser.add_argument("--smoke", action="store_true", help="CPU, tiny sizes: checks every code path")
    args = parser.parse_args(argv)
    if args.smoke:
        args.accelerator, args.encoders, args.batch, args.height, args.width = "cpu", ["small_cnn"], 4, 36, 64
        args.frames, args.steps, args.warmup, args.compile_warmup, args.latency_steps = 120, 2, 1, 1, 3
        args.num_workers, args.data_workers = 0, [0, 1]
        args.compile = False
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    results = run(args)
    harness.write(args.out, "gpu_train", results, markdown(results))
    return results


if __name__ == "__main__":
    main()
