"""Roofline of the CPU recipe: this machine's fp32 GEMM / conv throughput against the training step's.

Three measurements, each at every ``--threads`` count (1 and 2 by default: the 2-core recipe):

1. **The limit.** Sustained fp32 GFLOP/s of a square GEMM (``--gemm`` N, the machine's best case), of
   each conv layer of the recipe's encoder at its real shape (``--recipe-encoder`` on ``--batch`` x
   ``--history`` x ``HxW`` frames, recorded by forward hooks) and of the same layers as im2col GEMMs
   (M = batch * output pixels, K = in_channels * k * k, N = out_channels). Kernels of one thread
   count are timed interleaved, so that they share the machine's load.
2. **The work.** Each encoder's forward FLOPs per sample and the whole network's, counted by
   ``torch.utils.flop_counter.FlopCounterMode`` (convolutions and matrix products; element-wise ops
   are not counted), and the training step's FLOPs counted over forward + backward (the frames need
   no gradient, so this is below the usual 3x forward estimate, which is reported beside it).
   ``FlopCounterMode`` overcounts the backward of grouped (depthwise) convolutions by about their
   group count (a 64-group 3x3 conv counts 66x its forward for forward + backward, not ~3x), so the
   step's work is the counted figure capped at 3x forward: exact for plain convolutions, the usual
   estimate for the MobileNet / EfficientNet / RegNet families.
3. **The achieved rate.** The bare recipe step (forward, eq. 3 with the L2 term, backward, Adam; the
   loop of ``train_step.py``'s hand-written side, one prepared batch, no data path) per encoder; its
   work (above) / wall time, as a fraction of the square GEMM's and of the best recipe conv's rate.

    .venv/bin/python benchmarks/roofline.py                                  # every encoder, 1 and 2 threads
    .venv/bin/python benchmarks/roofline.py --encoders small_cnn small_cnn_s4 --threads 2 --steps 6

Figures are wall time (a 2-thread run cannot be read from process CPU time); on a shared machine
they are lower bounds of what the cores can do, and the ``per CPU-s`` columns (FLOPs per process
CPU-second) show how much of the gap is other jobs' load. Writes ``<--out>/<--name>.{json,md}``
(default ``benchmarks/results/roofline.{json,md}``).
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any

import harness
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader
from torch.utils.flop_counter import FlopCounterMode
from train_step import _SameBatch, hand_round, make_batch

from mtlfd.registries import ENCODERS
from mtlfd.training.losses import mtlfd_loss
from mtlfd.training.module import MTLfDModule
from mtlfd.training.train import load_components


def model_config(encoder: str, history: int, feature_dim: int) -> dict[str, Any]:
    """The recipe's network (conf/dagger/drive_cpu.yaml: attention fusion, feature_dim 256) on ``encoder``."""
    return {"history": history, "encoder": {"type": encoder}, "fusion": {"type": "attention"},
            "feature_dim": feature_dim}  # fmt: skip


