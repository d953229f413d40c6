"""Training-step time through Lightning vs a hand-written PyTorch loop: same model, data, batch, device.

Both sides run the identical MT-LfD step — forward, eq. 3 (with the L2 term), backward, Adam — on the
same prepared batch served by the same DataLoader; the Lightning side is ``MTLfDModule`` in a plain
``Trainer`` (its logging included, no checkpoints / validation / progress bar). Rounds alternate
(hand, Lightning, hand, ...) so both see the same machine load; each round times its steps after a
warm-up; we report the median per-step time over rounds and the ratio Lightning / hand (goal <= 1.03),
in process CPU time (what the step costs, robust to the other jobs on a shared machine) and wall time.

    .venv/bin/python benchmarks/train_step.py                         # small_cnn + resnet50, fp32 + bf16
    .venv/bin/python benchmarks/train_step.py --encoders small_cnn --precisions fp32 --rounds 3

On this CPU resnet50 runs on a smaller frame (``--resnet-size``, default 72x128) to keep a round
short; small_cnn runs at the paper's 180x320. Writes ``<--out>/<--name>.{json,md}`` (default
``benchmarks/results/train_step.{json,md}``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any

import harness
import lightning.pytorch as pl
import torch
from torch.utils.data import DataLoader, Dataset

from mtlfd import names
from mtlfd.training.losses import mtlfd_loss
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import load_components


class _SameBatch(Dataset):
    """``n`` references to one prepared batch (no collation: the DataLoader uses batch_size=None)."""

    def __init__(self, batch: dict[str, torch.Tensor], n: int) -> None:
        self.batch, self.n = batch, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return self.batch


def make_batch(size: int, history: int, height: int, width: int) -> dict[str, torch.Tensor]:
    """A fixed batch with the batch table's keys (timing only: values do not matter)."""
    g = torch.Generator().manual_seed(0)
    return {
        "frames": torch.rand(size, history, 3, height, width, generator=g),
        "speed": torch.rand(size, generator=g) * 10,
        "command": torch.randint(0, 4, (size,), generator=g),
        "controls": torch.rand(size, 3, generator=g),
        "affordances": torch.rand(size, len(names.AFFORDANCES), generator=g) * 20,
        "affordance_mask": torch.rand(size, len(names.AFFORDANCES), generator=g) > 0.3,
        "primitives": (torch.rand(size, len(names.PRIMITIVES), generator=g) > 0.5).float(),
    }


def _clocks() -> tuple[float, float]:
    """(wall, process CPU) seconds. CPU time is what the step itself costs on one thread, unaffected by
    other processes competing for the cores — this machine is shared, so it is the primary figure."""
    return time.perf_counter(), time.process_time()


class _StepTimer(pl.Callback):
    """Clocks from the start of step ``warmup`` to the end of the last step."""

    def __init__(self, warmup: int) -> None:
        self.warmup, self.start, self.end = warmup, (0.0, 0.0), (0.0, 0.0)

    def on_train_batch_start(self, trainer: pl.Trainer, *args: Any) -> None:
        if trainer.global_step == self.warmup:
            self.start = _clocks()

    def on_train_batch_end(self, trainer: pl.Trainer, *args: Any) -> None:
        self.end = _clocks()


def _per_step(start: tuple[float, float], end: tuple[float, float], steps: int) -> tuple[float, float]:
    return (end[0] - start[0]) / steps, (end[1] - start[1]) / steps


def lightning_round(
    module: MTLfDModule, loader: DataLoader, steps: int, warmup: int, precision: str
) -> tuple[float, float]:
    """(wall, CPU) seconds per step of ``Trainer.fit`` after ``warmup`` steps."""
    timer = _StepTimer(warmup)
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        max_steps=steps,
        precision=precision,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        callbacks=[timer],
        log_every_n_steps=50,
    )
    trainer.fit(module, train_dataloaders=loader)
    return _per_step(timer.start, timer.end, steps - warmup)


