"""Does a policy go where the expert goes from a standstill? An offline probe of the stand-and-go states.

Closed loop the focus policies end stuck at signalled junctions, standing through the green
(``stuck_cause_s`` of their traffic episodes, README). That is a failure to fit (the network never
learned to go in these states) or a failure to generalise (it learned them, but not in the states it
meets). This scores a policy's network on sampled windows of an aggregate, in groups by the last
frame's labels, all with the ego standing (< 0.5 m/s):

* ``go at a green line``: the expert drives off (throttle > brake) within ``AT_LINE_M`` of a stop
  line whose light is green for its movement;
* ``hold at a green line``: the expert brakes there (it yields to junction traffic, or to the queue);
* ``hold at a red line``: the expert brakes at a red light;
* ``go elsewhere``: the expert drives off anywhere else (the episode's start, behind a queue).

Per group: the share of windows on which the policy, too, applies more throttle than brake
("goes"), and its mean throttle and brake against the expert's. On the policy's own aggregate
(``--data`` = its run's ``data/``) this is the fit; on another run's aggregate recorded with the same
camera, frames it never saw, it is the generalisation.

    python experiments/traffic_levers/go_probe.py --run outputs/traffic_levers/runs/focus/seed0 \\
        --data outputs/traffic_levers/runs/focus/seed0/data outputs/traffic_levers/runs/focus/seed1/data

``--feeds none gt gt:lights ...`` also feeds the control path the labels instead of the network's own
predictions (``mtlfd-evaluate intervention=``), all of them or one group's (``gt:<group>``,
:data:`LABEL_GROUPS`): where the policy then goes, its own perception of that group held it.

Writes ``results/go_probe.{json,md}`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtlfd.data.datamodule import frames_to_float
from mtlfd.data.windows import load_windows
from mtlfd.eval.intervention import INTERVENTIONS, aux_override
from mtlfd.eval.policy import Policy
from mtlfd.names import AFFORDANCES, BRAKE, THROTTLE
from mtlfd.sim.affordances import AT_LINE_M, STOP_SPEED_MS

HERE = Path(__file__).resolve().parent
_GREEN, _RED, _LINE = (AFFORDANCES.index(n) for n in ("light_green", "light_red", "stop_line_distance"))

#: Group name -> rule on (controls (N, 3), speed (N,), affordances (N, A), mask (N, A)) of the last frames.
GROUPS: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "go at a green line": lambda c, v, a, m: _standing(v) & _goes(c) & _at_line(a, m, _GREEN),
    "hold at a green line": lambda c, v, a, m: _standing(v) & ~_goes(c) & _at_line(a, m, _GREEN),
    "hold at a red line": lambda c, v, a, m: _standing(v) & ~_goes(c) & _at_line(a, m, _RED),
    "go elsewhere": lambda c, v, a, m: _standing(v) & _goes(c) & ~_at_line(a, m, _GREEN),
}


def _standing(speed: np.ndarray) -> np.ndarray:
    return speed < STOP_SPEED_MS


def _goes(controls: np.ndarray) -> np.ndarray:
    """More throttle than brake: the car drives off."""
    return controls[:, THROTTLE] > controls[:, BRAKE]


def _at_line(affordances: np.ndarray, mask: np.ndarray, light: int) -> np.ndarray:
    """Within ``AT_LINE_M`` of a stop line whose light for the route's movement is ``light``."""
    return mask[:, light] & (affordances[:, light] > 0.5) & (affordances[:, _LINE] < AT_LINE_M)


def sample_groups(dataset: Any, windows: int, seed: int) -> dict[str, tuple[np.ndarray, int]]:
    """Per group: up to ``windows`` sampled window indices (by the last frame's labels), and how many
    windows of the aggregate are in the group."""
    labels, ends = dataset.labels, dataset.ends
    columns = (labels["controls"][ends], labels["speed"][ends], labels["affordances"][ends],
               labels["affordance_mask"][ends])  # fmt: skip
    rng = np.random.default_rng(seed)
    groups = {}
    for name, rule in GROUPS.items():
        candidates = np.flatnonzero(rule(*columns))
        groups[name] = (
            np.sort(rng.choice(candidates, min(windows, len(candidates)), replace=False)),
            len(candidates),
        )
    return groups


#: ``gt:<group>`` feeds: the true labels of one group, the network's own predictions for the rest.
LABEL_GROUPS: dict[str, tuple[str, ...]] = {
    "lights": ("light_red", "light_yellow", "light_green", "light_arrow"),
    "stop_line": ("stop_line_distance", "intersection_distance"),
    "lead": ("lead_distance", "lead_speed", "lead_closing_speed", "lead_inverse_ttc", "lead_passable"),
    "junction": ("junction_conflict_distance", "oncoming_distance", "oncoming_speed"),
    "pedestrians": ("hazard_stop", "ped_approaching_lon", "ped_approaching_lat", "ped_departing_lon",
                    "ped_departing_lat"),
    "primitives": (),
}  # fmt: skip
FEEDS: tuple[str, ...] = (*INTERVENTIONS, *(f"gt:{group}" for group in LABEL_GROUPS))


