"""What does the expert brake for, and do the labels show it? A trace of every braking frame.

The stop-and-go probe (``experiments/stop_go_labels``) found that even exact labels leave a quarter
of the expert's hard brakes and two thirds of its moving brakes unexplained, yet the expert is a
deterministic rule (an IDM on one obstacle, ``mtlfd.sim.expert``): whatever it brakes for is a
function of the world. This drives the expert through benchmark episodes
(:func:`mtlfd.eval.runner.run_episode`, the episodes ``mtlfd-evaluate policy=expert`` drives) and
records, on every frame, what its longitudinal control acted on:

* ``vehicle``: the vehicle ahead in its own lane (the traffic's leader of the ego);
* ``red light``: the stop line of a junction it is not admitted to, with a non-green signal;
* ``right of way``: the same stop line with the signal green or no signal (the traffic's junction
  rules hold the ego back: right of way, a conflict, a deadlock timer);
* ``pedestrian``: a pedestrian within reach of the path now or 1.5 s ahead;
* ``overtake``: the oncoming car or the own-lane gap of an overtake (``out`` / ``back``), or the side
  lane of a lane change;
* ``speed profile``: no obstacle binds (its term changes the acceleration by < 0.3 m/s^2): the car
  slows for a turn ahead or from above the limit.

Per group of frames (by the expert's brake and the ego speed, the probe's groups) it reports each
cause's share, and for ``vehicle`` whether the ``lead_distance`` label names the same car (its centre
distance within 3 m of the expert's bumper gap plus the two half lengths). Then it fits the probe of
``experiments/traffic_cell/control_fit.py`` (an MLP on the ground-truth labels, speed and
command) on the even episodes and reports, per cause, the share of the odd episodes' braking frames
it brakes on (> 0.5) and its mean brake there: which causes the labels fail to explain.

    .venv/bin/python experiments/brake_causes/trace.py --seeds 0-9

Writes ``experiments/brake_causes/results/trace.json`` and ``.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "traffic_cell"))
from control_fit import fit_probe, probe_inputs

from mtlfd.dagger.select import SelectConfig, compose_suites
from mtlfd.eval import simlink
from mtlfd.eval.metrics import wilson_interval
from mtlfd.eval.policy import ExpertPolicy
from mtlfd.eval.runner import run_episode
from mtlfd.models.idm_prior import idm_prior_brake
from mtlfd.names import AFFORDANCES, affordance_scales
from mtlfd.registries import SUITES
from mtlfd.sim.affordances import affordances, next_signal
from mtlfd.sim.expert import KEEP
from mtlfd.sim.state import GREEN
from mtlfd.sim.traffic import FAR_M

CAUSES: tuple[str, ...] = (
    "vehicle",
    "red light",
    "right of way",
    "pedestrian",
    "overtake",
    "speed profile",
)
#: An obstacle binds when it lowers the acceleration by more than this (m/s^2) below the free road's.
BINDING_MS2 = 0.3
#: The ``lead_distance`` label names the expert's leader when within this many metres of its distance.
SAME_LEAD_M = 3.0
#: Frame groups: (name, brake test, speed test) as in ``experiments/stop_go_labels/probe.py``.
GROUPS: tuple[tuple[str, Any, Any], ...] = (
    ("hard brake", lambda b: b >= 0.9, lambda v: v >= 0.0),
    ("brake, moving", lambda b: b >= 0.5, lambda v: v >= 0.5),
    ("any brake, moving", lambda b: b > 0.05, lambda v: v >= 0.5),
    ("hold, standing", lambda b: b >= 0.5, lambda v: v < 0.5),
)


class TracingExpert(ExpertPolicy):
    """The expert, recording per frame its controls, the labels and the cause its IDM acted on."""

    def reset(self, env: Any = None) -> None:
        super().reset(env)
        self.rows: list[dict[str, Any]] = []
        expert = self._expert
        obstacle, pedestrian_gap = expert._obstacle, expert._pedestrian_gap
        self._seen: dict[str, float] = {}

        def record_obstacle(world: Any) -> tuple[float, float]:
            gap, lead_v = obstacle(world)
            self._seen.update(gap=gap, lead_v=lead_v)
            return gap, lead_v

        def record_pedestrian(world: Any) -> float:
            self._seen["ped_gap"] = gap = pedestrian_gap(world)
            return gap

        expert._obstacle, expert._pedestrian_gap = record_obstacle, record_pedestrian

    def act(self, obs: Any) -> np.ndarray:
        world = self._env.world
        values, mask = affordances(world)
        self._seen = {}
        controls = super().act(obs)
        self.rows.append(
            {
                "brake": float(controls[2]),
                "speed": float(world.ego.speed),
                "command": int(obs["command"]),
                "cause": self._cause(world),
                "same_lead": self._same_lead(world, values, mask),
                "holding_back": bool(self._expert.holding_back),
                "affordances": values,
                "mask": mask,
            }
        )
        return controls

    def _cause(self, world: Any) -> str:
        """The obstacle kind the expert's acceleration acted on this frame (see the module docstring)."""
        expert, seen = self._expert, self._seen
        v, v0 = world.ego.speed, expert.target_speed(world)
        free = min(expert.a_max * (1.0 - (v / v0) ** 4), 2.0 * (v0 - v))
        gap = seen["gap"]
        binding = self._idm(world, gap, seen["lead_v"]) < free - BINDING_MS2 or (v < 0.2 and gap < 3.0)
        if not binding:
            return "speed profile"
        if seen.get("ped_gap", FAR_M) <= gap:
            return "pedestrian"
        if expert.state != KEEP or expert.changing_to >= 0:
            return "overtake"
        t = world.traffic
        if t.leader[0] >= 1:
            return "vehicle"
        signal = next_signal(world)  # the route's movement at the next signalled junction
        if signal is not None and signal[1] != GREEN and signal[0] < gap + 5.0:
            return "red light"
        return "right of way"

    def _idm(self, world: Any, gap: float, lead_v: float) -> float:
        """The expert's IDM acceleration on one obstacle (``RuleBasedExpert._accel`` without its clip)."""
        e, v = self._expert, world.ego.speed
        v0 = e.target_speed(world)
        closing = v * (v - lead_v) / (2 * math.sqrt(e.a_max * e.b_comf))
        s_star = e.min_gap_m + max(0.0, v * e.headway_s + closing)
        return min(e.a_max * (1.0 - (v / v0) ** 4 - (s_star / max(gap, 0.1)) ** 2), 2.0 * (v0 - v))

    def _same_lead(self, world: Any, values: np.ndarray, mask: np.ndarray) -> bool:
        """True when the ``lead_distance`` label is the expert's leader (see :data:`SAME_LEAD_M`)."""
        t = world.traffic
        i = AFFORDANCES.index("lead_distance")
        if t.leader[0] < 1 or not mask[i]:
            return False
        centre = float(t.gap[0]) + 0.5 * (float(t.length[0]) + float(t.length[t.leader[0]]))
        return abs(float(values[i]) - centre) < SAME_LEAD_M


