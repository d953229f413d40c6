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

``--probe`` asks where a lost brake is lost, in perception or in control. Per run, a small MLP (the
*probe*) learns the expert's brake from the ground-truth affordances (values where present, the
presence mask), the speed and the command on ``--probe-frames`` frames of that run's aggregate. It is
then scored on the other runs' groups (frames neither it nor the run's policy trained on) with:

* ``ground truth``: the affordance labels, the probe's ceiling;
* ``predicted``: every affordance and presence as the run's policy predicts them from the frames;
* ``predicted <name>``: the labels, with only affordance ``<name>`` (value and presence) predicted.

An affordance whose prediction alone costs the probe most of its hard brakes is the perception the
policy lacks; a probe on predictions that brakes no more often than the control head says a control
head reading those predictions directly would not brake more often either.

    .venv/bin/python experiments/traffic_cell/control_fit.py --runs outputs/ds4/run outputs/ds5/run \\
        outputs/ds6/run --from-iteration 3 --probe

Each run folder is an ``mtlfd-dagger`` run (``policy.ckpt`` and ``data/``). Writes
``experiments/traffic_cell/results/control_fit.json`` and ``.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rollouts import rollout_attrs

from mtlfd.data.datamodule import frames_to_float
from mtlfd.data.store import DemoStore
from mtlfd.data.windows import load_labels, load_windows
from mtlfd.eval.policy import Policy
from mtlfd.names import AFFORDANCES, BRAKE, COMMANDS, CONTROLS, SPEED_CAP_MS, affordance_scales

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
def predict(policy: Policy, dataset: Any, indices: np.ndarray, batch: int = 64) -> dict[str, np.ndarray]:
    """What the policy's network predicts for the windows ``indices``: ``controls`` (N, 3),
    ``affordances`` (N, 13) normalised by ``names.affordance_scales()`` and ``presence`` (N, 13)
    probabilities (all 1 for a network without presence heads)."""
    parts: dict[str, list[np.ndarray]] = {"controls": [], "affordances": [], "presence": []}
    for start in range(0, len(indices), batch):
        items = dataset.__getitems__([int(i) for i in indices[start : start + batch]])
        out = policy.net(frames_to_float(items["frames"]), items["speed"], items["command"])
        parts["controls"].append(out["controls"].float().numpy())
        parts["affordances"].append(out["affordances"].float().numpy())
        logits = out.get("presence_logits")
        presence = torch.ones_like(out["affordances"]) if logits is None else torch.sigmoid(logits)
        parts["presence"].append(presence.float().numpy())
    widths = {"controls": len(CONTROLS), "affordances": len(AFFORDANCES), "presence": len(AFFORDANCES)}
    return {
        key: np.concatenate(chunks) if chunks else np.zeros((0, widths[key]), np.float32)
        for key, chunks in parts.items()
    }


def fit_row(
    dataset: Any, groups: Mapping[str, np.ndarray], predictions: Mapping[str, Mapping[str, np.ndarray]]
) -> dict[str, Any]:
    """Per group: frames, the expert's and the policy's mean brake, the share braking above 0.5
    (``predictions``: :func:`predict`'s output per group)."""
    row: dict[str, Any] = {}
    for name, indices in groups.items():
        predicted = predictions[name]["controls"][:, BRAKE]
        expert = dataset.labels["controls"][dataset.ends[indices], BRAKE]
        row[name] = {
            "frames": len(indices),
            "expert_brake": float(expert.mean()) if len(indices) else None,
            "policy_brake": float(predicted.mean()) if len(indices) else None,
            "policy_brakes_above_half": float((predicted > 0.5).mean()) if len(indices) else None,
        }
    return row


def probe_inputs(
    affordances: np.ndarray, presence: np.ndarray, speed: np.ndarray, command: np.ndarray
) -> np.ndarray:
    """(N, 30) probe inputs: normalised affordance values times presence, presence, speed / cap and
    the command one-hot (the affordance query of the network's control path, plus its measurements)."""
    one_hot = np.eye(len(COMMANDS), dtype=np.float32)[command]
    return np.concatenate(
        [affordances * presence, presence, speed[:, None] / SPEED_CAP_MS, one_hot], axis=1
    ).astype(np.float32)


