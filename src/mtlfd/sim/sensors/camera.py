"""The front pinhole camera (``SENSORS["front_camera"]``): ground, agents as boxes, signal heads."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from mtlfd.registries import SENSORS
from mtlfd.sim.sensors.common import (
    CLASS_COLOURS,
    DIM_LAMP,
    FOG_START,
    HEAD_BOTTOM,
    HEAD_COLOUR,
    HEAD_TOP,
    HEAD_WIDTH,
    LAMP_COLOURS,
    LAMP_RADIUS,
    NEAR_PLANE,
    ONE,
    POLE_COLOUR,
    POLE_HEIGHT,
    POLE_WIDTH,
    SHIFT,
    SKY_HORIZON,
    SKY_TOP,
    SUN,
    SUPERSAMPLE,
    SUPERSAMPLE_BEYOND_M,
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
    RED,
    YELLOW,
    Agents,
    MapRaster,
    TrafficLights,
    WorldSnapshot,
)


@dataclass(frozen=True)
class _Part:
    """One box of an agent's body, in fractions of the agent's length, width and height.

    Attributes:
        offset: centre shift along the heading (fraction of length, + = forward).
        length, width: size (fractions).
        bottom, top: vertical extent (fractions of height).
        tint: RGB mixed into the agent's colour with weight ``mix`` (glass, skin, trousers).
    """

    offset: float
    length: float
    width: float
    bottom: float
    top: float
    tint: tuple[int, int, int] = (0, 0, 0)
    mix: float = 0.0


#: A car: the body, then a glass cabin set back on it. Parts are drawn in this order (bottom to top).
VEHICLE_PARTS = (
    _Part(0.0, 1.0, 1.0, 0.0, 0.6),
    _Part(-0.08, 0.5, 0.88, 0.6, 1.0, tint=(40, 52, 64), mix=0.7),
)
#: A pedestrian: dark legs, a torso in the agent's colour, a head.
PEDESTRIAN_PARTS = (
    _Part(0.0, 0.5, 0.7, 0.0, 0.5, tint=(44, 44, 60), mix=0.7),
    _Part(0.0, 1.0, 1.0, 0.5, 0.84),
    _Part(0.0, 0.45, 0.45, 0.86, 1.0, tint=(196, 158, 128), mix=1.0),
)


def _agent_major(values: np.ndarray, n: int, k: int) -> np.ndarray:
    """Broadcasts per-agent x per-part values to (n, k, ...) and flattens them to (n * k, ...)."""
    values = np.asarray(values)
    tail = values.shape[2:]
    return np.broadcast_to(values, (n, k, *tail)).reshape(n * k, *tail)


@dataclass(frozen=True)
class _Boxes:
    """N upright boxes: footprint, vertical extent (m), colour; ``lamp`` >= 0 marks a signal head's state.

    ``arrows`` (N, 2) are a signal head's lit green left / right turn arrows (False elsewhere).

    ``anchor`` is the centre of the object a box belongs to: boxes sort far to near by their anchor, and
    the boxes of one object keep their listed order (bottom to top), which is the right occlusion order
    for a camera above the lower part.
    """

    position: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    colour: np.ndarray
    lamp: np.ndarray
    arrows: np.ndarray
    anchor: np.ndarray

    @staticmethod
    def of_agents(agents: Agents, parts: tuple[_Part, ...]) -> _Boxes:
        """``len(parts)`` boxes per agent, agent-major."""
        n, k = len(agents), len(parts)
        centre = np.asarray(agents.position, float).reshape(n, 1, 2)
        heading = np.asarray(agents.heading, float)[:, None]
        length, width, height = (
            np.asarray(v, float)[:, None] for v in (agents.length, agents.width, agents.height)
        )
        frac = {
            f: np.array([getattr(p, f) for p in parts])
            for f in ("offset", "length", "width", "bottom", "top")
        }
        forward, _ = axes(heading)
        mix = np.array([p.mix for p in parts])[None, :, None]
        tint = np.array([p.tint for p in parts], float)[None]
        colour = (1 - mix) * np.asarray(agents.color, float).reshape(n, 1, 3) + mix * tint
        flat = functools.partial(_agent_major, n=n, k=k)
        return _Boxes(
            flat(centre + forward * (frac["offset"] * length)[..., None]),
            flat(heading),
            flat(frac["length"] * length),
            flat(frac["width"] * width),
            flat(frac["bottom"] * height),
            flat(frac["top"] * height),
            flat(colour).astype(np.uint8),
            np.full(n * k, -1, np.int64),
            np.zeros((n * k, 2), bool),
            flat(centre),
        )

    @staticmethod
    def of_lights(lights: TrafficLights) -> _Boxes:
        """Two boxes per signal: the pole, then the head (which carries the lamps)."""
        k = len(lights.heading)
        position = np.repeat(np.asarray(lights.position, float).reshape(k, 2), 2, axis=0)
        heading = np.repeat(np.asarray(lights.heading, float), 2)
        is_head = np.tile([False, True], k)
        size = np.where(is_head, HEAD_WIDTH, POLE_WIDTH)
        return _Boxes(
            position,
            heading,
            size,
            size,
            np.where(is_head, HEAD_BOTTOM, 0.0),
            np.where(is_head, HEAD_TOP, POLE_HEIGHT),
            np.where(is_head[:, None], HEAD_COLOUR, POLE_COLOUR).astype(np.uint8),
            np.where(is_head, np.repeat(np.asarray(lights.state, np.int64), 2), -1),
            np.repeat(lights.lit_arrows(), 2, axis=0) & is_head[:, None],
            position,
        )

    @staticmethod
    def concat(*parts: _Boxes) -> _Boxes:
        """All boxes of ``parts``, in order."""
        return _Boxes(*(np.concatenate([getattr(p, f) for p in parts]) for f in _Boxes.__dataclass_fields__))

    def select(self, index: np.ndarray) -> _Boxes:
        """The boxes at ``index``, in that order."""
        return _Boxes(*(getattr(self, f)[index] for f in _Boxes.__dataclass_fields__))


# ------------------------------------------------------------------------------------ front camera
@SENSORS.register("front_camera")
class FrontCamera:
    """A pinhole camera at driver height looking along the ego heading.

    The ground is the coloured map raster warped by the homography of the ground plane
    (``cv2.warpPerspective``; far rows supersampled), fading into haze towards ``max_range``; sky
    above the horizon. Vehicles, pedestrians and traffic lights are upright boxes drawn as projected
    filled polygons, far to near by object centre (painter's algorithm: right for separate road
    users; two long objects side by side may overlap wrongly), so nearer objects hide farther ones.
    Objects beyond ``max_range`` or outside the field of view are culled first, objects fade into
    the same haze as the ground as they near ``max_range``, and faces crossing the camera plane are
    clipped.

    Args:
        width, height: image size in pixels.
        fov_deg: horizontal field of view (degrees), in (0, 180).
        mount_height: camera height above the ground (m).
        mount_forward: camera position ahead of the ego centre (m).
        pitch_deg: downward tilt of the camera (degrees; positive looks down).
        max_range: objects farther than this (m) are not drawn; the ground is haze there.
    """

    def __init__(
        self,
        width: int = 320,
        height: int = 180,
        fov_deg: float = 100.0,
        mount_height: float = 1.3,
        mount_forward: float = 0.5,
        pitch_deg: float = 8.0,
        max_range: float = 60.0,
    ) -> None:
        check_positive(
            ("width", "height"), width=width, height=height, mount_height=mount_height, max_range=max_range
        )
        if not 0 < fov_deg < 180:
            raise ValueError(f"front camera fov_deg must be in (0, 180) degrees, got {fov_deg}")
        if not -90 < pitch_deg < 90:
            raise ValueError(f"front camera pitch_deg must be in (-90, 90) degrees, got {pitch_deg}")
        self.width, self.height = int(width), int(height)
        self.mount_height, self.mount_forward = float(mount_height), float(mount_forward)
        self.max_range = float(max_range)
        self.half_fov = math.radians(fov_deg) / 2
        self.focal = (self.width / 2) / math.tan(self.half_fov)  # px
        self.centre = ((self.width - 1) / 2, (self.height - 1) / 2)
        pitch = math.radians(pitch_deg)
        # camera frame (x right, y down, z forward) from the level frame: tilt down by `pitch`
        self._tilt = np.array(
            [[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]]
        )
        self._intrinsics = np.array(
            [[self.focal, 0, self.centre[0]], [0, self.focal, self.centre[1]], [0, 0, 1]]
        )
        self._ground_row = self._first_ground_row(pitch)
        near_rows = np.flatnonzero(self._row_distance(pitch) <= SUPERSAMPLE_BEYOND_M)
        self._split_row = int(max(near_rows[0], self._ground_row)) if len(near_rows) else self.height
        self._background, self._fog = self._sky_and_fog(pitch)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, 3) of the frames."""
        return (self.height, self.width, 3)

    def render(self, raster: MapRaster, snapshot: WorldSnapshot) -> np.ndarray:
        """Draws the view of the ego in ``snapshot`` over ``raster``: (H, W, 3) uint8 RGB."""
        position, heading = ego_pose(snapshot)
        forward, right = axes(np.float64(heading))
        eye = position + self.mount_forward * forward
        frame = self._background.copy()
        self._draw_ground(frame, raster, eye, forward, right)
        boxes = _Boxes.concat(
            _Boxes.of_agents(snapshot.vehicles, VEHICLE_PARTS),
            _Boxes.of_agents(snapshot.pedestrians, PEDESTRIAN_PARTS),
            _Boxes.of_lights(snapshot.lights),
        )
        self._draw_boxes(frame, boxes, eye, forward, right)
        return frame

    def project(self, snapshot: WorldSnapshot, points: np.ndarray) -> np.ndarray:
        """Image positions (N, 2) = (column, row) in px of world points (N, 3) = (x, y, z up) in m.

        The same projection the frames are drawn with, for overlays and checks; NaN for points behind
        the camera.
        """
        position, heading = ego_pose(snapshot)
        forward, right = axes(np.float64(heading))
        world_to_camera = self._world_to_camera(position + self.mount_forward * forward, forward, right)
        camera = np.asarray(points, float).reshape(-1, 3) @ world_to_camera[:, :3].T + world_to_camera[:, 3]
        uv = camera @ self._intrinsics.T
        with np.errstate(divide="ignore", invalid="ignore"):
            pixels = uv[:, :2] / uv[:, 2:3]
        pixels[camera[:, 2] <= NEAR_PLANE] = np.nan
        return pixels

    # ---- static parts
    def _first_ground_row(self, pitch: float) -> int:
        """The first image row below the horizon (rows above it see only sky)."""
        horizon = self.centre[1] - self.focal * math.tan(pitch)
        return int(np.clip(math.floor(horizon) + 1, 0, self.height))

    def _row_distance(self, pitch: float) -> np.ndarray:
        """Ground distance (m, ahead of the camera) seen by each image row; inf at and above the horizon."""
        rows = np.arange(self.height, dtype=float)
        depression = pitch + np.arctan((rows - self.centre[1]) / self.focal)
        with np.errstate(divide="ignore"):
            distance = np.where(
                depression > 0, self.mount_height / np.tan(np.maximum(depression, 1e-9)), np.inf
            )
        return distance

    def _sky_and_fog(self, pitch: float) -> tuple[np.ndarray, np.ndarray]:
        """The sky gradient image (H, W, 3) and the per-row haze weight (H, 1, 1) of the ground."""
        horizon_row = max(self._ground_row, 1)
        t = np.clip(np.arange(self.height) / horizon_row, 0, 1)[:, None]
        sky = (1 - t) * np.array(SKY_TOP) + t * np.array(SKY_HORIZON)
        background = np.broadcast_to(sky[:, None, :], self.shape).astype(np.uint8)
        fog = self._haze(self._row_distance(pitch))
        return np.ascontiguousarray(background), fog[:, None, None].astype(np.float32)

    def _haze(self, distance: np.ndarray) -> np.ndarray:
        """Weight (0 to 1) of the haze colour at ``distance`` m: objects fade out instead of popping out."""
        start = FOG_START * self.max_range
        return np.clip((distance - start) / (self.max_range - start), 0.0, 1.0)

    # ---- ground
    def _world_to_camera(self, eye: np.ndarray, forward: np.ndarray, right: np.ndarray) -> np.ndarray:
        """3x4 matrix: world (x, y, z up, 1) -> camera (x right, y down, z forward), in metres."""
        level = np.array(
            [
                [right[0], right[1], 0.0, -right @ eye],
                [0.0, 0.0, -1.0, self.mount_height],
                [forward[0], forward[1], 0.0, -forward @ eye],
            ]
        )
        return self._tilt @ level

    def _draw_ground(
        self, frame: np.ndarray, raster: MapRaster, eye: np.ndarray, forward: np.ndarray, right: np.ndarray
    ) -> None:
        """Warps the coloured raster onto the rows below the horizon, then fades the far rows into haze.

        Far rows see metres of ground each, so one bilinear sample per pixel would flicker as the ego
        moves (dashes and kerbs popping in and out); rows beyond :data:`SUPERSAMPLE_BEYOND_M` are
        drawn :data:`SUPERSAMPLE` times taller and averaged down (``INTER_AREA``).
        """
        top, split = self._ground_row, self._split_row
        if top >= self.height:
            return
        ground = self._intrinsics @ self._world_to_camera(eye, forward, right)[:, [0, 1, 3]]  # z = 0
        to_image = ground @ raster_to_world(raster)  # raster pixel -> image (column, row, 1)
        picture = coloured_raster(raster)
        if split > top:
            s = SUPERSAMPLE
            rows = np.array([[1.0, 0, 0], [0, s, -s * top + 0.5 * s - 0.5], [0, 0, 1]])  # row -> sub-row
            tall = self._warp(picture, rows @ to_image, (split - top) * s)
            frame[top:split] = cv2.resize(tall, (self.width, split - top), interpolation=cv2.INTER_AREA)
        shift = np.array([[1.0, 0, 0], [0, 1, -split], [0, 0, 1]])
        frame[split:] = self._warp(picture, shift @ to_image, self.height - split)
        hazy = top + int(np.count_nonzero(self._fog[top:] > 0))
        band = frame[top:hazy].astype(np.float32)
        frame[top:hazy] = (band + self._fog[top:hazy] * (np.float32(SKY_HORIZON) - band)).astype(np.uint8)

    def _warp(self, picture: np.ndarray, homography: np.ndarray, rows: int) -> np.ndarray:
        """``rows`` x width image of ``picture`` seen through ``homography``; off-raster is off-road."""
        return cv2.warpPerspective(
            picture,
            homography,
            (self.width, rows),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=CLASS_COLOURS[OFFROAD],
        )

    # ---- objects
    def _visible(self, boxes: _Boxes, eye: np.ndarray, forward: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Indices of boxes within range and the horizontal field of view, far to near."""
        delta = boxes.position - eye
        ahead, across = delta @ forward, delta @ right
        radius = 0.5 * np.hypot(boxes.length, boxes.width)
        distance = np.hypot(ahead, across)
        anchor_distance = np.linalg.norm(boxes.anchor - eye, axis=1)
        # distance from the box centre to the frustum's side planes (negative = inside)
        outside = np.abs(across) * math.cos(self.half_fov) - ahead * math.sin(self.half_fov)
        keep = (distance <= self.max_range + radius) & (ahead > -radius) & (outside <= radius)
        index = np.flatnonzero(keep)
        return index[np.argsort(-anchor_distance[index], kind="stable")]

    def _draw_boxes(
        self, frame: np.ndarray, boxes: _Boxes, eye: np.ndarray, forward: np.ndarray, right: np.ndarray
    ) -> None:
        """Draws the visible faces of each box (and lamps of signal heads), painter's order."""
        order = self._visible(boxes, eye, forward, right)
        if not len(order):
            return
        boxes = boxes.select(order)
        feet = footprints(boxes.position, boxes.heading, boxes.length, boxes.width)  # (N, 4, 2)
        n = len(order)
        corners = np.concatenate(
            [
                np.concatenate([feet, np.broadcast_to(boxes.bottom[:, None, None], (n, 4, 1))], -1),
                np.concatenate([feet, np.broadcast_to(boxes.top[:, None, None], (n, 4, 1))], -1),
            ],
            axis=1,
        )  # (N, 8, 3): bottom FL FR RR RL, then top
        world_to_camera = self._world_to_camera(eye, forward, right)
        camera = corners @ world_to_camera[:, :3].T + world_to_camera[:, 3]
        side_normals = _side_normals(boxes.heading)  # (N, 4, 2)
        visible = np.concatenate(
            [
                np.einsum("nkd,nkd->nk", side_normals, eye[None, None, :] - feet) > 0,
                (boxes.top < self.mount_height)[:, None],  # the top face, seen from above
            ],
            axis=1,
        )  # (N, 5)
        shade = np.concatenate([0.62 + 0.3 * np.clip(side_normals @ SUN, 0, None), np.ones((n, 1))], axis=1)
        haze = self._haze(np.linalg.norm(boxes.anchor - eye, axis=1))[:, None, None]
        shaded = boxes.colour[:, None, :] * shade[..., None]
        colours = (shaded + haze * (np.array(SKY_HORIZON) - shaded)).astype(int).tolist()  # (N, 5, 3)
        crossing = (camera[..., 2] < NEAR_PLANE).any(axis=1)  # boxes cut by the near plane: clip per face
        faces = camera[:, _FACES]  # (N, 5, 4, 3)
        pixels = self._project(np.where(crossing[:, None, None, None], 1.0, faces))  # (N, 5, 4, 2)
        for i in range(n):
            for k in np.flatnonzero(visible[i]):
                if crossing[i]:
                    self._fill_clipped(frame, faces[i, k], colours[i][k])
                else:
                    cv2.fillConvexPoly(frame, pixels[i, k], colours[i][k], cv2.LINE_AA, SHIFT)
            if boxes.lamp[i] >= 0 and visible[i, 0]:
                self._draw_lamps(frame, camera[i], int(boxes.lamp[i]), boxes.arrows[i])

    def _fill_clipped(self, frame: np.ndarray, face: np.ndarray, colour: list[int]) -> None:
        """Fills a convex face (K, 3) in camera metres after clipping it at the near plane."""
        face = _clip_near(face, NEAR_PLANE)
        if len(face) >= 3:
            cv2.fillConvexPoly(frame, self._project(face), colour, cv2.LINE_AA, SHIFT)

    def _project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera points (z > 0) -> (..., 2) int32 fixed-point pixel coordinates."""
        uv = points @ self._intrinsics.T
        uv = uv[..., :2] / uv[..., 2:3]
        return np.round(np.clip(uv, -1e5, 1e5) * ONE).astype(np.int32)

    def _draw_lamps(self, frame: np.ndarray, head: np.ndarray, state: int, arrows: np.ndarray) -> None:
        """Three lamps (red, yellow, green from the top) on the front face of a signal head (8, 3).

        A lit turn arrow (``arrows``: left, right) replaces the dark green ball by a green arrow
        pointing that way, as a protected turn shows while the ball is red.
        """
        front_bottom, front_top = 0.5 * (head[0] + head[1]), 0.5 * (head[4] + head[5])
        for slot, lamp_state in enumerate((RED, YELLOW, GREEN)):
            centre = front_top + (slot + 0.5) / 3 * (front_bottom - front_top)
            if centre[2] <= NEAR_PLANE:
                continue
            if lamp_state == GREEN and arrows.any():
                self._draw_arrows(frame, head, centre, arrows)
                continue
            ((u, v),) = self._project(centre[None])
            radius = round(self.focal * LAMP_RADIUS / centre[2] * ONE)
            colour = LAMP_COLOURS[lamp_state] if lamp_state == state else DIM_LAMP
            cv2.circle(frame, (int(u), int(v)), max(radius, ONE // 2), colour, -1, cv2.LINE_AA, SHIFT)

    def _draw_arrows(
        self, frame: np.ndarray, head: np.ndarray, centre: np.ndarray, arrows: np.ndarray
    ) -> None:
        """Green left / right arrows around a lamp slot's ``centre`` (camera metres) on a head (8, 3).

        The head faces the driver, so its own right side (corner FR, ``head[1]``) is the driver's left.
        Both arrows lit: two smaller ones side by side, their bases at the slot's centre.
        """
        half = LAMP_RADIUS * (0.7 if arrows.all() else 1.0)  # half the arrow's length and height
        offset = half if arrows.all() else 0.5 * LAMP_RADIUS  # its middle, from the slot's centre
        to_left, up = head[1] - head[0], head[4] - head[0]
        to_left, up = (v / max(float(np.linalg.norm(v)), 1e-9) for v in (to_left, up))
        for pointing, lit in zip((1.0, -1.0), arrows, strict=True):
            if lit:
                middle = centre + pointing * offset * to_left
                tip_dir, up_dir = pointing * half * to_left, half * up
                triangle = np.stack([middle + tip_dir, middle - tip_dir + up_dir, middle - tip_dir - up_dir])
                if (triangle[:, 2] > NEAR_PLANE).all():
                    colour = LAMP_COLOURS[GREEN]
                    cv2.fillConvexPoly(frame, self._project(triangle), colour, cv2.LINE_AA, SHIFT)


#: Corner indices (into bottom FL FR RR RL, top FL FR RR RL) of a box's faces: front, right, rear, left, top.
_FACES = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]])


@SENSORS.register("focus_camera")
class FocusCamera:
    """The front camera with a focus view beside it: one frame, the wide view left, the focus view right.

    InterFuser's "focus view" (Shao et al., 2022) as one observation: the right half is a narrow-FOV
    camera at the same mount and pitch, so a lead car 20 m ahead spans ~12 px there against ~5 px in
    the 128-px, 100-degree wide view. The default ``focus_fov_deg`` (51 degrees at 128 px per view) is
    exactly the native-resolution centre crop of the paper's 320-px, 100-degree camera:
    ``2 atan(tan(fov / 2) * view_width / 320)``. Encoders take the views apart again
    (``encoder=split_views``); every other part of the pipeline sees one ``height x width`` frame.

    Args:
        width: the frame's width in pixels, two views of ``width / 2`` each (even).
        height: image height in pixels.
        fov_deg: the wide (left) view's horizontal field of view (degrees), in (0, 180).
        focus_fov_deg: the focus (right) view's horizontal field of view (degrees), in (0, fov_deg).
        mount_height, mount_forward, pitch_deg, max_range: both views', as in :class:`FrontCamera`.

    Raises:
        ValueError: an odd width, or a focus view not narrower than the wide one.
    """

    def __init__(
        self,
        width: int = 256,
        height: int = 72,
        fov_deg: float = 100.0,
        focus_fov_deg: float = 51.0,
        mount_height: float = 1.3,
        mount_forward: float = 0.5,
        pitch_deg: float = 8.0,
        max_range: float = 60.0,
    ) -> None:
        if int(width) % 2:
            raise ValueError(f"focus camera width must be even (two views side by side), got {width}")
        if not 0 < focus_fov_deg < fov_deg:
            raise ValueError(
                f"focus camera focus_fov_deg must be in (0, fov_deg={fov_deg}) degrees, got {focus_fov_deg}"
            )
        mount = {"mount_height": mount_height, "mount_forward": mount_forward, "pitch_deg": pitch_deg}
        self.wide = FrontCamera(int(width) // 2, height, fov_deg, max_range=max_range, **mount)
        self.focus = FrontCamera(int(width) // 2, height, focus_fov_deg, max_range=max_range, **mount)
        self.width, self.height = int(width), int(height)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, 3) of the frames, both views together."""
        return (self.height, self.width, 3)

    def render(self, raster: MapRaster, snapshot: WorldSnapshot) -> np.ndarray:
        """Draws both views of the ego in ``snapshot``: (H, W, 3) uint8 RGB, the focus view on the right."""
        views = (self.wide.render(raster, snapshot), self.focus.render(raster, snapshot))
        return np.concatenate(views, axis=1)

    def project(self, snapshot: WorldSnapshot, points: np.ndarray) -> np.ndarray:
        """Image positions (N, 2) of world points (N, 3) in the wide (left) view, as the front camera's."""
        return self.wide.project(snapshot, points)


def _side_normals(heading: np.ndarray) -> np.ndarray:
    """(N, 4, 2) outward normals of the faces FL-FR (front), FR-RR (right), RR-RL (rear), RL-FL (left)."""
    forward, right = axes(heading)
    return np.stack([forward, right, -forward, -right], axis=1)


def _clip_near(polygon: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (K, 3) to the half-space z >= ``near``."""
    inside = polygon[:, 2] >= near
    if inside.all():
        return polygon
    kept = []
    for a, b, a_in, b_in in zip(polygon, np.roll(polygon, -1, 0), inside, np.roll(inside, -1), strict=True):
        if a_in:
            kept.append(a)
        if a_in != b_in:
            t = (near - a[2]) / (b[2] - a[2])
            kept.append(a + t * (b - a))
    return np.array(kept).reshape(-1, 3)
