"""Draws a highway-env road network once into a semantic :class:`~mtlfd.sim.state.MapRaster`.

The raster is the static part of every sensor frame and the ground truth for "is this point on the
road / on the sidewalk" labels. Classes:

- ROAD: within ``width_at(s) / 2`` of a lane's centreline (every lane, junction connectors included);
- SIDEWALK: a band of ``sidewalk_width`` metres just outside the road's outer edge (junction
  interiors stay road because road pixels are never overwritten);
- STOP_LINE: across the end of each lane that enters a junction (its end node leads to 2+ roads);
- LANE_MARKING / CENTRE_LINE: each lane's ``line_types`` (dashed for ``STRIPED``, solid for
  ``CONTINUOUS`` / ``CONTINUOUS_LINE``). A line that a lane shares with an opposite-direction lane is
  the centre line of a two-way road; a line on the road's outer edge is drawn just inside the edge
  so that it stays on road pixels.

The frame is highway-env's (metres, x right, y down); a lane's lateral coordinate is positive to the
right of its direction of travel, so ``line_types[0]`` is its left line and ``line_types[1]`` its right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from mtlfd.sim.state import CENTRE_LINE, LANE_MARKING, ROAD, SIDEWALK, STOP_LINE, MapRaster

#: Painted line width (m) and dash pattern of STRIPED lines (m), as on European urban roads.
LINE_WIDTH_M = 0.15
DASH_LENGTH_M = 3.0
DASH_PERIOD_M = 6.0
#: Width (m) of the stop line painted across a lane where it enters a junction, and its gap to the lane end.
STOP_LINE_WIDTH_M = 0.4
STOP_LINE_SETBACK_M = 0.5
#: Spacing (m) of the samples along a curved lane; the chord error at radius R is step^2 / (8 R).
SAMPLE_STEP_M = 1.0
#: How far (m) beyond a lane's side line we look for a neighbouring lane.
PROBE_OFFSET_M = 0.5
PROBE_COUNT = 5
#: Gaps between junction connector lanes smaller than this (m^2), enclosed by road, are road too.
MAX_HOLE_M2 = 60.0
#: Fixed-point bits for sub-pixel polygon drawing in OpenCV.
_SHIFT = 2

# What lies across a lane's side line.
_OUTER, _SAME_DIRECTION, _OPPOSITE_DIRECTION = 0, 1, 2


def rasterize(
    network: RoadNetwork,
    resolution: float = 0.25,
    sidewalk_width: float = 3.0,
    margin: float = 10.0,
) -> MapRaster:
    """Draws ``network`` into a semantic raster.

    Args:
        network: the highway-env road network (StraightLane and CircularLane; other lane kinds are
            sampled through their generic ``position`` / ``local_coordinates``).
        resolution: metres per pixel.
        sidewalk_width: width (m) of the sidewalk band around the road.
        margin: extra metres around the network's bounding box (sidewalks included).

    Returns:
        The :class:`MapRaster`; ``class_at`` answers world-point queries.

    Raises:
        TypeError: if ``network`` is not a RoadNetwork.
        ValueError: on non-positive resolution, negative widths or an empty network.
    """
    _check_arguments(network, resolution, sidewalk_width, margin)
    lanes = network.lanes_list()
    # OpenCV fills the pixels under a polygon's edges too: inset by half a pixel so that a pixel is road
    # exactly when its centre is within width_at(s) / 2 of the centreline.
    outlines = [_lane_outline(lane, inset=0.5 * resolution) for lane in lanes]
    points = np.concatenate(outlines)
    pad = margin + sidewalk_width
    # Snap the origin to the pixel grid so that pixel edges fall on round world coordinates.
    origin = tuple(float(math.floor((points[:, i].min() - pad) / resolution) * resolution) for i in (0, 1))
    shape = (
        math.ceil((points[:, 1].max() + pad - origin[1]) / resolution),
        math.ceil((points[:, 0].max() + pad - origin[0]) / resolution),
    )
    frame = _PixelFrame(np.asarray(origin), resolution)

    road = np.zeros(shape, np.uint8)
    cv2.fillPoly(road, [frame.fixed(o) for o in outlines], 1, lineType=cv2.LINE_8, shift=_SHIFT)
    _fill_holes(road, MAX_HOLE_M2 / resolution**2)
    classes = np.where(road > 0, ROAD, 0).astype(np.uint8)
    classes[_sidewalk_band(road, sidewalk_width / resolution)] = SIDEWALK

    lines = _paint_lines(lanes, frame, shape)
    _paint_stop_lines(network, frame, lines)
    on_road = road > 0
    for value in (LANE_MARKING, CENTRE_LINE, STOP_LINE):
        classes[(lines == value) & on_road] = value
    return MapRaster(classes=classes, origin=origin, resolution=float(resolution))


def _check_arguments(network: RoadNetwork, resolution: float, sidewalk_width: float, margin: float) -> None:
    """Rejects bad input with one sentence before any drawing starts."""
    if not isinstance(network, RoadNetwork):
        raise TypeError(
            f"rasterize needs a highway-env RoadNetwork (e.g. town.network), got {type(network).__name__}"
        )
    if not resolution > 0:
        raise ValueError(f"raster resolution must be > 0 metres per pixel, got {resolution}")
    if sidewalk_width < 0 or margin < 0:
        raise ValueError(f"sidewalk_width and margin must be >= 0 m, got {sidewalk_width} and {margin}")
    if not network.lanes_list():
        raise ValueError("cannot rasterize a road network without lanes")


@dataclass(frozen=True)
class _PixelFrame:
    """World metres -> OpenCV drawing coordinates (pixel centres at integers, fixed point)."""

    origin: np.ndarray
    resolution: float

    def fixed(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) world points -> (N, 2) int32 fixed-point pixel coordinates for ``shift=_SHIFT``."""
        px = (np.asarray(xy) - self.origin) / self.resolution - 0.5
        return np.round(px * (1 << _SHIFT)).astype(np.int32)