def labelled_inputs(labels: Mapping[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
    """:func:`probe_inputs` from the ground-truth affordances and presence mask of frames ``rows``."""
    values = labels["affordances"][rows] / np.asarray(affordance_scales(), np.float32)
    mask = labels["affordance_mask"][rows].astype(np.float32)
    return probe_inputs(values, mask, labels["speed"][rows], labels["command"][rows])


def train_probe(data: Path, frames: int, seed: int) -> torch.nn.Module:
    """:func:`fit_probe` on ``frames`` frames sampled from the dataset at ``data`` (labels only)."""
    labels, starts, _ = load_labels(DemoStore(data))
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(int(starts[-1]), min(frames, int(starts[-1])), replace=False))
    return fit_probe(labelled_inputs(labels, rows), labels["controls"][rows, BRAKE], seed=seed)


#: The probe's losses on its sigmoid brake: ``mse`` (the control head's, whose gradient through a
#: saturated sigmoid vanishes, 2(p - y)p(1 - p)) and ``bce`` (soft-target cross-entropy on the logit,
#: gradient p - y: a missed hard brake at p = 0.02 pulls ~50x harder). Both are minimised by the
#: conditional mean, so they differ in how well the rare brakes are fitted, not in what is fitted.
PROBE_LOSSES = ("mse", "bce")


def fit_probe(
    inputs: np.ndarray, brake: np.ndarray, epochs: int = 300, seed: int = 0, loss: str = "mse"
) -> torch.nn.Module:
    """A 64-unit MLP regressing the brake in [0, 1] on ``inputs`` (``loss`` of :data:`PROBE_LOSSES`,
    Adam, batches of 256)."""
    if loss not in PROBE_LOSSES:
        raise ValueError(f"unknown probe loss {loss!r}; valid: {', '.join(PROBE_LOSSES)}")
    torch.manual_seed(seed)
    x, y = torch.from_numpy(inputs), torch.from_numpy(brake.astype(np.float32))
    probe = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 64), torch.nn.ReLU(), torch.nn.Linear(64, 1), torch.nn.Sigmoid()
    )
    optimizer = torch.optim.Adam(probe.parameters(), lr=3e-3, weight_decay=1e-4)
    for _ in range(epochs):
        for batch in torch.randperm(len(x)).split(256):
            if loss == "bce":
                logit = probe[:-1](x[batch]).squeeze(1)
                value = torch.nn.functional.binary_cross_entropy_with_logits(logit, y[batch])
            else:
                value = torch.nn.functional.mse_loss(probe(x[batch]).squeeze(1), y[batch])
            optimizer.zero_grad()
            value.backward()
            optimizer.step()
    return probe.eval()


