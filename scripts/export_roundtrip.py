"""The export round trip: a checkpoint -> ONNX and TorchScript -> the same closed-loop scores.

1. ``mtlfd-export`` the checkpoint in both formats;
2. parity on recorded windows (``--data``, a dataset the checkpoint's camera recorded): the largest
   difference of every output between each artifact and the checkpoint's network;
3. ``mtlfd-evaluate`` the checkpoint and both exports on the same suite and seeds (the public
   command line, in subprocesses) and compare the episodes one by one.

    python scripts/export_roundtrip.py \\
        --checkpoint outputs/quickstart/dagger/iter_2/train/checkpoints/last.ckpt \\
        --data outputs/quickstart/data --out outputs/export_roundtrip

Writes ``<out>/roundtrip.md`` (+ ``.json``) and prints it; exits 1 when an export ends an episode
differently (another end reason or success) from the checkpoint.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ("onnx", "torchscript")
#: Scores compared between the checkpoint and each export (per episode and in the aggregate).
SCORES = ("success", "route_completion", "driving_score")


def parity(checkpoint: Path, exports: dict[str, Path], data: Path, windows: int = 64) -> dict[str, dict]:
    """Max |artifact - checkpoint| of every output on ``windows`` recorded windows of ``data``."""
    from mtlfd.data.windows import load_windows
    from mtlfd.deploy.export import flat_outputs
    from mtlfd.deploy.runtime import ExportedModel
    from mtlfd.eval.policy import Policy

    net = Policy.from_checkpoint(checkpoint).net
    train, _, _ = load_windows(str(data), net.history, 0.0, 4.0)
    batch = train.__getitems__(np.linspace(0, len(train) - 1, windows).astype(int).tolist())
    frames, speed, command = batch["frames"], batch["speed"], batch["command"]
    with torch.no_grad():
        out = net(frames.permute(0, 1, 4, 2, 3).float() / 255, speed, command)
    expected = {k: v.numpy() for k, v in flat_outputs(out).items()}
    result = {}
    for fmt, folder in exports.items():
        got = ExportedModel(folder).run(frames.numpy(), speed.numpy(), command.numpy())
        result[fmt] = {k: float(np.abs(got[k] - v).max()) for k, v in expected.items()}
    return result


def evaluate(policy_arg: str, suite: str, workers: int, run_dir: Path) -> dict:
    """``mtlfd-evaluate <policy_arg> suite=<suite>`` in a subprocess; returns its closed_loop.json."""
    args = [sys.executable, "-m", "mtlfd.cli.evaluate", policy_arg, f"suite={suite}", f"workers={workers}",
            "progress=false", f"hydra.run.dir={run_dir}"]  # fmt: skip
    print("[roundtrip]", " ".join(args), flush=True)
    subprocess.run(args, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return json.loads((run_dir / "closed_loop.json").read_text())


def summarize(checkpoint: Path, suite: str, match: dict, runs: dict[str, dict]) -> tuple[str, bool]:
    """The markdown report, and whether every export ended every episode as the checkpoint did.

    Closed loop amplifies float-level differences (a pixel that flips at a boundary changes the
    next input), so distances may differ by centimetres; the end reasons and successes must not.
    """
    reference = runs["checkpoint"]["episodes"]
    lines = [f"Export round trip of `{checkpoint}` on suite `{suite}` (same seeds).", ""]
    if match:
        lines += ["Parity on recorded windows (max |artifact - checkpoint|):", "",
                  "| format | controls | largest other output |", "|---|---|---|"]  # fmt: skip
        for fmt, diffs in match.items():
            other = max((v, k) for k, v in diffs.items() if k != "controls")
            lines.append(f"| {fmt} | {diffs['controls']:.1e} | {other[0]:.1e} ({other[1]}) |")
        lines.append("")
    lines += ["| policy | episodes | success | route completion | driving score | same end reason and "
              "success, every episode | max per-episode score diff | max distance diff (m) |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    same = True
    for name, run in runs.items():
        pairs = list(zip(run["episodes"], reference, strict=True))
        ends = all(a["end_reason"] == b["end_reason"] and a["success"] == b["success"] for a, b in pairs)
        score = max(abs(float(a[k]) - float(b[k])) for a, b in pairs for k in SCORES)
        distance = max(abs(float(a["distance_m"]) - float(b["distance_m"])) for a, b in pairs)
        same = same and ends
        total = run["aggregate"][-1]
        means = " | ".join(f"{total[k]['mean']:.3f}" for k in SCORES)
        lines.append(f"| {name} | {len(pairs)} | {means} | {ends} | {score:.1e} | {distance:.3f} |")
    return "\n".join(lines) + "\n", same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--data", type=Path, help="a dataset recorded with the checkpoint's camera")
    parser.add_argument("--out", type=Path, default=Path("outputs/export_roundtrip"))
    parser.add_argument("--suite", default="tiny")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    from mtlfd.deploy.export import export_checkpoint
    from mtlfd.plugins import load_builtins, load_plugins

    load_builtins("models")
    load_plugins()
    exports = {fmt: export_checkpoint(args.checkpoint, args.out / fmt, fmt).parent for fmt in FORMATS}
    match = parity(args.checkpoint, exports, args.data) if args.data else {}
    runs = {"checkpoint": evaluate(f"checkpoint={args.checkpoint}", args.suite, args.workers,
                                   args.out / "eval_checkpoint")}  # fmt: skip
    for fmt, folder in exports.items():
        runs[fmt] = evaluate(f"export={folder}", args.suite, args.workers, args.out / f"eval_{fmt}")
    text, same = summarize(args.checkpoint, args.suite, match, runs)
    (args.out / "roundtrip.md").write_text(text)
    (args.out / "roundtrip.json").write_text(json.dumps({"parity": match, "runs": runs}, indent=2))
    print(text)
    if not same:
        raise SystemExit("[roundtrip] an export ended an episode differently from its checkpoint")


if __name__ == "__main__":
    main()
