"""How fast the sensors draw a frame, and how fast the town is rasterized (single CPU thread).

Builds the simulator's default town, rasterizes it, places N agents (half vehicles on road lanes, half
pedestrians on sidewalks) plus the town's traffic lights, and times ``render`` of the front camera
(320x180, 100 deg) and the bird's-eye view (128 px, 40 m) with the ego driving along a lane, so that
the culling sees a realistic mix of near and far agents.

    .venv/bin/python benchmarks/render_speed.py            # writes benchmarks/results/render_speed.{json,md}
    .venv/bin/python benchmarks/render_speed.py --frames 50 --agents 10 120 250

The 250-agent rows are about the town's default traffic (120 vehicles + 140 pedestrians). The crowded
rows put every agent within 40 m of the ego: the worst case for the camera's polygon drawing.
"""

from __future__ import annotations

import os
import platform

import cv2
import harness
import numpy as np

from mtlfd.registries import SENSORS
from mtlfd.sim.config import DEFAULT_SENSORS, DEFAULT_TOWN, get_town
from mtlfd.sim.raster import rasterize
from mtlfd.sim.sensors import coloured_raster
from mtlfd.sim.state import SIDEWALK, Agents, MapRaster, TrafficLights, WorldSnapshot
from mtlfd.sim.town import Town

SENSOR_CONFIGS = {"front_camera": DEFAULT_SENSORS["rgb"], "bev": DEFAULT_SENSORS["bev"]}  # the env's sensors


def _agents(position: np.ndarray, heading: np.ndarray, size: tuple[float, float, float], rng) -> Agents:
    """N agents of one size (length, width, height in m) with random colours, standing still."""
    n = len(position)
    length, width, height = (np.full(n, v) for v in size)
    colour = rng.integers(30, 230, (n, 3)).astype(np.uint8)
    return Agents(position, heading, np.zeros(n), length, width, height, colour)


def _signals(town: Town) -> TrafficLights:
    """One signal at the right kerb of every road lane ending at a signalled junction, facing its traffic."""
    ends = [i for i in town.road_lane_ids if town.junctions[town.junction[i]].signalled]
    pos, heading = town.polyline.pose(np.array(ends), town.length[ends])
    right = np.stack([-np.sin(heading), np.cos(heading)], -1)
    position = pos + right * (town.road_half_width - town.lane_width / 2 + 1.0)
    return TrafficLights(position, heading + np.pi, np.arange(len(ends)) % 3)