def probe_variants(
    dataset: Any, indices: np.ndarray, predicted: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The probe's inputs on ``indices``: ``ground truth``, ``predicted`` and ``predicted <name>``
    (the labels with one affordance's value and presence replaced by the policy's)."""
    ends = dataset.ends[indices]
    truth = labelled_inputs(dataset.labels, ends)
    every = probe_inputs(
        predicted["affordances"], predicted["presence"],
        dataset.labels["speed"][ends], dataset.labels["command"][ends],
    )  # fmt: skip
    variants = {"ground truth": truth, "predicted": every}
    width = len(AFFORDANCES)
    for i, name in enumerate(AFFORDANCES):
        one = truth.copy()
        one[:, [i, width + i]] = every[:, [i, width + i]]
        variants[f"predicted {name}"] = one
    return variants


def perception(dataset: Any, indices: np.ndarray, predicted: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Per affordance on ``indices``: the share of frames where its object is there, the predicted
    presence's recall there (> 0.5), and the median absolute error of the value there (raw units)."""
    ends = dataset.ends[indices]
    truth = dataset.labels["affordances"][ends]
    mask = dataset.labels["affordance_mask"][ends].astype(bool)
    values = predicted["affordances"] * np.asarray(affordance_scales(), np.float32)
    rows = {}
    for i, name in enumerate(AFFORDANCES):
        there = mask[:, i]
        rows[name] = {
            "present": float(there.mean()) if len(there) else 0.0,
            "presence_recall": float((predicted["presence"][there, i] > 0.5).mean()) if there.any() else None,
            "median_abs_error": float(np.median(np.abs(values[there, i] - truth[there, i])))
            if there.any()
            else None,
        }
    return rows


@torch.no_grad()
def probe_row(
    probe: torch.nn.Module,
    dataset: Any,
    groups: Mapping[str, np.ndarray],
    predictions: Mapping[str, Mapping[str, np.ndarray]],
) -> dict[str, dict[str, Any]]:
    """Per group (``predictions``: :func:`predict`'s output per group): ``brake_above_half``, the
    share of frames the probe brakes above 0.5 on per input variant, next to the control head's
    (``control head``); and ``perception``, the policy's :func:`perception`."""
    row: dict[str, dict[str, Any]] = {"brake_above_half": {}, "perception": {}}
    for name, indices in groups.items():
        predicted = predictions[name]
        shares = {"control head": float((predicted["controls"][:, BRAKE] > 0.5).mean())}
        for variant, inputs in probe_variants(dataset, indices, predicted).items():
            brake = probe(torch.from_numpy(inputs)).squeeze(1).numpy()
            shares[variant] = float((brake > 0.5).mean())
        row["brake_above_half"][name] = shares
        row["perception"][name] = perception(dataset, indices, predicted)
    return row


def probe_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The probe table: per input, the shares averaged over every (probe's run, other run) pair."""
    shares = [r["probe"]["brake_above_half"] for r in rows]
    lines = [
        f"## Where the brake is lost: a probe on the affordances ({len(rows)} pairs of runs, unseen data)",
        "",
        "| brake from | hard brake: > 0.5 | no brake: > 0.5 |",
        "|---|---|---|",
    ]
    for variant in shares[0]["hard_brake"]:
        hard = np.mean([share["hard_brake"][variant] for share in shares])
        none = np.mean([share["no_brake"][variant] for share in shares])
        lines.append(f"| {variant} | {hard:.2f} | {none:.3f} |")
    lines += [
        "",
        "Perception on the hard-brake frames (affordances there on >= 10 % of them; medians over pairs):",
        "",
        "| affordance | there | predicted presence > 0.5 where there | median abs error where there |",
        "|---|---|---|---|",
    ]
    for name in AFFORDANCES:
        seen = [r["probe"]["perception"]["hard_brake"][name] for r in rows]
        if np.median([p["present"] for p in seen]) < 0.1:
            continue
        recall = np.median([p["presence_recall"] for p in seen if p["presence_recall"] is not None])
        error = np.median([p["median_abs_error"] for p in seen if p["median_abs_error"] is not None])
        present = np.median([p["present"] for p in seen])
        lines.append(f"| {name} | {present:.2f} | {recall:.2f} | {error:.2f} |")
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--probe", action="store_true", help="also fit and score the affordance probe")
    parser.add_argument("--probe-frames", type=int, default=6000, help="frames each run's probe fits")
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
    probes = {}
    if args.probe:
        probes = {run: train_probe(run / "data", args.probe_frames, args.seed) for run in args.runs}
    for data_run in args.runs:
        dataset, groups = group_windows(
            data_run / "data", history, args.from_iteration, args.windows, args.seed
        )
        for policy_run, policy in policies.items():
            predictions = {name: predict(policy, dataset, indices) for name, indices in groups.items()}
            result = {
                "policy": str(policy_run), "data": str(data_run), "own": policy_run == data_run,
                "fit": fit_row(dataset, groups, predictions),
            }  # fmt: skip
            if probes and policy_run != data_run:
                result["probe"] = probe_row(probes[policy_run], dataset, groups, predictions)
            results.append(result)
        del dataset
    report = markdown(results, args)
    probed = [r for r in results if "probe" in r]
    if probed:
        report += "\n" + probe_markdown(probed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"args": {k: str(v) for k, v in vars(args).items()}, "results": results}
    args.out.with_suffix(".json").write_text(json.dumps(payload, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(report)
    print(report)


if __name__ == "__main__":
    main()
