"""Plain-value snapshots that flow out of the simulator (no highway-env objects, no torch).

Frame: highway-env world coordinates in metres, x to the right and y DOWN the screen; a heading is
``atan2(dy, dx)`` in that frame, so a positive heading change is a right turn.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Semantic classes of the map raster (values of ``MapRaster.classes``).
OFFROAD, ROAD, SIDEWALK, LANE_MARKING, CENTRE_LINE, STOP_LINE = 0, 1, 2, 3, 4, 5

#: Traffic-light states.
GREEN, YELLOW, RED = 0, 1, 2


@dataclass(frozen=True)
class MapRaster:
    """The static town drawn once at ``resolution`` metres per pixel.

    Attributes:
        classes: (H, W) uint8 semantic classes (OFFROAD, ROAD, SIDEWALK, ...). Row = y, column = x.
        origin: world (x, y) in metres of the top-left corner of pixel (0, 0).
        resolution: metres per pixel.
    """

    classes: np.ndarray
    origin: tuple[float, float]
    resolution: float

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) world metres -> (..., 2) float pixel (column, row)."""
        return (np.asarray(xy, dtype=np.float64) - np.asarray(self.origin)) / self.resolution

    def class_at(self, xy: np.ndarray) -> np.ndarray:
        """Semantic class at world points (..., 2); OFFROAD outside the raster."""
        px = np.floor(self.world_to_pixel(xy)).astype(np.int64)
        h, w = self.classes.shape
        inside = (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h)
        out = np.full(px.shape[:-1], OFFROAD, dtype=np.uint8)
        out[inside] = self.classes[px[..., 1][inside], px[..., 0][inside]]
        return out


@dataclass(frozen=True)
class Agents:
    """N agents as arrays (vehicles or pedestrians).

    Attributes:
        position: (N, 2) float64 centre, metres.
        heading: (N,) radians.
        speed: (N,) m/s along the heading.
        length: (N,) metres along the heading; width: (N,) metres across it.
        height: (N,) metres (for the front camera's boxes).
        color: (N, 3) uint8 RGB.
    """

    position: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    color: np.ndarray

    @staticmethod
    def empty() -> Agents:
        """No agents."""
        z = np.zeros(0)
        return Agents(np.zeros((0, 2)), z, z, z, z, z, np.zeros((0, 3), np.uint8))

    def __len__(self) -> int:
        return len(self.heading)


@dataclass(frozen=True)
class TrafficLights:
    """K signal heads: where they stand, which way they face, what their lamps show.

    Attributes:
        position: (K, 2) metres.
        heading: (K,) radians, the direction the head faces (towards approaching traffic).
        state: (K,) GREEN/YELLOW/RED of the ball, i.e. of the straight-on movement.
        arrows: (K, 2) bool, a green left / right turn arrow lit: a protected turn that may go while
            the ball is red (``None``: no arrows).
    """

    position: np.ndarray
    heading: np.ndarray
    state: np.ndarray
    arrows: np.ndarray | None = None

    @staticmethod
    def empty() -> TrafficLights:
        """No signals."""
        return TrafficLights(np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int8))

    def lit_arrows(self) -> np.ndarray:
        """(K, 2) bool: the green left / right arrows that are lit (all False without arrows)."""
        if self.arrows is None:
            return np.zeros((len(self.heading), 2), bool)
        return np.asarray(self.arrows, bool).reshape(len(self.heading), 2)


@dataclass(frozen=True)
class WorldSnapshot:
    """Everything a sensor needs to draw one frame.

    Attributes:
        time: seconds since reset.
        ego: the ego vehicle as a 1-agent :class:`Agents`.
        vehicles: NPC vehicles.
        pedestrians: pedestrians (length = width ~0.6 m, height ~1.7 m).
        lights: traffic signals.
    """

    time: float
    ego: Agents
    vehicles: Agents
    pedestrians: Agents
    lights: TrafficLights = field(default_factory=TrafficLights.empty)