def scene(
    town: Town, raster: MapRaster, n_agents: int, t: float, rng: np.random.Generator, radius: float = np.inf
) -> WorldSnapshot:
    """The ego ``t`` m along a lane towards a signalled crossing, ``n_agents`` agents within ``radius`` m.

    Half the agents are vehicles on lane centrelines (junction connectors included), half pedestrians
    on sidewalk pixels, uniformly over the town or, with a finite ``radius``, crowded around the ego.
    """
    lane = next(i for i in town.road_lane_ids if town.junctions[town.junction[i]].signalled)
    ego_pos, ego_heading = town.polyline.pose(np.array([lane]), np.array([t % town.length[lane]]))
    near_road = np.flatnonzero(np.linalg.norm(town.polyline.points - ego_pos, axis=1) <= radius)
    cars = rng.choice(near_road, n_agents // 2)
    walk_rows, walk_cols = np.nonzero(raster.classes == SIDEWALK)
    sidewalk = np.asarray(raster.origin) + (np.stack([walk_cols, walk_rows], -1) + 0.5) * raster.resolution
    near_walk = np.flatnonzero(np.linalg.norm(sidewalk - ego_pos, axis=1) <= radius)
    walkers = sidewalk[rng.choice(near_walk, n_agents - n_agents // 2)]
    return WorldSnapshot(
        time=0.0,
        ego=_agents(ego_pos, ego_heading, (4.5, 1.9, 1.5), rng),
        vehicles=_agents(town.polyline.points[cars], town.polyline.heading[cars], (4.5, 1.9, 1.5), rng),
        pedestrians=_agents(walkers, rng.uniform(-np.pi, np.pi, len(walkers)), (0.6, 0.6, 1.7), rng),
        lights=_signals(town),
    )


def time_sensor(sensor, raster: MapRaster, snapshots: list[WorldSnapshot]) -> dict[str, float]:
    """Median milliseconds per ``render`` over ``snapshots`` (after one warm-up frame).

    ``cpu_ms`` is this process's CPU time (what the code costs, single-threaded); ``wall_ms`` also
    holds what other processes on a shared CPU took from it; ``best_wall_ms`` is the fastest frame.
    """
    sensor.render(raster, snapshots[0])
    timed = harness.interleaved({"render": lambda i: sensor.render(raster, snapshots[i])}, len(snapshots))
    times = timed["render"]
    return {
        "cpu_ms": round(times.median_cpu_ms, 3),
        "wall_ms": round(times.median_wall_ms, 3),
        "best_wall_ms": round(min(times.wall_ms), 3),
    }


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--frames", type=int, default=100, help="frames timed per setting")
    parser.add_argument("--agents", type=int, nargs="+", default=[10, 120, 250], help="agent counts")
    parser.add_argument("--crowd-radius", type=float, default=40.0, help="m; the crowded (worst case) rows")
    args = parser.parse_args()
    harness.set_threads(args.threads)
    cv2.setNumThreads(args.threads)

    town = get_town(DEFAULT_TOWN)
    with harness.Stopwatch() as watch:
        raster = rasterize(town.network, sidewalk_width=town.sidewalk_width)
    raster_ms = watch.cpu_ms
    coloured_raster(raster)
    sensors = {name: SENSORS.build(cfg) for name, cfg in SENSOR_CONFIGS.items()}
    rows = []
    for radius in (np.inf, args.crowd_radius):
        for n in args.agents:
            rng = np.random.default_rng(n)
            snapshots = [scene(town, raster, n, 1.0 * k, rng, radius) for k in range(args.frames)]
            row = {"agents": n, "placed_within_m": None if np.isinf(radius) else radius}
            row.update({name: time_sensor(s, raster, snapshots) for name, s in sensors.items()})
            rows.append(row)
            print(row)

    result = {
        "benchmark": "render_speed",
        "town": {
            "config": DEFAULT_TOWN,
            "road_length_m": town.road_length_m,
            "lanes": town.n_lanes,
            "lights": len(_signals(town).heading),
            "raster_shape": raster.classes.shape,
            "resolution_m": raster.resolution,
        },
        "rasterize_ms": round(raster_ms, 1),
        "sensors": SENSOR_CONFIGS,
        "rows": rows,
        "threads": args.threads,
        "load_average_1min": round(os.getloadavg()[0], 2),  # other processes sharing the CPU
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, opencv {cv2.__version__}",
    }
    harness.write(args.out, "render_speed", result, markdown(result))


def _cell(times: dict[str, float]) -> str:
    return f"{times['cpu_ms']:.2f} / {times['wall_ms']:.2f} ({times['best_wall_ms']:.2f})"


def markdown(result: dict) -> str:
    """The results as a short markdown page (the table the docs quote)."""
    town = result["town"]
    lines = [
        "# Sensor render speed (1 CPU thread, ms per frame)",
        "",
        f"Town: the sim's default {town['config']}: {town['road_length_m']:.0f} m of road, "
        f"{town['lights']} traffic lights, raster {town['raster_shape']} at {town['resolution_m']} m/px,",
        f"rasterized in {result['rasterize_ms']:.0f} ms of CPU time.",
        f"Machine: {result['machine']}; 1-min load average {result['load_average_1min']} during the run.",
        "Command: `python benchmarks/render_speed.py`. Agents are half vehicles, half pedestrians, placed",
        "over the whole town, or all within the given radius of the ego (the crowded worst case).",
        "",
        "Each cell: median CPU ms per frame / median wall ms (best wall ms).",
        "",
    ]
    lines += harness.table(
        ("agents", "placed within", "front camera 320x180", "bev 128x128"),
        [
            (row["agents"], "town" if row["placed_within_m"] is None else f"{row['placed_within_m']:.0f} m",
             _cell(row["front_camera"]), _cell(row["bev"]))
            for row in result["rows"]
        ],
    )  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