def parse_seeds(text: str) -> list[int]:
    """``0-9`` or ``0,3,5`` -> a list of seeds."""
    if "-" in text:
        low, high = (int(x) for x in text.split("-"))
        return list(range(low, high + 1))
    return [int(x) for x in text.split(",")]


def drive(suite_name: str, traffic: str, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Every frame of the expert's ``navigation_dynamic`` episodes at ``traffic`` in the suite's towns."""
    overrides = (
        f"suite={suite_name}",
        f"suite.seeds=[{','.join(map(str, seeds))}]",
        "suite.episodes=1",
        f"suite.cells=[[navigation_dynamic,{traffic}]]",
    )
    cfg = compose_suites(SelectConfig(first=0, suites={"trace": overrides}))["trace"]
    suite = SUITES.build(cfg["suite"], sim={**cfg["sim"], "render": False})
    frames: list[dict[str, Any]] = []
    for episode, spec in enumerate(suite.episodes):
        env = simlink.make_env(spec.sim)
        policy = TracingExpert()
        row = run_episode(policy, spec, env).row
        env.close()
        print(f"{spec.id}: {row['end_reason']}, {len(policy.rows)} frames", flush=True)
        frames += [{**r, "episode": episode, "end_reason": row["end_reason"]} for r in policy.rows]
    return frames


def end_reasons(frames: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Episodes per end reason."""
    ends = {f["episode"]: f["end_reason"] for f in frames}
    return {reason: list(ends.values()).count(reason) for reason in sorted(set(ends.values()))}


def causes_table(frames: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per frame group: its frame count, each cause's share, and the vehicle frames the label names."""
    brake = np.array([f["brake"] for f in frames])
    speed = np.array([f["speed"] for f in frames])
    cause = np.array([f["cause"] for f in frames])
    same = np.array([f["same_lead"] for f in frames])
    holding = np.array([f["holding_back"] for f in frames])
    out = {}
    for name, brake_test, speed_test in GROUPS:
        rows = brake_test(brake) & speed_test(speed)
        n = int(rows.sum())
        vehicle = rows & (cause == "vehicle")
        out[name] = {
            "frames": n,
            "share": {c: float((rows & (cause == c)).sum() / max(n, 1)) for c in CAUSES},
            "vehicle_label_named": float(same[vehicle].mean()) if vehicle.any() else float("nan"),
            "vehicle_holding_back": float(holding[vehicle].mean()) if vehicle.any() else float("nan"),
        }
    return out


def prior_brake(raw: np.ndarray, mask: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(N,) :func:`mtlfd.models.idm_prior.idm_prior_brake` of exact labels (``model.idm_prior``'s input)."""
    values = torch.from_numpy(raw / np.asarray(affordance_scales(), np.float32))
    brake = idm_prior_brake(values, torch.from_numpy(mask.astype(np.float32)), torch.from_numpy(speed))
    return brake.squeeze(1).numpy()


#: The probe's frame groups (moving frames of the odd episodes): hard braking, and any braking.
PROBE_GROUPS: dict[str, float] = {"brake >= 0.5": 0.5, "brake > 0.05": 0.05}


def probe_table(frames: Sequence[Mapping[str, Any]], seeds: int, idm: bool = False) -> dict[str, Any]:
    """The label probe, fitted on even episodes, per cause on the odd episodes' moving braking frames;
    ``idm``: with :func:`prior_brake` as one more input."""
    raw = np.stack([f["affordances"] for f in frames])
    values = raw / np.asarray(affordance_scales(), np.float32)
    mask = np.stack([f["mask"] for f in frames]).astype(np.float32)
    speed = np.array([f["speed"] for f in frames], np.float32)
    command = np.array([f["command"] for f in frames])
    inputs = probe_inputs(values, mask, speed, command)
    if idm:
        inputs = np.concatenate([inputs, prior_brake(raw, mask, speed)[:, None]], axis=1)
    brake = np.array([f["brake"] for f in frames], np.float32)
    episode = np.array([f["episode"] for f in frames])
    cause = np.array([f["cause"] for f in frames])
    train, test = episode % 2 == 0, episode % 2 == 1
    predicted = np.zeros((seeds, len(frames)), np.float32)
    for seed in range(seeds):
        probe = fit_probe(inputs[train], brake[train], seed=seed)
        with torch.no_grad():
            predicted[seed] = probe(torch.from_numpy(inputs)).squeeze(1).numpy()
    out: dict[str, Any] = {}
    for group, threshold in PROBE_GROUPS.items():
        braking = test & (brake >= threshold) & (speed >= 0.5)
        out[group] = {}
        for c in CAUSES:
            rows = braking & (cause == c)
            hits, total = int((predicted[:, rows] > 0.5).sum()), int(rows.sum()) * seeds
            low, high = wilson_interval(hits, total) if total else (float("nan"), float("nan"))
            out[group][c] = {
                "frames": int(rows.sum()),
                "probe_brakes": hits / total if total else float("nan"),
                "interval": [low, high],
                "mean_probe_brake": float(predicted[:, rows].mean()) if rows.any() else float("nan"),
                "mean_expert_brake": float(brake[rows].mean()) if rows.any() else float("nan"),
            }
    return out


def probe_lines(table: Mapping[str, Any]) -> list[str]:
    """One probe table in markdown (groups x causes)."""
    lines = [
        "| odd episodes, at >= 0.5 m/s | cause | frames | probe brakes (> 0.5) | mean probe brake | "
        "mean expert brake |",
        "|---|---|---|---|---|---|",
    ]
    for group, causes in table.items():
        for c, row in causes.items():
            if row["frames"]:
                low, high = row["interval"]
                lines.append(
                    f"| {group} | {c} | {row['frames']} | {row['probe_brakes']:.2f} [{low:.2f}, {high:.2f}] "
                    f"| {row['mean_probe_brake']:.2f} | {row['mean_expert_brake']:.2f} |"
                )
    return lines


def markdown(results: Mapping[str, Any]) -> str:
    """The tables of the study's README: causes, the label probe and (``--idm-prior``) the probe with the
    IDM prior brake as an input."""
    vehicle_columns = " | of the vehicle frames: the lead label names it | holding back |"
    head = "| frames | n | " + " | ".join(CAUSES) + vehicle_columns
    ends = ", ".join(f"{n} {reason}" for reason, n in results["end_reasons"].items())
    lines = [f"{results['frames']} frames; episodes: {ends}.", "", head, "|" + "---|" * (len(CAUSES) + 4)]
    for name, row in results["causes"].items():
        shares = " | ".join(f"{row['share'][c]:.2f}" for c in CAUSES)
        vehicle = f"{row['vehicle_label_named']:.2f} | {row['vehicle_holding_back']:.2f}"
        lines.append(f"| {name} | {row['frames']} | {shares} | {vehicle} |")
    lines += ["", "The probe on the labels:", "", *probe_lines(results["probe"])]
    if "probe_idm" in results:
        lines += [
            "",
            "The probe on the labels and the IDM prior brake:",
            "",
            *probe_lines(results["probe_idm"]),
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="town")
    parser.add_argument("--traffic", default="paper", help="the traffic tier (the traffic cell's: paper)")
    parser.add_argument("--seeds", default="0-9", help="evaluation seeds, e.g. 0-9 or 0,4,7")
    parser.add_argument("--probe-seeds", type=int, default=3)
    parser.add_argument("--idm-prior", action="store_true", help="also probe with the IDM prior brake")
    parser.add_argument(
        "--frames", type=Path, help="a pickle of the driven frames: read if it exists, else written"
    )
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "trace")
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.time()
    if args.frames and args.frames.exists():
        frames = pickle.loads(args.frames.read_bytes())
    else:
        frames = drive(args.suite, args.traffic, parse_seeds(args.seeds))
        if args.frames:
            args.frames.write_bytes(pickle.dumps(frames))
    results = {
        "command": " ".join(sys.argv),
        "suite": args.suite,
        "traffic": args.traffic,
        "seeds": args.seeds,
        "frames": len(frames),
        "end_reasons": end_reasons(frames),
        "causes": causes_table(frames),
        "probe": probe_table(frames, args.probe_seeds),
        **({"probe_idm": probe_table(frames, args.probe_seeds, idm=True)} if args.idm_prior else {}),
        "wall_s": round(time.time() - start, 1),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
