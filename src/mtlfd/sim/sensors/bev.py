"""The heading-aligned bird's-eye view (``SENSORS["bev"]``)."""

from __future__ import annotations

import cv2
import numpy as np

from mtlfd.registries import SENSORS
from mtlfd.sim.sensors.common import (
    CLASS_COLOURS,
    EGO_COLOUR,
    LAMP_COLOURS,
    ONE,
    SHIFT,
    axes,
    check_positive,
    coloured_raster,
    ego_pose,
    footprints,
    raster_to_world,
)
from mtlfd.sim.state import (
    GREEN,
    OFFROAD,
    Agents,
    MapRaster,
    TrafficLights,
    WorldSnapshot,
)

#: Metres beside a signal's dot at which a lit turn arrow's green dot is drawn.
ARROW_DOT_M = 1.2


# ---------------------------------------------------------------------------------- bird's-eye view
@SENSORS.register("bev")
class BirdsEyeView:
    """A top-down view that turns with the ego: ego heading up, the driver's right on the image right.

    One ``cv2.warpAffine`` of the coloured raster, then every agent as a filled rotated rectangle
    (its own colour; the ego in :data:`EGO_COLOUR`) and every signal as a dot of its state's colour
    (plus a green dot on the turn's side per lit turn arrow).

    Args:
        size: image side in pixels (square).
        metres: side of the viewed square (m).
        ahead: how far the view centre lies ahead of the ego, as a fraction of ``metres`` (0 = ego
            at the centre; 0.3 puts the ego 30 % of the view below the centre).
    """

    def __init__(self, size: int = 128, metres: float = 40.0, ahead: float = 0.3) -> None:
        check_positive(("size",), size=size, metres=metres)
        if not -0.5 < ahead < 0.5:
            raise ValueError(f"bev 'ahead' must be in (-0.5, 0.5) so the ego stays in view, got {ahead}")
        self.size, self.metres, self.ahead = int(size), float(metres), float(ahead)
        self.scale = self.size / self.metres  # px per m

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, 3) of the frames."""
        return (self.size, self.size, 3)

    def world_to_image(self, snapshot: WorldSnapshot) -> np.ndarray:
        """2x3 affine: world metres (x, y, 1) -> image pixels (column, row) for this ego pose."""
        position, heading = ego_pose(snapshot)
        forward, right = axes(np.float64(heading))
        centre = position + self.ahead * self.metres * forward
        mid = (self.size - 1) / 2
        rows = np.array([self.scale * right, -self.scale * forward])  # (2, 2)
        return np.concatenate([rows, (np.array([mid, mid]) - rows @ centre)[:, None]], axis=1)

    def render(self, raster: MapRaster, snapshot: WorldSnapshot) -> np.ndarray:
        """Draws the top-down view around the ego in ``snapshot``: (size, size, 3) uint8 RGB."""
        affine = self.world_to_image(snapshot)
        frame = cv2.warpAffine(
            coloured_raster(raster),
            affine @ raster_to_world(raster),
            (self.size, self.size),
            flags=cv2.INTER_LINEAR,  # nearest would drop 1-px lane lines when the view is coarser
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=CLASS_COLOURS[OFFROAD],
        )
        for agents in (snapshot.pedestrians, snapshot.vehicles):
            self._draw_agents(frame, affine, agents, np.asarray(agents.color, np.uint8).reshape(-1, 3))
        self._draw_lights(frame, affine, snapshot.lights)
        ego_colours = np.broadcast_to(np.array(EGO_COLOUR, np.uint8), (len(snapshot.ego), 3))
        self._draw_agents(frame, affine, snapshot.ego, ego_colours)
        return frame

    def _in_view(
        self, affine: np.ndarray, position: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (N, 2) of ``position`` and which lie within ``margin`` px of the image."""
        uv = np.asarray(position, float).reshape(-1, 2) @ affine[:, :2].T + affine[:, 2]
        keep = np.all((uv > -margin) & (uv < self.size + margin), axis=1)
        return uv, keep

    def _draw_agents(
        self, frame: np.ndarray, affine: np.ndarray, agents: Agents, colours: np.ndarray
    ) -> None:
        """Filled rotated rectangles for the agents in view."""
        if not len(agents):
            return
        margin = self.scale * float(np.max(np.hypot(agents.length, agents.width)))
        _, keep = self._in_view(affine, agents.position, margin)
        index = np.flatnonzero(keep)
        feet = footprints(
            agents.position[index], agents.heading[index], agents.length[index], agents.width[index]
        )
        pixels = np.round((feet @ affine[:, :2].T + affine[:, 2]) * ONE).astype(np.int32)
        for poly, colour in zip(pixels, colours[index], strict=True):
            cv2.fillConvexPoly(frame, poly, tuple(int(c) for c in colour), cv2.LINE_AA, SHIFT)

    def _draw_lights(self, frame: np.ndarray, affine: np.ndarray, lights: TrafficLights) -> None:
        """A dot in the ball's colour at each signal in view, and a green dot beside it per lit arrow.

        A lit left (right) arrow is drawn 1.2 m to the approaching driver's left (right) of the ball;
        the head faces the driver, so the driver's left is the head's right.
        """
        radius = max(round(0.6 * self.scale * ONE), ONE)
        heading = np.asarray(lights.heading, float)
        drivers_left = np.stack([-np.sin(heading), np.cos(heading)], axis=-1).reshape(-1, 2)
        arrows = lights.lit_arrows()
        position = np.asarray(lights.position, float).reshape(-1, 2)
        dots = [(position, np.asarray(lights.state, np.int64), np.ones(len(position), bool))]
        for col, side in enumerate((1.0, -1.0)):
            dots.append(
                (position + side * ARROW_DOT_M * drivers_left, np.full(len(position), GREEN), arrows[:, col])
            )
        for where, state, lit in dots:
            uv, keep = self._in_view(affine, where, margin=2)
            keep &= lit
            for (u, v), k in zip(np.round(uv[keep] * ONE).astype(int), state[keep], strict=True):
                cv2.circle(frame, (int(u), int(v)), radius, LAMP_COLOURS[int(k)], -1, cv2.LINE_AA, SHIFT)
