"""How much of the expert's braking do ground-truth labels explain, with and without the stop-and-go labels?

The traffic-cell probe (``experiments/traffic_cell/control_fit.py --probe``) found that a small MLP
reading the paper's 13 ground-truth affordances (values, presence, speed, command) brakes on 0.76 of
the expert's hard-brake frames: a quarter of the braking is not in the labels at all, so no control
head reading predictions of them could brake there either. This trains the same probe
(:func:`control_fit.fit_probe`) on each label set of one dataset of expert demonstrations and
scores it on held-out episodes:

* ``paper``: the 13 columns of the paper's Table 1;
* ``stop_go``: all of them (``names.AFFORDANCES``), the default ``model.labels``;
* ``paper + <group>``: the 13 and one group of the stop-and-go labels, to see which group explains
  the braking that the 13 miss.

Per set it reports, in groups of frames by the expert's brake and the ego speed, the share where the
probe brakes above 0.5 (with a Wilson interval over frames):

* ``hard brake``: brake >= 0.9, the traffic-cell probe's group (mostly standing still: the expert
  holds the car with 0.5-1.0 at a stop);
* ``brake, moving``: brake >= 0.5 at >= 0.5 m/s, braking for something ahead (higher is better);
* ``hold, standing``: brake >= 0.5 below 0.5 m/s, waiting (higher is better);
* ``go, standing``: brake <= 0.1 below 0.5 m/s, the expert moves off: braking here is the inertia
  stall (lower is better);
* ``no brake, moving``: brake <= 0.1 at >= 0.5 m/s: braking here is a false alarm (lower is better).

Because the expert holds the car at a stop with a brake of only 0.5-0.7, a 0.5 threshold is a coin
flip on the standing frames; two threshold-free columns therefore give the area under the ROC curve
of the probe's brake for the two decisions: ``go vs hold`` among standing frames (can the labels tell
when to move off: the inertia failure) and ``brake vs not`` among moving frames (the traffic cell).

Episodes alternate between the probe's training and test halves; ``--seeds`` probes of different
initialisation are summed.

    mtlfd-generate sim=default data=default data.path=outputs/stop_go/demos \\
        data.generate.frames=12000 data.generate.max_frames=600 data.generate.workers=2 \\
        sim.sensors.rgb.width=64 sim.sensors.rgb.height=36
    .venv/bin/python experiments/stop_go_labels/probe.py --data outputs/stop_go/demos

Writes ``experiments/stop_go_labels/results/probe.json`` and ``.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "traffic_cell"))
from control_fit import PROBE_LOSSES, fit_probe, probe_inputs

from mtlfd.data.store import DemoStore
from mtlfd.data.windows import load_labels
from mtlfd.eval.metrics import wilson_interval
from mtlfd.names import AFFORDANCES, BRAKE, PAPER_AFFORDANCES, affordance_scales

RESULTS = Path(__file__).parent / "results"
#: Below this speed (m/s) the ego stands (``names.STOP_REASONS``' ``moving`` threshold).
STANDING_MS = 0.5
#: Frame groups: name -> rule on (expert brake, ego speed).
GROUPS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "hard brake": lambda b, v: b >= 0.9,
    "brake, moving": lambda b, v: (b >= 0.5) & (v >= STANDING_MS),
    "hold, standing": lambda b, v: (b >= 0.5) & (v < STANDING_MS),
    "go, standing": lambda b, v: (b <= 0.1) & (v < STANDING_MS),
    "no brake, moving": lambda b, v: (b <= 0.1) & (v >= STANDING_MS),
}
#: The stop-and-go labels in groups, each added alone to the paper's 13.
LABEL_GROUPS: dict[str, tuple[str, ...]] = {
    "lights": ("light_red", "light_yellow", "light_green", "light_arrow", "stop_line_distance"),
    "lead dynamics": ("lead_closing_speed", "lead_inverse_ttc"),
    "hazard_stop": ("hazard_stop",),
    "junction conflict": ("junction_conflict_distance",),
}


def label_sets() -> dict[str, tuple[str, ...]]:
    """Name -> the affordance columns a probe reads."""
    sets = {"paper": PAPER_AFFORDANCES, "stop_go": AFFORDANCES}
    sets.update({f"paper + {name}": PAPER_AFFORDANCES + cols for name, cols in LABEL_GROUPS.items()})
    return sets


def set_inputs(labels: Mapping[str, np.ndarray], rows: np.ndarray, columns: Sequence[str]) -> np.ndarray:
    """The probe's inputs from the ground-truth labels of ``columns`` at frames ``rows``."""
    idx = [AFFORDANCES.index(name) for name in columns]
    scales = np.asarray(affordance_scales(), np.float32)[idx]
    values = labels["affordances"][rows][:, idx] / scales
    mask = labels["affordance_mask"][rows][:, idx].astype(np.float32)
    return probe_inputs(values, mask, labels["speed"][rows], labels["command"][rows])


