"""Simulator speed per core: mtlfd's town vs stock highway-env at the same vehicle counts.

    .venv/bin/python benchmarks/sim_speed.py          # ~3 min; -> benchmarks/results/sim_speed.{json,md}
    .venv/bin/python benchmarks/sim_speed.py --quick    # fewer steps

For each NPC count (10, 30, 60, 120, 250; +140 pedestrians) it measures, on one thread:

* ``world steps/s``: physics sub-steps of the world alone (traffic + pedestrians + ego + events);
* ``frames/s (labels)``: recorded frames of the full demonstration loop without cameras (expert,
  noise, 2 sub-steps, affordances, agent table) -- what statistics and label-only runs pay;
* ``frames/s (cameras)``: the same with the front camera and the bird's-eye view rendered;
* ``stock steps/s``: stock highway-env on the same town and vehicle count -- ``IDMVehicle`` s on a
  ``RegulatedRoad`` (its pairwise neighbour search and intersection rules), ``road.act(); road.step()``
  (no pedestrians: stock has none). ``intersection-v0`` itself cannot hold more than ~20 vehicles.

250 NPCs do not fit the default town (3.2 km), so that row uses a 6x5 grid (4.6 km).
"""

from __future__ import annotations

import json
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, before numpy loads

import harness
import numpy as np

from mtlfd.sim.config import DEFAULT_TOWN, SimConfig, get_town
from mtlfd.sim.rollout import Demonstrator
from mtlfd.sim.world import World

COUNTS = (10, 30, 60, 120, 250)


def _config(n: int, render: bool) -> dict:
    town = dict(DEFAULT_TOWN) if n <= 200 else {**DEFAULT_TOWN, "nx": 6, "ny": 5}
    return {"town": town, "n_vehicles": n, "n_pedestrians": 140, "render": render}


def world_steps_per_s(n: int, steps: int) -> float:
    """Physics sub-steps per second of the world alone, the ego holding a light throttle."""
    world = World(SimConfig.from_mapping(_config(n, False)), seed=0)
    controls = np.array([0.0, 0.2, 0.0])
    for _ in range(10):
        world.step(controls, 1 / 12)
    t = time.perf_counter()
    for _ in range(steps):
        world.step(controls, 1 / 12)
    return steps / (time.perf_counter() - t)


def frames_per_s(n: int, render: bool, frames: int) -> float:
    """Recorded frames per second of the demonstration loop (restarting episodes as they end)."""
    cfg = SimConfig.from_mapping(_config(n, render))
    done, seed, elapsed = 0, 0, 0.0
    while done < frames:
        demo = iter(Demonstrator(cfg, seed, max_frames=frames - done))
        t = time.perf_counter()
        for _ in demo:
            done += 1
        elapsed += time.perf_counter() - t
        seed += 1
    return frames / elapsed


def stock_steps_per_s(n: int, steps: int) -> float:
    """Steps per second of stock highway-env (``RegulatedRoad`` + ``IDMVehicle``) on the same town."""
    from highway_env.road.regulation import RegulatedRoad
    from highway_env.vehicle.behavior import IDMVehicle

    town = get_town(_config(n, False)["town"])
    rng = np.random.default_rng(0)
    road = RegulatedRoad(network=town.network, np_random=np.random.RandomState(0), record_history=False)
    roads = town.road_lane_ids
    for k in range(n):
        lane = int(roads[k % len(roads)])
        s = (k // len(roads)) * 15.0 + rng.uniform(0.0, 5.0)
        road.vehicles.append(IDMVehicle.make_on_lane(road, town.lane_keys[lane], longitudinal=s, speed=8.0))
    t = time.perf_counter()
    for _ in range(steps):
        road.act()
        road.step(1 / 12)
    return steps / (time.perf_counter() - t)


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer steps per measurement")
    args = parser.parse_args()
    harness.set_threads(args.threads)
    scale = 0.3 if args.quick else 1.0
    rows = []
    for n in COUNTS:
        row = {
            "npcs": n,
            "pedestrians": 140,
            "world_steps_per_s": world_steps_per_s(n, int(600 * scale)),
            "frames_per_s_labels": frames_per_s(n, False, int(300 * scale)),
            "frames_per_s_cameras": frames_per_s(n, True, int(200 * scale)),
            "stock_steps_per_s": stock_steps_per_s(n, max(3, int((60 if n <= 60 else 12) * scale))),
        }
        row["speedup_vs_stock"] = row["world_steps_per_s"] / row["stock_steps_per_s"]
        rows.append(row)
        print(json.dumps({k: round(v, 1) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    header = ("NPCs (+140 peds)", "world steps/s", "frames/s, labels only", "frames/s, with cameras",
              "stock highway-env steps/s", "speed-up")  # fmt: skip
    lines = harness.table(
        header,
        [
            (r["npcs"], f"{r['world_steps_per_s']:.0f}", f"{r['frames_per_s_labels']:.0f}",
             f"{r['frames_per_s_cameras']:.1f}", f"{r['stock_steps_per_s']:.1f}",
             f"{r['speedup_vs_stock']:.0f}x")
            for r in rows
        ],
        align=["---:"] * len(header),
    )  # fmt: skip
    harness.write(args.out, "sim_speed", {"meta": harness.machine(threads=args.threads), "rows": rows}, lines)


if __name__ == "__main__":
    main()