def conv_shapes(encoder: nn.Module, frames: torch.Tensor) -> list[dict[str, Any]]:
    """Every ``nn.Conv2d`` call of ``encoder`` on ``frames`` (B, C, H, W): its input and output shapes
    and its hyper-parameters, in call order (forward hooks, so it holds for any encoder)."""
    calls: list[dict[str, Any]] = []

    def hook(module: nn.Conv2d, inputs: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        calls.append({
            "input": list(inputs[0].shape), "output": list(output.shape), "out_channels": module.out_channels,
            "kernel": list(module.kernel_size), "stride": list(module.stride),
            "padding": list(module.padding), "groups": module.groups,
        })  # fmt: skip

    handles = [m.register_forward_hook(hook) for m in encoder.modules() if isinstance(m, nn.Conv2d)]
    try:
        with torch.no_grad():
            encoder(frames)
    finally:
        for handle in handles:
            handle.remove()
    return calls


def conv_flops(shape: dict[str, Any]) -> int:
    """Multiply-adds x 2 of one conv call recorded by :func:`conv_shapes`."""
    batch, cin = shape["input"][:2]
    _, cout, ho, wo = shape["output"]
    kh, kw = shape["kernel"]
    return 2 * batch * ho * wo * cout * (cin // shape["groups"]) * kh * kw


def kernels(args: Any) -> dict[str, tuple[Callable[[], Any], int, str]]:
    """``{name: (fn, flops, shape text)}``: the square GEMM and the recipe encoder's convs and GEMMs."""
    g = torch.Generator().manual_seed(0)
    n = args.gemm
    a, b = torch.rand(n, n, generator=g), torch.rand(n, n, generator=g)
    out: dict[str, tuple[Callable[[], Any], int, str]] = {
        "gemm square": (lambda: a @ b, 2 * n**3, f"{n}x{n} @ {n}x{n}")
    }
    encoder = ENCODERS.build({"type": args.recipe_encoder}, in_channels=3 * args.history)
    frames = torch.rand(args.batch, 3 * args.history, args.height, args.width, generator=g)
    for i, shape in enumerate(conv_shapes(encoder, frames)):
        x = torch.rand(shape["input"], generator=g)
        cin = shape["input"][1] // shape["groups"]
        w = torch.rand(shape["out_channels"], cin, *shape["kernel"], generator=g)
        flops = conv_flops(shape)
        dims = " -> ".join("x".join(map(str, shape[k])) for k in ("input", "output"))
        text = f"{dims}, k{shape['kernel'][0]} s{shape['stride'][0]}"
        out[f"conv {i + 1}"] = (
            lambda x=x, w=w, s=shape: F.conv2d(x, w, None, s["stride"], s["padding"], 1, s["groups"]),
            flops,
            text,
        )
        if shape["groups"] == 1:
            m = shape["output"][0] * shape["output"][2] * shape["output"][3]
            k = cin * shape["kernel"][0] * shape["kernel"][1]
            lhs, rhs = torch.rand(m, k, generator=g), torch.rand(k, shape["out_channels"], generator=g)
            out[f"gemm {i + 1}"] = (
                lambda lhs=lhs, rhs=rhs: lhs @ rhs,
                2 * m * k * shape["out_channels"],
                f"{m}x{k} @ {k}x{shape['out_channels']} (conv {i + 1} as im2col)",
            )
    return out


def measure_kernels(args: Any, threads: int) -> list[dict[str, Any]]:
    """GFLOP/s (wall and per process CPU-second) of every :func:`kernels` entry at ``threads``."""
    harness.set_threads(threads)
    table = kernels(args)
    timed = harness.interleaved({name: (lambda _, fn=fn: fn()) for name, (fn, _, _) in table.items()},
                                args.repeats, warmup=2, alternate=True)  # fmt: skip
    return [
        {"kernel": name, "shape": text, "threads": threads, "gflops": flops,
         "wall_ms": timed[name].median_wall_ms, "cpu_ms": timed[name].median_cpu_ms,
         "gflop_s": flops / timed[name].median_wall_ms / 1e6,
         "gflop_per_cpu_s": flops / max(timed[name].median_cpu_ms, 1e-9) / 1e6}
        for name, (_, flops, text) in table.items()
    ]  # fmt: skip


def count_flops(args: Any, encoder: str) -> dict[str, Any]:
    """Forward FLOPs per sample (encoder alone, whole network) and one training step's counted FLOPs."""
    module = MTLfDModule(model_config(encoder, args.history, args.feature_dim), {"type": "full"})
    net = module.net.train()
    batch = make_batch(args.batch, args.history, args.height, args.width)
    one = torch.rand(1, 3 * args.history, args.height, args.width)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net.encoder.eval()(one)
    encoder_flops = counter.get_total_flops()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net.eval()(batch["frames"][:1], batch["speed"][:1], batch["command"][:1])
    forward = counter.get_total_flops()
    net.train()
    with FlopCounterMode(display=False) as counter:
        outputs = net(batch["frames"], batch["speed"], batch["command"])
        mtlfd_loss(outputs, batch, module.weights, net.parameters())["loss"].backward()
    return {
        "encoder": encoder,
        "params_m": sum(p.numel() for p in net.encoder.parameters()) / 1e6,
        "encoder_mflops_per_sample": encoder_flops / 1e6,
        "network_mflops_per_sample": forward / 1e6,
        "step_gflops_counted": counter.get_total_flops() / 1e9,
        "step_gflops_3x_forward": 3 * forward * args.batch / 1e9,
    }


def step_work(flops: dict[str, float]) -> float:
    """A training step's GFLOPs: the counted forward + backward, capped at 3x forward (see the module
    docstring: the counter overcounts the backward of grouped convolutions)."""
    return min(flops["step_gflops_counted"], flops["step_gflops_3x_forward"])


def measure_steps(args: Any, threads: int) -> dict[str, dict[str, float]]:
    """Median (wall, CPU) ms per bare training step of every encoder at ``threads``, interleaved."""
    harness.set_threads(threads)
    loader = DataLoader(_SameBatch(make_batch(args.batch, args.history, args.height, args.width),
                                   args.steps), batch_size=None)  # fmt: skip
    modules = {}
    for encoder in args.encoders:
        torch.manual_seed(0)
        modules[encoder] = MTLfDModule(
            model_config(encoder, args.history, args.feature_dim), {"type": "full"}
        )
    calls = {
        e: (lambda _, m=m: hand_round(m, loader, args.steps, args.warmup, "32-true"))
        for e, m in modules.items()
    }
    timed = harness.interleaved(calls, args.rounds, alternate=True)
    return {
        e: {"wall_ms": statistics.median(w for w, _ in t.outputs) * 1e3,
            "cpu_ms": statistics.median(c for _, c in t.outputs) * 1e3}
        for e, t in timed.items()
    }  # fmt: skip


def analyse(args: Any) -> dict[str, Any]:
    """Every measurement of the module docstring, as one JSON-ready payload."""
    flops = {e: count_flops(args, e) for e in args.encoders}
    limits, steps = [], []
    for threads in args.threads:
        rows = measure_kernels(args, threads)
        limits += rows
        gemm = next(r["gflop_s"] for r in rows if r["kernel"] == "gemm square")
        conv = max(r["gflop_s"] for r in rows if r["kernel"].startswith("conv"))
        for encoder, t in measure_steps(args, threads).items():
            work = step_work(flops[encoder])
            achieved = work / t["wall_ms"] * 1e3
            steps.append({
                "encoder": encoder, "threads": threads, **t, "samples_per_s": args.batch / t["wall_ms"] * 1e3,
                "gflop_s": achieved, "gflop_per_cpu_s": work / t["cpu_ms"] * 1e3,
                "fraction_of_gemm": achieved / gemm, "fraction_of_best_conv": achieved / conv,
            })  # fmt: skip
    meta = harness.machine(
        torch=torch.__version__,
        mkldnn=torch.backends.mkldnn.is_available(),
        batch=args.batch,
        frames=f"{args.history}x{args.height}x{args.width}",
        feature_dim=args.feature_dim,
        recipe_encoder=args.recipe_encoder,
        steps=args.steps,
        warmup=args.warmup,
        rounds=args.rounds,
        repeats=args.repeats,
    )
    return {"meta": meta, "limits": limits, "flops": list(flops.values()), "steps": steps}


def render(payload: dict[str, Any]) -> list[str]:
    """The markdown: the limits, the FLOPs per encoder, the achieved step rate against the limits."""
    meta = payload["meta"]
    lines = [
        f"Roofline, fp32, torch {meta['torch']} ({meta['machine']}, {meta['cores']} cores, 1-min load "
        f"{meta['load_average_1min']} at the end: a shared machine, so wall-time rates are lower bounds).",
        "",
        f"Limits: median of {meta['repeats']} interleaved calls; recipe layers = {meta['recipe_encoder']} on "
        f"batch {meta['batch']} x {meta['frames']} frames.",
        "",
    ]
    lines += harness.table(
        ("kernel", "shape", "threads", "GFLOP/call", "ms (wall)", "GFLOP/s", "GFLOP per CPU-s"),
        [(r["kernel"], r["shape"], r["threads"], f"{r['gflops'] / 1e9:.3f}", f"{r['wall_ms']:.2f}",
          f"{r['gflop_s']:.1f}", f"{r['gflop_per_cpu_s']:.1f}") for r in payload["limits"]],
        ("---", "---", "---:", "---:", "---:", "---:", "---:"),
    )  # fmt: skip
    lines += [
        "",
        "FLOPs (FlopCounterMode: convolutions and matrix products) per sample, forward, and per training "
        f"step of batch {meta['batch']} (counted forward + backward, and 3x forward).",
        "",
    ]
    lines += harness.table(
        ("encoder", "params (M)", "encoder MFLOP/sample", "network MFLOP/sample", "step GFLOP counted",
         "step GFLOP 3x fwd"),
        [(r["encoder"], f"{r['params_m']:.2f}", f"{r['encoder_mflops_per_sample']:.1f}",
          f"{r['network_mflops_per_sample']:.1f}", f"{r['step_gflops_counted']:.2f}",
          f"{r['step_gflops_3x_forward']:.2f}") for r in payload["flops"]],
        ("---", "---:", "---:", "---:", "---:", "---:"),
    )  # fmt: skip
    lines += [
        "",
        "Bare training step (forward, loss, backward, Adam; no data path), median of "
        f"{meta['rounds']} interleaved rounds of {meta['steps'] - meta['warmup']} steps; achieved = "
        "step FLOPs (counted, capped at 3x forward: the counter overcounts grouped-conv backward) / "
        "wall time, as a fraction of the same thread count's square GEMM and best "
        "recipe conv.",
        "",
    ]
    lines += harness.table(
        ("encoder", "threads", "ms/step (wall)", "ms/step (CPU)", "samples/s", "GFLOP/s", "GFLOP per CPU-s",
         "of GEMM", "of best conv"),
        [(r["encoder"], r["threads"], f"{r['wall_ms']:.1f}", f"{r['cpu_ms']:.1f}",
          f"{r['samples_per_s']:.0f}", f"{r['gflop_s']:.1f}", f"{r['gflop_per_cpu_s']:.1f}",
          f"{r['fraction_of_gemm']:.2f}", f"{r['fraction_of_best_conv']:.2f}") for r in payload["steps"]],
        ("---", "---:", "---:", "---:", "---:", "---:", "---:", "---:", "---:"),
    )  # fmt: skip
    return lines


def main() -> None:
    parser = harness.parser(__doc__, threads=False)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts")
    parser.add_argument("--encoders", nargs="+", default=None, help="default: every registered encoder")
    parser.add_argument("--recipe-encoder", default="small_cnn", help="whose conv layers set the limit")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--history", type=int, default=6)
    parser.add_argument("--height", type=int, default=72)
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--feature-dim", type=int, default=256)
    parser.add_argument("--gemm", type=int, default=1024, help="square GEMM size N")
    parser.add_argument("--repeats", type=int, default=10, help="timed calls per kernel")
    parser.add_argument("--steps", type=int, default=8, help="steps per round, warm-up included")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--name", default="roofline", help="results file stem (default: %(default)s)")
    args = parser.parse_args()
    load_components()
    args.encoders = args.encoders or ENCODERS.names()
    unknown = sorted({*args.encoders, args.recipe_encoder} - set(ENCODERS.names()))
    if unknown:
        parser.error(f"unknown encoder {unknown[0]!r}; valid: {', '.join(ENCODERS.names())}")
    if args.steps <= args.warmup:
        parser.error(f"--steps ({args.steps}) must exceed --warmup ({args.warmup})")
    payload = analyse(args)
    harness.write(args.out, args.name, payload, render(payload))


if __name__ == "__main__":
    main()
