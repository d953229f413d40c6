"""Does a policy's steer lean on its auxiliary predictions? An offline intervention test of the steer.

For each policy, on windows sampled from an aggregate that none of them trained on, the network runs
under each intervention (``none`` = its own predictions, ``gt`` = the labels, ``shuffle`` = another
window's labels; :func:`mtlfd.eval.intervention.aux_override`) and the script reports the steer's
squared error against the expert, on all windows and on the turning ones (|expert steer| > 0.3), and
the mean |steer change| from ``none``. A steer path that improves much under ``gt`` was trained on
labels it does not get when it drives.

    python experiments/traffic_levers/steer_probe.py --policies A/policy.ckpt B/policy.ckpt \\
        --data C/data --windows 1500
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "guided_control"))
from offline import controls_under

from mtlfd.data.windows import load_windows
from mtlfd.eval.policy import Policy

STEER, TURNING = 0, 0.3


def steer_rows(controls: Mapping[str, Mapping[str, np.ndarray]], expert: np.ndarray) -> list[dict[str, Any]]:
    """Per policy and mode (``none``, ``gt``, ``shuffle``): the steer's squared error against the
    expert's ``expert`` (N,), on all windows and on the turning ones, and the mean |steer change|
    from ``none``. ``controls``: policy -> mode -> (N, 3) controls."""
    turning = np.abs(expert) > TURNING
    rows = []
    for name, modes in controls.items():
        own = modes["none"][:, STEER]
        for mode in ("none", "gt", "shuffle"):
            steer = modes[mode][:, STEER]
            error = (steer - expert) ** 2
            rows.append({"policy": name, "mode": mode, "steer_mse": float(error.mean()),
                         "steer_mse_turning": float(error[turning].mean()) if turning.any() else float("nan"),
                         "steer_change": float(np.abs(steer - own).mean())})  # fmt: skip
    return rows


def main() -> None:
    """Prints the markdown table and writes it with the JSON next to ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", nargs="+", type=Path, required=True, help="policy.ckpt files")
    parser.add_argument("--data", type=Path, required=True, help="an aggregate none of them trained on")
    parser.add_argument("--windows", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policies = {str(path): Policy.from_checkpoint(path) for path in args.policies}
    history = next(iter(policies.values())).history
    dataset, _, _ = load_windows(str(args.data), history, 0.0, memory_budget_gb=16.0)
    rng = np.random.default_rng(args.seed)
    indices = np.sort(rng.choice(len(dataset), min(args.windows, len(dataset)), replace=False))
    expert = dataset.labels["controls"][dataset.ends[indices], STEER]
    turning = np.abs(expert) > TURNING
    controls = {
        name: controls_under(policy, dataset, indices, args.seed) for name, policy in policies.items()
    }
    rows = steer_rows(controls, expert)
    lines = [
        f"Windows of `{args.data}`: {len(indices)} sampled (seed {args.seed}), {int(turning.sum())} turning "
        f"(|expert steer| > {TURNING}).",
        "",
        "| policy | mode | steer MSE | steer MSE, turning | mean steer change from own |",
        "|---|---|---:|---:|---:|",
        *(
            f"| {r['policy']} | {r['mode']} | {r['steer_mse']:.4f} | {r['steer_mse_turning']:.4f} | "
            f"{r['steer_change']:.4f} |"
            for r in rows
        ),
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps({"data": str(args.data), "rows": rows}, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