def hand_round(
    module: MTLfDModule, loader: DataLoader, steps: int, warmup: int, precision: str
) -> tuple[float, float]:
    """(wall, CPU) seconds per step of the same step written by hand."""
    net, weights = module.net.train(), module.weights
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-4)
    bf16 = precision == "bf16-mixed"
    start = (0.0, 0.0)
    for step, batch in enumerate(loader):
        if step == warmup:
            start = _clocks()
        # like Lightning's bf16-mixed: forward and loss under autocast, backward and step outside
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            outputs = net(batch["frames"], batch["speed"], batch["command"])
            loss = mtlfd_loss(outputs, batch, weights, net.parameters())["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return _per_step(start, _clocks(), steps - warmup)


def measure(encoder: str, precision: str, size: tuple[int, int], args: argparse.Namespace) -> dict[str, Any]:
    """Median ms/step (CPU and wall) of both loops over ``args.rounds`` rounds, alternating the order."""
    torch.manual_seed(0)
    model = {"history": 6, "encoder": {"type": encoder}, "fusion": {"type": "attention"}}
    module = MTLfDModule(model, {"type": "full"}, {"_target_": "torch.optim.Adam", "lr": 3e-4})
    loader = DataLoader(_SameBatch(make_batch(args.batch, 6, *size), args.steps), batch_size=None)
    pl_precision = "bf16-mixed" if precision == "bf16" else "32-true"
    rounds = {
        name: (lambda _, fn=fn: fn(module, loader, args.steps, args.warmup, pl_precision))
        for name, fn in (("hand", hand_round), ("lightning", lightning_round))
    }
    timed = harness.interleaved(rounds, args.rounds, alternate=True)
    # each round returns its own per-step (wall, CPU) seconds, clocked after its warm-up steps
    times: dict[str, list[tuple[float, float]]] = {name: t.outputs for name, t in timed.items()}
    row: dict[str, Any] = {
        "encoder": encoder,
        "precision": precision,
        "input": f"{args.batch}x6x3x{size[0]}x{size[1]}",
    }
    for clock, k in (("cpu", 1), ("wall", 0)):
        for name, values in times.items():
            row[f"{name}_{clock}_ms"] = statistics.median(v[k] for v in values) * 1e3
        row[f"ratio_{clock}"] = row[f"lightning_{clock}_ms"] / row[f"hand_{clock}_ms"]
    row["rounds_ms"] = {name: [[w * 1e3, c * 1e3] for w, c in values] for name, values in times.items()}
    return row


def _size(text: str) -> tuple[int, int]:
    height, width = text.lower().split("x")
    return int(height), int(width)


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--encoders", nargs="+", default=["small_cnn", "resnet50"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    parser.add_argument("--size", type=_size, default=(180, 320), help="frame HxW for small encoders")
    parser.add_argument("--resnet-size", type=_size, default=(72, 128), help="frame HxW for resnets on CPU")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--name", default="train_step", help="results file stem (default: %(default)s)")
    args = parser.parse_args()
    harness.set_threads(args.threads)
    load_components()
    rows = []
    for encoder in args.encoders:
        size = args.resnet_size if encoder.startswith("resnet") else args.size
        for precision in args.precisions:
            rows.append(measure(encoder, precision, size, args))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "rounds_ms"}), flush=True)
    meta = harness.machine(
        device=platform.processor() or platform.machine(),
        threads=args.threads,
        torch=torch.__version__,
        lightning=pl.__version__,
        steps=args.steps,
        warmup=args.warmup,
        rounds=args.rounds,
    )
    lines = [
        f"Training step, Lightning vs hand-written loop, CPU ({meta['device']}), {args.threads} thread(s), "
        f"median over {args.rounds} alternating rounds of {args.steps - args.warmup} timed steps, ms/step. "
        "CPU = process CPU time (robust to other load on this shared machine); wall = elapsed.",
        "",
    ]
    header = ("encoder", "precision", "batch input", "hand CPU", "Lightning CPU", "ratio CPU", "hand wall",
              "Lightning wall", "ratio wall")  # fmt: skip
    lines += harness.table(
        header,
        [
            (r["encoder"], r["precision"], r["input"], f"{r['hand_cpu_ms']:.1f}",
             f"{r['lightning_cpu_ms']:.1f}", f"{r['ratio_cpu']:.3f}", f"{r['hand_wall_ms']:.1f}",
             f"{r['lightning_wall_ms']:.1f}", f"{r['ratio_wall']:.3f}")
            for r in rows
        ],
    )  # fmt: skip
    harness.write(args.out, args.name, {"meta": meta, "rows": rows}, lines)


if __name__ == "__main__":
    main()
