"""Does a policy's control path read its auxiliary predictions? An offline intervention test.

The paper's title claim is that the auxiliary tasks *guide* the controls. Closed loop
(``mtlfd-evaluate intervention=gt|shuffle|zero``) that is tested by driving; this is its cheap
offline form. For each DAgger run's policy, on sampled windows of another run's aggregate (frames
neither the policy nor its training saw), the network runs once per intervention
(:func:`mtlfd.eval.intervention.aux_override`: ``none`` = its own predictions, ``gt`` = the labels,
``shuffle`` = the labels of another sampled window, of any group, ``zero``) and the script reports,
per frame group:

* the share of frames where the policy brakes above 0.5 (the groups of
  ``experiments/stop_go_labels/probe.py``: braking while moving, holding and going while standing,
  no brake while moving);
* the mean |brake - the brake with its own predictions|, and the control MSE against the expert.

A control path that ignores the predictions (``model.control_input=features``, the paper's
diagram) gives the same controls under every mode; one that is guided brakes more often where the
expert brakes when fed the labels, and less correctly when fed another window's.

    .venv/bin/python experiments/guided_control/offline.py --runs outputs/pA outputs/pB \\
        --data outputs/pA/data --from-iteration 3 --windows 400

Each run folder is an ``mtlfd-dagger`` run (``policy.ckpt``); ``--data`` is the aggregate the windows
come from. Writes ``experiments/guided_control/results/offline.json`` and ``.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "stop_go_labels"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "traffic_cell"))
from control_fit import rollout_mask
from probe import GROUPS

from mtlfd.data.datamodule import frames_to_float
from mtlfd.data.windows import load_windows
from mtlfd.eval.intervention import INTERVENTIONS, aux_override
from mtlfd.eval.policy import Policy
from mtlfd.names import BRAKE

RESULTS = Path(__file__).parent / "results"


def sample_groups(dataset: Any, kept: np.ndarray, windows: int, seed: int) -> dict[str, np.ndarray]:
    """Up to ``windows`` sampled window indices per frame group (by the last frame's labels), among
    the windows ``kept``."""
    brake = dataset.labels["controls"][dataset.ends, BRAKE]
    speed = dataset.labels["speed"][dataset.ends]
    rng = np.random.default_rng(seed)
    groups = {}
    for name, rule in GROUPS.items():
        candidates = np.flatnonzero(rule(brake, speed) & kept)
        groups[name] = np.sort(rng.choice(candidates, min(windows, len(candidates)), replace=False))
    return groups


@torch.inference_mode()
def controls_under(
    policy: Policy, dataset: Any, indices: np.ndarray, seed: int, batch: int = 64
) -> dict[str, np.ndarray]:
    """Mode -> (N, 3) controls of the policy's network on windows ``indices`` under each intervention."""
    generator = torch.Generator().manual_seed(seed)
    out: dict[str, list[np.ndarray]] = {mode: [] for mode in INTERVENTIONS}
    for start in range(0, len(indices), batch):
        items = dataset.__getitems__([int(i) for i in indices[start : start + batch]])
        frames = frames_to_float(items["frames"])
        for mode in INTERVENTIONS:
            override = aux_override(items, mode, generator)
            result = policy.net(frames, items["speed"], items["command"], aux_override=override)
            out[mode].append(result["controls"].float().numpy())
    return {
        mode: np.concatenate(parts) if parts else np.zeros((0, 3), np.float32) for mode, parts in out.items()
    }


def group_row(controls: Mapping[str, np.ndarray], expert: np.ndarray) -> dict[str, Any]:
    """Per mode: the share braking above 0.5, mean |brake change| from ``none``, control MSE."""
    own = controls["none"][:, BRAKE]
    return {
        mode: {
            "brakes_above_half": float((c[:, BRAKE] > 0.5).mean()) if len(c) else None,
            "brake_change": float(np.abs(c[:, BRAKE] - own).mean()) if len(c) else None,
            "control_mse": float(((c - expert) ** 2).mean()) if len(c) else None,
        }
        for mode, c in controls.items()
    }


def run(
    runs: Sequence[Path], data: Path, windows: int, seed: int, from_iteration: int | None = None
) -> dict[str, Any]:
    """Every run's policy on the same sampled windows of ``data`` (with ``from_iteration``, only of its
    DAgger rollouts of iterations >= K), under every intervention."""
    policies = {run: Policy.from_checkpoint(run / "policy.ckpt") for run in runs}
    history = next(iter(policies.values())).history
    dataset, _, demos = load_windows(str(data), history, 0.0, memory_budget_gb=16.0)
    kept = rollout_mask(demos, dataset.ids["episode_index"][dataset.ends], from_iteration)
    groups = sample_groups(dataset, kept, windows, seed)
    # one pass over all groups' windows in a random order, so that a batch (whose rows ``shuffle``
    # deranges) mixes the groups: within one group the shuffled labels would describe alike scenes
    pooled = np.concatenate(list(groups.values()))
    order = np.random.default_rng(seed).permutation(len(pooled))
    bounds = np.cumsum([0, *(len(indices) for indices in groups.values())])
    rows = []
    for run_dir, policy in policies.items():
        mixed = controls_under(policy, dataset, pooled[order], seed)
        controls = {mode: np.empty_like(values) for mode, values in mixed.items()}
        for mode, values in mixed.items():
            controls[mode][order] = values
        row: dict[str, Any] = {"run": str(run_dir), "control_input": policy.model_cfg.get("control_input")}
        for (name, indices), start, end in zip(groups.items(), bounds[:-1], bounds[1:], strict=True):
            expert = dataset.labels["controls"][dataset.ends[indices]]
            own = {mode: values[start:end] for mode, values in controls.items()}
            row[name] = {"frames": len(indices), **group_row(own, expert)}
        rows.append(row)
    return {
        "data": str(data),
        "from_iteration": from_iteration,
        "windows": windows,
        "seed": seed,
        "rows": rows,
    }


def _source(from_iteration: int | None) -> str:
    """Which frames the windows come from, in words."""
    return "every frame" if from_iteration is None else f"DAgger rollouts of iterations >= {from_iteration}"


def markdown(results: Mapping[str, Any]) -> str:
    """Per run and frame group: the share braking above 0.5 under each mode, and the brake change."""
    lines = [
        f"Windows of `{results['data']}` ({_source(results['from_iteration'])}; up to "
        f"{results['windows']} per group, seed {results['seed']}). "
        "Each cell: share of frames braking above 0.5 under `none` / `gt` / `shuffle` / `zero`; "
        "then the mean |brake change| from `none` under `gt` and `shuffle`.",
        "",
        "| run | control_input | group | frames | brake > 0.5: none / gt / shuffle / zero "
        "| brake change: gt / shuffle |",
        "|---|---|---|---|---|---|",
    ]
    for row in results["rows"]:
        for name in GROUPS:
            g = row[name]
            shares = " / ".join(f"{g[m]['brakes_above_half']:.2f}" for m in INTERVENTIONS)
            change = f"{g['gt']['brake_change']:.3f} / {g['shuffle']['brake_change']:.3f}"
            run_name = Path(row["run"]).name
            lines.append(
                f"| {run_name} | {row['control_input']} | {name} | {g['frames']} | {shares} | {change} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Runs the interventions and writes the JSON and markdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, required=True, help="mtlfd-dagger run folders")
    parser.add_argument("--data", type=Path, required=True, help="the aggregate to sample windows from")
    parser.add_argument("--from-iteration", type=int, default=None, help="only rollouts of iterations >= K")
    parser.add_argument("--windows", type=int, default=400, help="windows sampled per frame group")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS / "offline")
    args = parser.parse_args()
    for run_dir in args.runs:
        if not (run_dir / "policy.ckpt").is_file():
            parser.error(f"{run_dir / 'policy.ckpt'} does not exist; --runs takes finished mtlfd-dagger runs")
    torch.set_num_threads(args.threads)
    results = run(args.runs, args.data, args.windows, args.seed, args.from_iteration)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