def feed_override(
    out: Mapping[str, torch.Tensor], items: Mapping[str, torch.Tensor], feed: str, generator: torch.Generator
) -> dict[str, torch.Tensor] | None:
    """The ``aux_override`` of ``feed``: an intervention (``none``, ``gt``, ...), or ``gt:<group>`` =
    the network's own predictions ``out`` with the labels of one :data:`LABEL_GROUPS` group."""
    if not feed.startswith("gt:"):
        return aux_override(items, feed, generator)
    truth = aux_override(items, "gt", generator)
    mixed = {
        "affordances": out["affordances"].float().clone(),
        "presence": torch.sigmoid(out["presence_logits"].float()),
        "primitives": torch.sigmoid(out["primitive_logits"].float()),
    }
    group = feed.removeprefix("gt:")
    if group == "primitives":
        mixed["primitives"] = truth["primitives"]
    columns = [AFFORDANCES.index(name) for name in LABEL_GROUPS[group]]
    for key in ("affordances", "presence"):
        mixed[key][:, columns] = truth[key][:, columns]
    return mixed


@torch.inference_mode()
def policy_controls(
    policy: Policy, dataset: Any, indices: np.ndarray, feeds: Sequence[str] = ("none",), batch: int = 64
) -> dict[str, np.ndarray]:
    """Feed -> (N, 3) controls of the policy's network on windows ``indices``, its control path fed
    each of ``feeds`` (:data:`FEEDS`; ``none``: its own predictions)."""
    generator = torch.Generator().manual_seed(0)
    parts: dict[str, list[np.ndarray]] = {feed: [np.zeros((0, 3), np.float32)] for feed in feeds}
    for start in range(0, len(indices), batch):
        items = dataset.__getitems__([int(i) for i in indices[start : start + batch]])
        frames = frames_to_float(items["frames"])
        own = policy.net(frames, items["speed"], items["command"])
        for feed in feeds:
            override = feed_override(own, items, feed, generator)
            out = (
                own
                if override is None
                else policy.net(frames, items["speed"], items["command"], aux_override=override)
            )
            parts[feed].append(out["controls"].float().numpy())
    return {feed: np.concatenate(chunks) for feed, chunks in parts.items()}


def group_row(policy: np.ndarray, expert: np.ndarray, in_group: int) -> dict[str, Any]:
    """The share of windows the policy goes on, and the mean throttle and brake of both."""
    if not len(expert):
        return {"windows": 0, "in_aggregate": in_group}
    return {
        "windows": len(expert),
        "in_aggregate": in_group,
        "policy_goes": float(_goes(policy).mean()),
        "policy_throttle": float(policy[:, THROTTLE].mean()),
        "policy_brake": float(policy[:, BRAKE].mean()),
        "expert_throttle": float(expert[:, THROTTLE].mean()),
        "expert_brake": float(expert[:, BRAKE].mean()),
    }


def run(
    run_dir: Path, data: Sequence[Path], windows: int, seed: int, feeds: Sequence[str] = ("none",)
) -> dict[str, Any]:
    """The run's policy on every aggregate of ``data``, per group and feed."""
    policy = Policy.from_checkpoint(run_dir / "policy.ckpt")
    rows = []
    for path in data:
        dataset, _, _ = load_windows(str(path), policy.history, 0.0, memory_budget_gb=16.0)
        groups = sample_groups(dataset, windows, seed)
        row: dict[str, Any] = {"data": str(path), "frames": len(dataset.labels["speed"])}
        for name, (indices, in_group) in groups.items():
            expert = dataset.labels["controls"][dataset.ends[indices]]
            controls = policy_controls(policy, dataset, indices, feeds)
            row[name] = {feed: group_row(c, expert, in_group) for feed, c in controls.items()}
        rows.append(row)
    return {"run": str(run_dir), "windows": windows, "seed": seed, "feeds": list(feeds), "rows": rows}


def markdown(results: Mapping[str, Any]) -> str:
    """One line per (aggregate, group): the share of windows the policy goes on under each feed."""
    feeds = results["feeds"]
    lines = [
        f"Policy `{results['run']}`; up to {results['windows']} windows per group, seed {results['seed']}. "
        "Each feed's column: the share of windows with more throttle than brake, the control path fed "
        "`none` (its own predictions), `gt` (the labels) or `gt:<group>` (the labels of one group, its "
        "own predictions for the rest).",
        "",
        f"| aggregate | group | in aggregate | sampled | {' | '.join(f'`{f}`' for f in feeds)} "
        "| expert throttle / brake |",
        f"|---|---|---:|---:|{'---:|' * len(feeds)}---|",
    ]
    for row in results["rows"]:
        for name in GROUPS:
            cells = row[name]
            first = cells[feeds[0]]
            if not first["windows"]:
                lines.append(f"| `{row['data']}` | {name} | 0 | 0 | {' | '.join('–' for _ in feeds)} | – |")
                continue
            goes = " | ".join(f"{cells[f]['policy_goes']:.2f}" for f in feeds)
            lines.append(
                f"| `{row['data']}` | {name} | {first['in_aggregate']} | {first['windows']} | {goes} | "
                f"{first['expert_throttle']:.2f} / {first['expert_brake']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    """Scores the policy on each aggregate and writes the JSON and markdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="an mtlfd-dagger run folder (policy.ckpt)")
    parser.add_argument(
        "--data", nargs="+", type=Path, required=True, help="aggregates with the run's camera"
    )
    parser.add_argument("--windows", type=int, default=300, help="windows sampled per group")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "go_probe")
    parser.add_argument(
        "--feeds", nargs="+", default=["none"], choices=FEEDS, help="what the control path is fed"
    )
    args = parser.parse_args(argv)
    if not (args.run / "policy.ckpt").is_file():
        parser.error(f"{args.run / 'policy.ckpt'} does not exist; --run takes a finished mtlfd-dagger run")
    torch.set_num_threads(args.threads)
    results = run(args.run, args.data, args.windows, args.seed, args.feeds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
