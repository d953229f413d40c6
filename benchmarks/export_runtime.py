"""Exported policies on onnxruntime vs the checkpoint on torch eager: the policy step at batch 1.

For each encoder and camera size a randomly initialised checkpoint (attention fusion, 6 frames) is
exported with ``mtlfd-export``'s code, then ``Policy.act(obs)`` is timed on the same observations for:

* torch eager fp32 (``Policy.from_checkpoint``) and torch bf16 autocast (its reduced precision on CPU);
* onnxruntime fp32 (``Policy.from_export``) and onnxruntime int8 (static QDQ quantisation of the
  same graph, calibrated on 16 random windows — onnxruntime's reduced precision on CPU; its fp16
  kernels are GPU-only). The int8 control difference is indicative only: a random network
  calibrated on random frames is not a trained one on recorded windows.

Calls are interleaved so every runtime sees the same machine load; the max control difference
against torch fp32 over the timed steps is reported with each row.

    .venv/bin/python benchmarks/export_runtime.py                          # 128x72 (CPU recipe) + 320x180
    .venv/bin/python benchmarks/export_runtime.py --encoders small_cnn --sizes 128x72 --repeats 50

Writes ``export_runtime_cpu.json`` and ``.md`` into ``--out`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
from pathlib import Path

import harness
import numpy as np
import torch

from mtlfd.deploy.export import export_checkpoint
from mtlfd.eval.policy import Policy
from mtlfd.models import build_network
from mtlfd.plugins import load_builtins

RUNTIMES = ("torch fp32", "torch bf16", "onnxruntime fp32", "onnxruntime int8")


def write_checkpoint(path: Path, encoder: str, height: int, width: int, history: int = 6) -> Path:
    """A weights-only checkpoint of a random network, laid out like the ones training writes."""
    torch.manual_seed(0)
    model = {"history": history, "encoder": {"type": encoder}, "fusion": {"type": "attention"}}
    net = build_network(model)
    spec = {"history": history, "height": height, "width": width, "camera": {"fov_deg": 100.0}}
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {"model": model, "data_spec": spec}}, path)
    return path


def quantized_copy(export_dir: Path, out_dir: Path, windows: list[dict[str, np.ndarray]]) -> Path:
    """The export with its graph replaced by onnxruntime's static int8 quantisation of it.

    QDQ format, per-channel int8 weights, uint8 activations whose ranges are calibrated on
    ``windows`` (graph input feeds). Static int8 runs onnxruntime's integer convolution kernels;
    dynamic quantisation (int8 weights, activations quantised on the fly) was measured 1.3-4.4 x
    *slower* than onnxruntime fp32 here, so it is not the reduced precision to compare.
    """
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Windows(CalibrationDataReader):
        def __init__(self) -> None:
            self.items = iter(windows)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.items, None)

    shutil.copytree(export_dir, out_dir, dirs_exist_ok=True)
    prepared = out_dir / "prepared.onnx"
    quant_pre_process(str(export_dir / "policy.onnx"), str(prepared))
    quantize_static(
        str(prepared), str(out_dir / "policy.onnx"), Windows(), quant_format=QuantFormat.QDQ,
        per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
    )  # fmt: skip
    prepared.unlink()
    return out_dir


def measure(encoder: str, height: int, width: int, args: argparse.Namespace, work: Path) -> list[dict]:
    """Median CPU and wall ms of a policy step for every runtime, and the max |controls - torch fp32|."""
    ckpt = write_checkpoint(work / f"{encoder}_{width}.ckpt", encoder, height, width)
    with harness.Stopwatch() as watch:
        onnx_dir = export_checkpoint(ckpt, work / f"{encoder}_{width}_onnx", "onnx").parent
    export_s = watch.wall_ms / 1e3
    rng = np.random.default_rng(0)
    steps = [
        {"rgb": rng.integers(0, 256, (height, width, 3), np.uint8), "speed": [6.0], "command": i % 4}
        for i in range(args.warmup + args.repeats)
    ]
    calibration = [
        {"frames": rng.integers(0, 256, (1, 6, height, width, 3), np.uint8),
         "speed": np.array([6.0], np.float32), "command": np.array([i % 4], np.int64)}
        for i in range(16)
    ]  # fmt: skip
    int8_dir = quantized_copy(onnx_dir, work / f"{encoder}_{width}_int8", calibration)
    policies = {
        "torch fp32": Policy.from_checkpoint(ckpt),
        "torch bf16": Policy.from_checkpoint(ckpt, precision="bf16"),
        "onnxruntime fp32": Policy.from_export(onnx_dir),
        "onnxruntime int8": Policy.from_export(int8_dir),
    }
    # interleaved: every runtime sees the same load; round i steps every policy with observation i
    calls = {name: (lambda i, policy=policy: policy.act(steps[i])) for name, policy in policies.items()}
    timed = harness.interleaved(calls, args.repeats, args.warmup)
    eager = timed["torch fp32"]
    eager_cpu, eager_wall = eager.median_cpu_ms, eager.median_wall_ms
    rows = []
    for name in policies:
        cpu_ms, wall_ms = timed[name].median_cpu_ms, timed[name].median_wall_ms
        diff = float(np.abs(np.stack(timed[name].outputs) - np.stack(eager.outputs)).max())
        rows.append(
            {"encoder": encoder, "size": f"{width}x{height}", "runtime": name, "cpu_ms": cpu_ms,
             "wall_ms": wall_ms, "vs_eager_cpu": cpu_ms / eager_cpu, "vs_eager_wall": wall_ms / eager_wall,
             "max_control_diff": diff, "export_s": export_s}
        )  # fmt: skip
        print(json.dumps(rows[-1]))
    return rows


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--encoders", nargs="+", default=["small_cnn", "resnet18", "resnet50"])
    parser.add_argument("--sizes", nargs="+", default=["128x72", "320x180"], help="WIDTHxHEIGHT")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    args = parser.parse_args()
    harness.set_threads(args.threads)
    load_builtins("models")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for encoder in args.encoders:
            for size in args.sizes:
                width, height = (int(v) for v in size.split("x"))
                rows += measure(encoder, height, width, args, Path(tmp))
    import onnxruntime

    meta = harness.machine(
        device=platform.processor() or platform.machine(),
        threads=args.threads,
        torch=torch.__version__,
        onnxruntime=onnxruntime.__version__,
        repeats=args.repeats,
    )
    lines = [
        f"Policy step (`Policy.act`, batch 1, 6 frames, attention fusion), {meta['device']}, "
        f"{args.threads} thread(s), median of {args.repeats} interleaved steps; torch "
        f"{meta['torch']}, onnxruntime {meta['onnxruntime']}. CPU = process CPU time (robust to the "
        "other jobs on a shared machine), wall = elapsed; x eager = the ratio to torch fp32.",
        "",
    ]
    header = ("encoder", "camera", "runtime", "CPU ms", "x eager CPU", "wall ms", "x eager wall",
              "max control diff")  # fmt: skip
    lines += harness.table(
        header,
        [
            (r["encoder"], r["size"], r["runtime"],
             *(f"{r[k]:.2f}" for k in ("cpu_ms", "vs_eager_cpu", "wall_ms", "vs_eager_wall")),
             f"{r['max_control_diff']:.1e}")
            for r in rows
        ],
    )  # fmt: skip
    harness.write(args.out, "export_runtime_cpu", {"meta": meta, "rows": rows}, lines)


if __name__ == "__main__":
    main()
