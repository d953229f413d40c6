"""What DAgger's own rollouts crash into, and whether the expert saw it coming.

Every beta-0 rollout that ends in a collision is classified by its last two seconds of labels (the
expert's clean action at every visited state, the car's executed action, the affordances):

* ``unforeseen``: the expert never brakes hard (>= 0.5) in the last ``--window`` frames, so even the
  oracle's label did not ask to stop; the cause is outside what a brake label can teach.
* otherwise the scene at the frame where the expert's final hard-brake block starts:
  ``lead`` (a lead vehicle within ``--lead-m``), ``junction`` (inside a junction),
  ``approach`` (the next junction within ``--lead-m``) or ``other``.

Per class it reports the episodes and the medians of: how long the expert had been braking hard
(frames), the speed and lead distance when it began, and the car's mean executed brake over that
block against the expert's. A car that brakes a fraction of what the expert asks for, for seconds,
before a lead vehicle it can see, fails to act on the label; a car whose expert saw nothing coming
needs a different oracle, not more of the same labels.

    .venv/bin/python experiments/traffic_cell/rollout_collisions.py --runs outputs/ds4/run outputs/ds5/run \\
        outputs/ds6/run --from-iteration 3

Each run folder is an ``mtlfd-dagger`` run (its ``data/`` aggregate). Writes
``experiments/traffic_cell/results/rollout_collisions.json`` and ``.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rollouts import rollout_attrs

from mtlfd.data.store import DemoStore
from mtlfd.names import AFFORDANCES, BRAKE

RESULTS = Path(__file__).parent / "results"
#: The classes, in table order.
CLASSES: tuple[str, ...] = ("lead", "junction", "approach", "other", "unforeseen")
#: An expert brake at or above this is a hard brake.
HARD_BRAKE: float = 0.5
_LEAD, _JUNCTION = AFFORDANCES.index("lead_distance"), AFFORDANCES.index("intersection_distance")


def brake_block_start(expert_brake: np.ndarray, window: int) -> int | None:
    """The first frame of the expert's final run of hard-brake frames that reaches into the last
    ``window`` frames, or None when the expert does not brake hard there."""
    hard = expert_brake >= HARD_BRAKE
    frames = np.flatnonzero(hard)
    if not len(frames) or frames[-1] < len(hard) - window:
        return None
    k = int(frames[-1])
    while k > 0 and hard[k - 1]:
        k -= 1
    return k


def classify(episode: Mapping[str, np.ndarray], window: int, near_m: float) -> dict[str, Any]:
    """One collision rollout's class and the figures of its final hard-brake block."""
    start = brake_block_start(episode["controls"][:, BRAKE], window)
    if start is None:
        return {"class": "unforeseen"}
    affordances, present = episode["affordances"][start], episode["affordance_mask"][start]
    lead = float(affordances[_LEAD]) if present[_LEAD] else None
    if lead is not None and lead < near_m:
        kind = "lead"
    elif bool(episode["in_junction"][start]):
        kind = "junction"
    elif present[_JUNCTION] and float(affordances[_JUNCTION]) < near_m:
        kind = "approach"
    else:
        kind = "other"
    return {
        "class": kind,
        "block_frames": len(episode["controls"]) - start,
        "speed_ms": float(episode["speed"][start]),
        "lead_m": lead,
        "expert_brake": float(episode["controls"][start:, BRAKE].mean()),
        "executed_brake": float(episode["executed"][start:, BRAKE].mean()),
    }


def run_rows(
    store: DemoStore, rollouts: Mapping[int, Mapping[str, Any]], window: int, near_m: float
) -> list[dict[str, Any]]:
    """The classified rollouts (``{episode: attributes}``) that ended in a collision."""
    keys = ("controls", "executed", "affordances", "affordance_mask", "in_junction", "speed")
    rows = []
    for episode, attrs in rollouts.items():
        if attrs.get("done_reason") == "collision":
            arrays = {key: store.read(episode, key) for key in keys}
            rows.append({"episode": episode, **classify(arrays, window, near_m)})
    return rows


def summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per class: episodes and the medians of the block's figures (None where a class has none)."""

    def median(values: list[float | None]) -> float | None:
        kept = [v for v in values if v is not None]
        return float(np.median(kept)) if kept else None

    out = {}
    for kind in CLASSES:
        members = [r for r in rows if r["class"] == kind]
        out[kind] = {"episodes": len(members)}
        for key in ("block_frames", "speed_ms", "lead_m", "expert_brake", "executed_brake"):
            out[kind][key] = median([r.get(key) for r in members])
    return out


def markdown(per_class: Mapping[str, Mapping[str, Any]], rollouts: int, args: argparse.Namespace) -> str:
    """The table, one row per class."""

    def fmt(value: float | None, digits: int) -> str:
        return "–" if value is None else f"{value:.{digits}f}"

    total = sum(c["episodes"] for c in per_class.values())
    lines = [
        f"# Collision endings of beta-0 rollouts (iterations >= {args.from_iteration}): {total} of "
        f"{rollouts} rollouts",
        "",
        "| class | episodes | expert braking hard for (frames) | speed then (m/s) | lead then (m) "
        "| brake over the block: expert / executed |",
        "|---|---|---|---|---|---|",
    ]
    for kind, c in per_class.items():
        lines.append(
            f"| {kind} | {c['episodes']} | {fmt(c['block_frames'], 0)} | {fmt(c['speed_ms'], 1)} "
            f"| {fmt(c['lead_m'], 0)} | {fmt(c['expert_brake'], 2)} / {fmt(c['executed_brake'], 2)} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Classifies every run's collision rollouts and writes the JSON and markdown."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", type=Path, required=True, help="mtlfd-dagger run folders")
    parser.add_argument("--from-iteration", type=int, default=3)
    parser.add_argument("--window", type=int, default=12, help="last frames searched for a hard brake")
    parser.add_argument("--lead-m", type=float, default=30.0, help="'near' for a lead or a junction")
    parser.add_argument("--out", type=Path, default=RESULTS / "rollout_collisions")
    args = parser.parse_args()
    for run in args.runs:
        if not (run / "data").is_dir():
            parser.error(f"{run / 'data'} does not exist; --runs takes mtlfd-dagger run folders")
    rows, rollouts = [], 0
    for run in args.runs:
        store = DemoStore(run / "data")
        driven = rollout_attrs(store, args.from_iteration, beta=0.0)  # the policy drove (bar takeovers)
        rollouts += len(driven)
        rows += [{"run": str(run), **r} for r in run_rows(store, driven, args.window, args.lead_m)]
    per_class = summary(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"args": {k: str(v) for k, v in vars(args).items()}, "rollouts": rollouts,
               "classes": per_class, "episodes": rows}  # fmt: skip
    args.out.with_suffix(".json").write_text(json.dumps(payload, indent=1) + "\n")
    table = markdown(per_class, rollouts, args)
    args.out.with_suffix(".md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
