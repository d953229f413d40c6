"""How well DAgger policies fit the expert's braking, on their own aggregate and on other runs'.

A closed-loop failure can be a failure to fit (the network never learned to brake in these states)
or a failure to generalise (it learned them, but not for states it has not seen). This scores every
policy on the frames of every run's aggregate: the diagonal of the table is a policy on data it was
trained on, the rest is the same kind of data (another training seed's rollouts of the same recipe)
that it has not seen. Per pair and per frame group it reports the expert's mean brake, the policy's
mean brake, and the share of frames where the policy brakes above 0.5:

* ``hard_brake``: the expert brakes at >= 0.9 (the frames before a collision, or a stop);
* ``no_brake``: the expert does not brake (brake <= 0.1, the complement of the ``brake`` event of
  :mod:`mtlfd.data.sampling`), where braking above 0.5 is a false alarm.

``--from-iteration K`` keeps only DAgger rollout frames of iterations >= K (the on-policy states of
the later iterations); without it every frame counts, demonstrations included. Frames are sampled,
up to ``--windows`` per group, with a fixed seed.

    .venv/bin/python benchmarks/control_fit.py --runs /tmp/ds4/run /tmp/ds5/run /tmp/ds6/run \\
        --from-iteration 3

Each run folder is an ``mtlfd-dagger`` run (``policy.ckpt`` and ``data/``). Writes
``benchmarks/results/control_fit.json`` and ``.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtlfd.dagger.collect import rollout_attrs
from mtlfd.data.datamodule import frames_to_float
from mtlfd.data.store import DemoStore
from mtlfd.data.windows import load_windows
from mtlfd.eval.policy import Policy
from mtlfd.names import BRAKE, CONTROLS

RESULTS = Path(__file__).parent / "results"
#: Frame groups by the expert's (clean) brake label.
GROUPS: dict[str, Any] = {"hard_brake": lambda b: b >= 0.9, "no_brake": lambda b: b <= 0.1}


def rollout_mask(store: DemoStore, episode_index: np.ndarray, from_iteration: int | None) -> np.ndarray:
    """Per-frame bool from the frames' episode indices: every frame is kept, or with
    ``from_iteration`` only those of DAgger rollouts of iterations >= K."""
    if from_iteration is None:
        return np.ones(len(episode_index), bool)
    return np.isin(episode_index, list(rollout_attrs(store, from_iteration)))


def group_windows(
    data: Path, history: int, from_iteration: int | None, windows: int, seed: int
) -> tuple[Any, dict[str, np.ndarray]]:
    """The dataset's windows and, per group, up to ``windows`` sampled window indices."""
    dataset, _, store = load_windows(str(data), history, 0.0, memory_budget_gb=16.0)
    kept = rollout_mask(store, dataset.ids["episode_index"][dataset.ends], from_iteration)
    brake = dataset.labels["controls"][dataset.ends, BRAKE]
    rng = np.random.default_rng(seed)
    groups = {}
    for name, rule in GROUPS.items():
        candidates = np.flatnonzero(rule(brake) & kept)
        groups[name] = np.sort(rng.choice(candidates, min(windows, len(candidates)), replace=False))
    return dataset, groups


@torch.inference_mode()
def predict(policy: Policy, dataset: Any, indices: np.ndarray, batch: int = 64) -> np.ndarray:
    """(N, 3) controls the policy's network predicts for the windows ``indices``."""
    out = []
    for start in range(0, len(indices), batch):
        items = dataset.__getitems__([int(i) for i in indices[start : start + batch]])
        frames = frames_to_float(items["frames"])
        out.append(policy.net(frames, items["speed"], items["command"])["controls"].float().numpy())
    return np.concatenate(out) if out else np.zeros((0, len(CONTROLS)), np.float32)


def fit_row(policy: Policy, dataset: Any, groups: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Per group: frames, the expert's and the policy's mean brake, the share braking above 0.5."""
    row: dict[str, Any] = {}
    for name, indices in groups.items():
        predicted = predict(policy, dataset, indices)[:, BRAKE]
        expert = dataset.labels["controls"][dataset.ends[indices], BRAKE]
        row[name] = {
            "frames": len(indices),
            "expert_brake": float(expert.mean()) if len(indices) else None,
            "policy_brake": float(predicted.mean()) if len(indices) else None,
            "policy_brakes_above_half": float((predicted > 0.5).mean()) if len(indices) else None,
        }
    return row


def markdown(results: Sequence[Mapping[str, Any]], args: argparse.Namespace) -> str:
    """The table: one row per (policy, data) pair, own data first."""
    scope = "every frame"
    if args.from_iteration is not None:
        scope = f"rollouts of iterations >= {args.from_iteration}"
    lines = [
        f"# Brake fit of DAgger policies ({scope}, up to {args.windows} frames per group)",
        "",
        "| policy | data | own data | hard brake: expert / policy mean | hard brake: policy > 0.5 "
        "| no brake: policy > 0.5 |",
        "|---|---|---|---|---|---|",
    ]
    for r in sorted(results, key=lambda r: (not r["own"], r["policy"], r["data"])):
        hard, none = r["fit"]["hard_brake"], r["fit"]["no_brake"]
        lines.append(
            f"| {r['policy']} | {r['data']} | {'yes' if r['own'] else 'no'} "
            f"| {hard['expert_brake']:.2f} / {hard['policy_brake']:.2f} "
            f"| {hard['policy_brakes_above_half']:.2f} ({hard['frames']}) "
            f"| {none['policy_brakes_above_half']:.3f} ({none['frames']}) |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Scores every run's policy on every run's aggregate and writes the JSON and markdown."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", type=Path, required=True, help="mtlfd-dagger run folders")
    parser.add_argument("--from-iteration", type=int, default=None)
    parser.add_argument("--windows", type=int, default=512, help="frames sampled per group")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS / "control_fit")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for run in args.runs:
        for needed in (run / "policy.ckpt", run / "data"):
            if not needed.exists():
                parser.error(f"{needed} does not exist; --runs takes finished mtlfd-dagger run folders")
    policies = {run: Policy.from_checkpoint(run / "policy.ckpt") for run in args.runs}
    results = []
    history = next(iter(policies.values())).history
    if any(policy.history != history for policy in policies.values()):
        parser.error("the runs' policies take different frame histories; compare runs of one recipe")
    for data_run in args.runs:
        dataset, groups = group_windows(
            data_run / "data", history, args.from_iteration, args.windows, args.seed
        )
        for policy_run, policy in policies.items():
            results.append({
                "policy": str(policy_run), "data": str(data_run), "own": policy_run == data_run,
                "fit": fit_row(policy, dataset, groups),
            })  # fmt: skip
        del dataset
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"args": {k: str(v) for k, v in vars(args).items()}, "results": results}
    args.out.with_suffix(".json").write_text(json.dumps(payload, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(results, args))
    print(markdown(results, args))


if __name__ == "__main__":
    main()
