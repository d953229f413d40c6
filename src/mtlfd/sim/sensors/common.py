"""What both sensors share: the map's colours, the lamp and agent colours, the geometry helpers."""

from __future__ import annotations

import weakref

import cv2
import numpy as np

from mtlfd.sim.state import (
    CENTRE_LINE,
    GREEN,
    LANE_MARKING,
    OFFROAD,
    RED,
    ROAD,
    SIDEWALK,
    STOP_LINE,
    YELLOW,
    MapRaster,
    WorldSnapshot,
)

#: RGB colour of each semantic class of the map raster.
CLASS_COLOURS: dict[int, tuple[int, int, int]] = {
    OFFROAD: (92, 124, 74),
    ROAD: (62, 62, 66),
    SIDEWALK: (168, 166, 158),
    LANE_MARKING: (232, 232, 232),
    CENTRE_LINE: (236, 190, 40),
    STOP_LINE: (240, 240, 240),
}
SKY_TOP, SKY_HORIZON = (110, 156, 212), (196, 212, 228)
EGO_COLOUR = (0, 230, 255)
#: Lit lamp colour per traffic-light state, and the dim colour of an unlit lamp.
LAMP_COLOURS = {RED: (255, 40, 30), YELLOW: (255, 200, 20), GREEN: (40, 230, 80)}
DIM_LAMP = (45, 45, 45)
#: Traffic-light geometry (m): a pole with a head of three lamps (red on top) on the face it points to.
POLE_HEIGHT, POLE_WIDTH = 3.3, 0.15
HEAD_BOTTOM, HEAD_TOP, HEAD_WIDTH = 2.3, 3.3, 0.4
LAMP_RADIUS = 0.12
POLE_COLOUR, HEAD_COLOUR = (120, 120, 124), (28, 28, 30)
#: Objects closer than this to the camera plane (m) are clipped; the ground fades into haze
#: from FOG_START (fraction of max_range) to max_range.
NEAR_PLANE = 0.1
FOG_START = 0.6
#: Ground rows farther than this (m) are rendered SUPERSAMPLE times taller and averaged (anti-aliasing).
SUPERSAMPLE_BEYOND_M = 7.0
SUPERSAMPLE = 8
#: Blur (m, Gaussian sigma) of the kerb and verge edges in the coloured raster.
EDGE_SOFTNESS_M = 0.2
#: Direction of sunlight in the ground plane, used to shade box sides (unit vector, world frame).
SUN = np.array([0.6, -0.8])
SHIFT = 4  # fixed-point bits for sub-pixel polygons
ONE = 1 << SHIFT


# --------------------------------------------------------------------------------------- raster colours
_colour_cache: dict[int, tuple[weakref.ref, np.ndarray]] = {}


def coloured_raster(raster: MapRaster) -> np.ndarray:
    """The (H, W, 3) uint8 RGB picture of ``raster``, computed once per raster and cached.

    The cache holds a weak reference, so a dropped raster frees its picture.
    """
    entry = _colour_cache.get(id(raster))
    if entry is not None and entry[0]() is raster:
        return entry[1]
    picture = _paint_classes(raster)
    _colour_cache[id(raster)] = (weakref.ref(raster), picture)
    weakref.finalize(raster, _colour_cache.pop, id(raster), None)
    return picture


def _paint_classes(raster: MapRaster) -> np.ndarray:
    """Colours the classes; kerbs and verges are softened, painted lines stay crisp.

    A camera a few metres from a kerb magnifies the raster's pixel staircase into visible teeth, so
    the road / sidewalk / off-road colours are blurred by :data:`EDGE_SOFTNESS_M`; the thin lines
    would wash out under the same blur and are drawn on top afterwards.
    """
    palette = np.zeros((256, 3), np.uint8)
    palette[:] = CLASS_COLOURS[OFFROAD]
    for cls, colour in CLASS_COLOURS.items():
        palette[cls] = colour
    surface = palette.copy()
    surface[[LANE_MARKING, CENTRE_LINE, STOP_LINE]] = CLASS_COLOURS[ROAD]
    picture = cv2.GaussianBlur(surface[raster.classes], (0, 0), EDGE_SOFTNESS_M / raster.resolution)
    lines = np.isin(raster.classes, [LANE_MARKING, CENTRE_LINE, STOP_LINE])
    picture[lines] = palette[raster.classes[lines]]
    return picture


def raster_to_world(raster: MapRaster) -> np.ndarray:
    """3x3 affine: raster pixel index (column, row), centre of the pixel -> world metres (x, y, 1)."""
    res = raster.resolution
    ox, oy = raster.origin
    return np.array([[res, 0.0, ox + 0.5 * res], [0.0, res, oy + 0.5 * res], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------------------------- geometry
def axes(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and right unit vectors (..., 2) for ``heading`` (rad) in the y-down world frame."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c, s], -1), np.stack([-s, c], -1)


def footprints(
    position: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray
) -> np.ndarray:
    """(N, 4, 2) ground corners of N rectangles: front-left, front-right, rear-right, rear-left (m)."""
    forward, right = axes(np.asarray(heading, float))
    f = forward * (np.asarray(length, float)[:, None] / 2)
    r = right * (np.asarray(width, float)[:, None] / 2)
    p = np.asarray(position, float)
    return np.stack([p + f - r, p + f + r, p - f + r, p - f - r], axis=1)


def ego_pose(snapshot: WorldSnapshot) -> tuple[np.ndarray, float]:
    """The ego's position (2,) and heading (rad); a snapshot must hold exactly one ego."""
    if len(snapshot.ego) != 1:
        raise ValueError(f"a sensor needs exactly one ego vehicle in the snapshot, got {len(snapshot.ego)}")
    return np.asarray(snapshot.ego.position[0], float), float(snapshot.ego.heading[0])


def check_positive(integers: tuple[str, ...] = (), **values: float) -> None:
    """Raises one ValueError naming the first setting that is not > 0 (or not whole, if in ``integers``)."""
    for name, value in values.items():
        if not value > 0 or (name in integers and int(value) != value):
            kind = "a positive integer" if name in integers else "> 0"
            raise ValueError(f"sensor setting '{name}' must be {kind}, got {value}")
