"""Policy step latency at batch 1 vs the bare network forward on the same input.

A closed-loop step is ``Policy.act(obs)``: push the uint8 camera frame into the history buffer, stack
the window, convert to float, run the network, copy the controls out. This measures that against
``net(frames, speed, command)`` on the already-prepared window, so the difference is the policy's own
overhead. Encoders: small_cnn and resnet50; precisions fp32 and bf16 (autocast); one thread by default.

    .venv/bin/python benchmarks/policy_latency.py                # 320x180, as the paper
    .venv/bin/python benchmarks/policy_latency.py --device cuda --threads 4

Writes ``policy_latency_<device>.json`` and ``.md`` into ``--out`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import json
import platform

import harness
import numpy as np
import torch

from mtlfd.eval.policy import Policy
from mtlfd.models import build_network
from mtlfd.plugins import load_builtins


def measure(encoder: str, precision: str, args: argparse.Namespace) -> dict[str, object]:
    """Median / p90 ms of a policy step and of the bare forward for one encoder and precision."""
    torch.manual_seed(0)
    cfg = {"history": args.history, "encoder": {"type": encoder}, "fusion": {"type": "attention"}}
    net = build_network(cfg)
    spec = {"history": args.history, "height": args.height, "width": args.width}
    policy = Policy(net, spec, name=encoder, device=args.device, precision=precision)
    rng = np.random.default_rng(0)
    frames_u8 = rng.integers(0, 255, (args.history, args.height, args.width, 3), dtype=np.uint8)
    obs = {"rgb": frames_u8[-1], "speed": np.array([6.0], np.float32), "command": 1}
    for frame in frames_u8:  # a full history, as mid-episode
        policy.act({**obs, "rgb": frame})
    window = torch.from_numpy(frames_u8).permute(0, 3, 1, 2).float().div(255).unsqueeze(0).to(args.device)
    speed = torch.tensor([6.0], device=args.device)
    command = torch.tensor([1], device=args.device)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32

    @torch.inference_mode()
    def bare() -> object:
        with torch.autocast(torch.device(args.device).type, dtype=dtype, enabled=precision == "bf16"):
            return net(window, speed, command)["controls"]

    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    calls = {"step": lambda _: policy.act(obs), "bare": lambda _: bare()}
    timings = harness.interleaved(calls, args.repeats, args.warmup, sync)
    step_ms, bare_ms = timings["step"].wall_ms, timings["bare"].wall_ms
    step, fwd = timings["step"].median_wall_ms, timings["bare"].median_wall_ms
    return {
        "encoder": encoder,
        "precision": precision,
        "policy_step_ms": step,
        "policy_step_p90_ms": float(np.percentile(step_ms, 90)),
        "forward_ms": fwd,
        "forward_p90_ms": float(np.percentile(bare_ms, 90)),
        "overhead_ms": step - fwd,
        "ratio": step / fwd,
        "policy_hz": 1e3 / step,
    }


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--encoders", nargs="+", default=["small_cnn", "resnet50"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    parser.add_argument("--height", type=int, default=180)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--history", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    harness.set_threads(args.threads)
    load_builtins("models")
    rows = []
    for encoder in args.encoders:
        for precision in args.precisions:
            row = measure(encoder, "bf16" if precision == "bf16" else "32", args)
            row["precision"] = precision
            rows.append(row)
            print(json.dumps(row))
    device = torch.cuda.get_device_name() if args.device.startswith("cuda") else platform.processor() or "cpu"
    meta = harness.machine(
        device=device,
        threads=args.threads,
        input=f"1 x {args.history} x 3 x {args.height} x {args.width}",
        torch=torch.__version__,
        repeats=args.repeats,
    )
    tag = "cuda" if args.device.startswith("cuda") else "cpu"
    lines = [
        f"Policy step vs bare forward, batch 1, {meta['input']}, {device}, {args.threads} thread(s), "
        f"median of {args.repeats} (ms).",
        "",
    ]
    header = ("encoder", "precision", "policy step", "bare forward", "overhead", "ratio", "policy Hz")
    lines += harness.table(
        header,
        [
            (r["encoder"], r["precision"], f"{r['policy_step_ms']:.2f}", f"{r['forward_ms']:.2f}",
             f"{r['overhead_ms']:+.2f}", f"{r['ratio']:.3f}", f"{r['policy_hz']:.1f}")
            for r in rows
        ],
    )  # fmt: skip
    harness.write(args.out, f"policy_latency_{tag}", {"meta": meta, "rows": rows}, lines)


if __name__ == "__main__":
    main()