def split_rows(starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame rows of the even episodes (the probe's training half) and of the odd ones (its test)."""
    episodes = [np.arange(starts[i], starts[i + 1]) for i in range(len(starts) - 1)]
    return np.concatenate(episodes[0::2]), np.concatenate(episodes[1::2])


#: Threshold-free decisions: name -> (the group that should brake, the group that should not).
DECISIONS: dict[str, tuple[str, str]] = {
    "go vs hold (AUC)": ("hold, standing", "go, standing"),
    "brake vs not, moving (AUC)": ("brake, moving", "no brake, moving"),
}


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a random positive scores above a random negative
    (ties count half), by ranks."""
    if not len(positive) or not len(negative):
        return float("nan")
    scores = np.concatenate([positive, negative])
    order = scores.argsort(kind="stable")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):  # average ranks of ties
        tied = scores == value
        ranks[tied] = ranks[tied].mean()
    rank_sum = ranks[: len(positive)].sum()
    return float((rank_sum - len(positive) * (len(positive) + 1) / 2) / (len(positive) * len(negative)))


def score(
    probe: torch.nn.Module, inputs: np.ndarray, brake: np.ndarray, speed: np.ndarray
) -> tuple[dict[str, list[int]], dict[str, float]]:
    """Per frame group ``[frames where the probe brakes > 0.5, frames]``, and per decision the AUC."""
    with torch.inference_mode():
        predicted = probe(torch.from_numpy(inputs)).squeeze(1).numpy()
    groups = {name: rule(brake, speed) for name, rule in GROUPS.items()}
    counts = {name: [int((predicted[rows] > 0.5).sum()), int(rows.sum())] for name, rows in groups.items()}
    aucs = {
        name: auroc(predicted[groups[pos]], predicted[groups[neg]]) for name, (pos, neg) in DECISIONS.items()
    }
    return counts, aucs


def run(
    data: Path, seeds: int, epochs: int, loss: str = "mse", sets: Sequence[str] | None = None
) -> dict[str, Any]:
    """Fits and scores each label set's probe (``sets``, default all) ``seeds`` times with ``loss``;
    counts are summed over the seeds."""
    labels, starts, _ = load_labels(DemoStore(data))
    train_rows, test_rows = split_rows(starts)
    brake = labels["controls"][:, BRAKE]
    rows = []
    for name, columns in label_sets().items():
        if sets is not None and name not in sets:
            continue
        counts = {group: [0, 0] for group in GROUPS}
        aucs: dict[str, list[float]] = {decision: [] for decision in DECISIONS}
        for seed in range(seeds):
            probe = fit_probe(set_inputs(labels, train_rows, columns), brake[train_rows], epochs, seed, loss)
            inputs = set_inputs(labels, test_rows, columns)
            said, seed_aucs = score(probe, inputs, brake[test_rows], labels["speed"][test_rows])
            for decision, value in seed_aucs.items():
                aucs[decision].append(value)
            for group, (hit, n) in said.items():
                counts[group][0] += hit
                counts[group][1] += n
        rows.append({"labels": name, "columns": len(columns), "groups": counts, "auc": aucs})
    return {
        "data": str(data),
        "episodes": len(starts) - 1,
        "frames": {"train": len(train_rows), "test": len(test_rows)},
        "seeds": seeds,
        "epochs": epochs,
        "loss": loss,
        "rows": rows,
    }


def markdown(results: Mapping[str, Any]) -> str:
    """The table: per label set and frame group, the share of test frames the probe brakes on."""
    lines = [
        f"Probe on {results['frames']['train']} frames of the even episodes of `{results['data']}` "
        f"({results['episodes']} episodes), scored on the {results['frames']['test']} frames of the "
        f"odd ones; {results['seeds']} probe seeds ({results.get('loss', 'mse')} loss), counts summed. "
        "Each cell: the share of the group's "
        "frames where the probe brakes above 0.5 [95% Wilson interval] (frames); the AUC columns give the "
        "mean over the probe seeds (min-max).",
        "",
        "| labels | columns | " + " | ".join([*GROUPS, *DECISIONS]) + " |",
        "|---|---|" + "---|" * (len(GROUPS) + len(DECISIONS)),
    ]
    for row in results["rows"]:
        cells = []
        for name in GROUPS:
            hit, n = row["groups"][name]
            low, high = wilson_interval(hit, n)
            cells.append(f"{hit / max(n, 1):.2f} [{low:.2f}, {high:.2f}] ({n})")
        for name in DECISIONS:
            values = row["auc"][name]
            cells.append(f"{np.mean(values):.3f} ({min(values):.3f}-{max(values):.3f})")
        lines.append(f"| {row['labels']} | {row['columns']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    """Runs the probes and writes the JSON and markdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a dataset of schema version >= 3")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--loss", choices=PROBE_LOSSES, default="mse", help="the probe's loss")
    parser.add_argument("--sets", nargs="+", choices=list(label_sets()), help="label sets (default: all)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (small MLPs: 1 is fastest)")
    parser.add_argument("--out", type=Path, default=RESULTS / "probe")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = run(args.data, args.seeds, args.epochs, args.loss, args.sets)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