def _samples(lane: AbstractLane, start: float, end: float) -> np.ndarray:
    """Longitudinal samples (m) from ``start`` to ``end``: just the ends for a straight lane, else dense."""
    if type(lane) is StraightLane:
        return np.array([start, end])
    count = max(2, math.ceil(abs(end - start) / SAMPLE_STEP_M) + 1)
    return np.linspace(start, end, count)


def _offset_curve(lane: AbstractLane, s: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """(N, 2) world points at longitudinal ``s`` and lateral ``lateral`` (m) of ``lane``."""
    return np.array([lane.position(float(a), float(b)) for a, b in zip(s, lateral, strict=True)])


def _half_widths(lane: AbstractLane, s: np.ndarray) -> np.ndarray:
    """Half the lane width (m) at each longitudinal sample."""
    return np.array([lane.width_at(float(a)) / 2 for a in s])


def _lane_outline(lane: AbstractLane, inset: float) -> np.ndarray:
    """The closed polygon (N, 2) of the lane surface narrowed by ``inset`` (m) on each side."""
    s = _samples(lane, 0.0, float(lane.length))
    half = _half_widths(lane, s) - inset
    left = _offset_curve(lane, s, -half)
    right = _offset_curve(lane, s, half)
    return np.concatenate([left, right[::-1]])


def _fill_holes(road: np.ndarray, max_area_px: float) -> None:
    """Marks as road (in place) the small non-road islands that road pixels enclose (junction interiors)."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats((road == 0).astype(np.uint8), connectivity=4)
    h, w = road.shape
    x, y, bw, bh, area = (stats[:, k] for k in range(5))
    touches_border = (x == 0) | (y == 0) | (x + bw == w) | (y + bh == h)
    for k in np.flatnonzero((area <= max_area_px) & ~touches_border):
        window = (slice(y[k], y[k] + bh[k]), slice(x[k], x[k] + bw[k]))  # only the hole's bounding box
        road[window][labels[window] == k] = 1


def _sidewalk_band(road: np.ndarray, width_px: float) -> np.ndarray:
    """Pixels within ``width_px`` of the road that are not road themselves."""
    if width_px <= 0:
        return np.zeros(road.shape, bool)
    distance = cv2.distanceTransform((road == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (distance > 0) & (distance <= width_px)


def _side_kinds(lanes: Sequence[AbstractLane], sides: Sequence[tuple[int, int]]) -> list[int]:
    """What lies across each ``(lane index, side)`` line (side 0 = left, 1 = right).

    Each line is probed at ``PROBE_COUNT`` points just beyond it; all probes are tested against every
    lane at once (one vectorised query per lane), and each line takes the majority answer: a lane
    running against it (a two-way road's centre line), a lane running with it, or nothing (outer edge).
    """
    if not sides:
        return []
    fractions = np.linspace(0.1, 0.9, PROBE_COUNT)
    points, headings, owner = [], [], []
    for index, side in sides:
        lane = lanes[index]
        s = fractions * lane.length
        lateral = (2 * side - 1) * (_half_widths(lane, s) + PROBE_OFFSET_M)
        points.append(_offset_curve(lane, s, lateral))
        headings.append([lane.heading_at(float(a)) for a in s])
        owner.append(np.full(PROBE_COUNT, index))
    points_arr, headings_arr, owner_arr = (
        np.concatenate(points),
        np.concatenate(headings),
        np.concatenate(owner),
    )
    opposite = np.zeros(len(points_arr), bool)
    same = np.zeros(len(points_arr), bool)
    for index, lane in enumerate(lanes):
        inside, heading = _inside(lane, points_arr)
        cos = np.cos(heading - headings_arr)
        inside &= owner_arr != index
        opposite |= inside & (cos < -0.5)
        same |= inside & (cos > 0.5)
    opposite_votes = opposite.reshape(-1, PROBE_COUNT).sum(1)
    same_votes = same.reshape(-1, PROBE_COUNT).sum(1)
    kinds = np.where(same_votes > opposite_votes, _SAME_DIRECTION, _OPPOSITE_DIRECTION)
    return np.where(2 * np.maximum(opposite_votes, same_votes) > PROBE_COUNT, kinds, _OUTER).tolist()


def _inside(lane: AbstractLane, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of ``points`` (P, 2) lie on ``lane``, and the lane heading (rad) at each point."""
    lon, lat = _local_coordinates(lane, points)
    on_span = (lon >= 0) & (lon <= lane.length)
    if type(lane) in (StraightLane, CircularLane):
        half = np.full(len(points), lane.width / 2)
    else:
        half = np.array([lane.width_at(float(s)) / 2 for s in np.clip(lon, 0, lane.length)])
    inside = on_span & (np.abs(lat) < half)
    return inside, _heading_at(lane, lon)


def _local_coordinates(lane: AbstractLane, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised ``lane.local_coordinates`` for straight and circular lanes; a loop otherwise."""
    if type(lane) is StraightLane:
        delta = points - lane.start
        return delta @ lane.direction, delta @ lane.direction_lateral
    if type(lane) is CircularLane:
        delta = points - lane.center
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        phi = lane.start_phase + (phi - lane.start_phase + np.pi) % (2 * np.pi) - np.pi
        radius = np.hypot(delta[:, 0], delta[:, 1])
        return lane.direction * (phi - lane.start_phase) * lane.radius, lane.direction * (
            lane.radius - radius
        )
    coords = np.array([lane.local_coordinates(p) for p in points], dtype=float).reshape(-1, 2)
    return coords[:, 0], coords[:, 1]


def _heading_at(lane: AbstractLane, lon: np.ndarray) -> np.ndarray:
    """Lane heading (rad) at longitudinal positions ``lon`` (m)."""
    if type(lane) is StraightLane:
        return np.full(len(lon), lane.heading)
    if type(lane) is CircularLane:
        return (
            lane.direction * np.clip(lon, 0, lane.length) / lane.radius
            + lane.start_phase
            + lane.direction * np.pi / 2
        )
    return np.array([lane.heading_at(float(s)) for s in np.clip(lon, 0, lane.length)])


def _line_pieces(lane: AbstractLane, line_type: int) -> list[tuple[float, float]]:
    """The longitudinal intervals (m) that carry paint for a line of ``line_type``."""
    if line_type == LineType.STRIPED:
        starts = np.arange(0.0, lane.length, DASH_PERIOD_M)
        return [(float(a), float(min(a + DASH_LENGTH_M, lane.length))) for a in starts]
    if line_type in (LineType.CONTINUOUS, LineType.CONTINUOUS_LINE):
        return [(0.0, float(lane.length))]
    return []


def _paint_lines(lanes: Sequence[AbstractLane], frame: _PixelFrame, shape: tuple[int, int]) -> np.ndarray:
    """A (H, W) uint8 image holding LANE_MARKING / CENTRE_LINE where paint is, 0 elsewhere."""
    lines = np.zeros(shape, np.uint8)
    thickness = max(1, round(LINE_WIDTH_M / frame.resolution))
    inset = 0.5 * max(LINE_WIDTH_M, frame.resolution)  # keeps an outer-edge line on road pixels
    painted = [
        (i, side)
        for i, lane in enumerate(lanes)
        for side in (0, 1)
        if _line_pieces(lane, lane.line_types[side])
    ]
    for (index, side), kind in zip(painted, _side_kinds(lanes, painted), strict=True):
        lane = lanes[index]
        sign = 2 * side - 1
        polylines = []
        for start, end in _line_pieces(lane, lane.line_types[side]):
            s = _samples(lane, start, end)
            half = _half_widths(lane, s) - (inset if kind == _OUTER else 0.0)
            polylines.append(frame.fixed(_offset_curve(lane, s, sign * half)))
        value = CENTRE_LINE if kind == _OPPOSITE_DIRECTION else LANE_MARKING
        cv2.polylines(lines, polylines, False, value, thickness, cv2.LINE_8, _SHIFT)
    return lines


def _paint_stop_lines(network: RoadNetwork, frame: _PixelFrame, lines: np.ndarray) -> None:
    """Paints STOP_LINE across the end of every lane that enters a junction (in place).

    A lane enters a junction when its end node fans out into two or more roads (highway-env's graph
    ``from -> to -> [lanes]``); a bend or a plain continuation has one, and gets no line.
    """
    thickness = max(1, round(STOP_LINE_WIDTH_M / frame.resolution))
    graph = network.graph
    entering = [
        lane
        for tos in graph.values()
        for to, ids in tos.items()
        if len(graph.get(to, {})) >= 2
        for lane in ids
    ]
    for lane in entering:
        s = max(0.0, lane.length - STOP_LINE_SETBACK_M - STOP_LINE_WIDTH_M / 2)
        half = lane.width_at(s) / 2
        ends = np.array([lane.position(s, -half), lane.position(s, half)])
        cv2.polylines(lines, [frame.fixed(ends)], False, STOP_LINE, thickness, cv2.LINE_8, _SHIFT)
