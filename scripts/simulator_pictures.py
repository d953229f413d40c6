"""Pictures of the simulator for the docs: the town map and a strip of sensor frames along an expert drive.

    .venv/bin/python scripts/simulator_pictures.py                 # docs/img/town_map.png, sensor_strip.png
    .venv/bin/python scripts/simulator_pictures.py --seed 0 --frames 240

``town_map.png``: the default town's semantic raster (road, sidewalk, lane and centre lines), its
traffic lights (coloured by their state at the start), the NPC vehicles and pedestrians at the start,
and the expert's route in magenta from the start (circle) to where the episode ended (square).
``sensor_strip.png``: 6 frames evenly spread over the same episode, each the front camera (320x180)
next to the bird's-eye view, captioned with time, speed and command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from mtlfd.names import COMMANDS
from mtlfd.paths import REPO_ROOT
from mtlfd.sim.config import SimConfig, get_raster
from mtlfd.sim.rollout import StepRecord, demonstrate
from mtlfd.sim.sensors import LAMP_COLOURS, coloured_raster
from mtlfd.sim.state import MapRaster, WorldSnapshot
from mtlfd.sim.world import World

ROUTE_COLOUR = (230, 0, 200)
MAP_WIDTH_PX = 1600
TILES = 6


def _to_map(raster: MapRaster, xy: np.ndarray, scale: float) -> np.ndarray:
    """World metres (N, 2) -> integer map pixels at ``scale`` map px per raster px."""
    return np.round(raster.world_to_pixel(np.asarray(xy).reshape(-1, 2)) * scale).astype(np.int32)


def town_map(raster: MapRaster, start: WorldSnapshot, route: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB map of the town with lights, agents at the start and the ego's route (N, 2) m."""
    scale = min(1.0, MAP_WIDTH_PX / raster.classes.shape[1])
    picture = cv2.resize(coloured_raster(raster), None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    px_per_m = scale / raster.resolution

    def dots(xy: np.ndarray, colours, radius_m: float, ring: bool = False) -> None:
        radius = max(2, round(radius_m * px_per_m))
        for p, colour in zip(_to_map(raster, xy, scale), colours, strict=True):
            if ring:  # a black ring tells a signal from a car of the same colour
                cv2.circle(picture, (int(p[0]), int(p[1])), radius + 2, (0, 0, 0), -1, cv2.LINE_AA)
            cv2.circle(picture, (int(p[0]), int(p[1])), radius, tuple(map(int, colour)), -1, cv2.LINE_AA)

    dots(start.pedestrians.position, [(250, 150, 0)] * len(start.pedestrians), 0.5)
    dots(start.vehicles.position, start.vehicles.color, 1.2)
    dots(start.lights.position, [LAMP_COLOURS[int(s)] for s in start.lights.state], 1.0, ring=True)
    path = _to_map(raster, route, scale)
    cv2.polylines(picture, [path], False, ROUTE_COLOUR, 3, cv2.LINE_AA)
    cv2.circle(picture, tuple(map(int, path[0])), 9, ROUTE_COLOUR, -1, cv2.LINE_AA)
    cv2.rectangle(picture, tuple(map(int, path[-1] - 8)), tuple(map(int, path[-1] + 8)), ROUTE_COLOUR, -1)
    _caption(picture, "mtlfd town: road, sidewalk, lane lines, traffic lights (start state), route (magenta)")
    return picture


def _caption(image: np.ndarray, text: str) -> None:
    """White text on a dark band at the top-left of ``image`` (in place)."""
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.rectangle(image, (0, 0), (w + 8, h + 8), (20, 20, 20), -1)
    cv2.putText(image, text, (4, h + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)


def sensor_strip(records: list[StepRecord]) -> np.ndarray:
    """Rows of (front camera | bird's-eye view) tiles, two per row, captioned."""
    tiles = []
    for record in records:
        height = record.rgb.shape[0]
        bev = cv2.resize(record.bev, (height, height), interpolation=cv2.INTER_NEAREST)
        tile = np.concatenate([record.rgb, bev], axis=1)
        _caption(tile, f"t={record.time:5.1f}s  v={record.speed:4.1f}m/s  {COMMANDS[record.command]}")
        tiles.append(np.pad(tile, ((2, 2), (2, 2), (0, 0)), constant_values=255))
    if len(tiles) % 2:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[i : i + 2], axis=1) for i in range(0, len(tiles), 2)]
    return np.concatenate(rows, axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3, help="episode seed (3: a red light, then a left turn)")
    parser.add_argument("--frames", type=int, default=200, help="recorded frames to drive (at record_hz)")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "docs" / "img")
    args = parser.parse_args()

    cfg = SimConfig.from_mapping({})
    raster = get_raster(cfg.town)
    start = World(cfg, args.seed).snapshot()  # the episode's world before the first step
    records = list(demonstrate(cfg, args.seed, max_frames=args.frames))
    route = np.array([r.ego_pose[:2] for r in records])
    picks = np.linspace(0, len(records) - 1, TILES).round().astype(int)
    args.out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out / "town_map.png"), town_map(raster, start, route)[..., ::-1])
    cv2.imwrite(str(args.out / "sensor_strip.png"), sensor_strip([records[i] for i in picks])[..., ::-1])
    print(
        f"{len(records)} frames ({records[-1].done_reason}); wrote {args.out}/town_map.png, sensor_strip.png"
    )


if __name__ == "__main__":
    main()
