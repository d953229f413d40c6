"""The map raster: road, sidewalk, markings and centre lines drawn from hand-built highway-env networks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from highway_env.road.lane import CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from mtlfd.sim.raster import STOP_LINE_SETBACK_M, rasterize
from mtlfd.sim.state import CENTRE_LINE, LANE_MARKING, OFFROAD, ROAD, SIDEWALK, STOP_LINE

S, C, N = LineType.STRIPED, LineType.CONTINUOUS_LINE, LineType.NONE
W = 4.0  # lane width (m)


def two_way_road(network: RoadNetwork, start, end, name: str) -> None:
    """A two-way road from ``start`` to ``end`` (right-hand traffic): one lane each way, 2 * W wide."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = (end - start) / np.linalg.norm(end - start)
    right = np.array([-d[1], d[0]])
    network.add_lane(
        f"{name}a", f"{name}b", StraightLane(start + right * W / 2, end + right * W / 2, W, (S, C))
    )
    network.add_lane(
        f"{name}b", f"{name}a", StraightLane(end - right * W / 2, start - right * W / 2, W, (N, C))
    )


@pytest.fixture(scope="module")
def crossing():
    """An east-west road (y = 0, x in [0, 100]) crossed by a north-south road (x = 50, y in [-50, 50])."""
    network = RoadNetwork()
    two_way_road(network, (0, 0), (100, 0), "ew")
    two_way_road(network, (50, -50), (50, 50), "ns")
    return rasterize(network, resolution=0.25, sidewalk_width=3.0, margin=10.0)


def at(raster, x: float, y: float) -> int:
    return int(raster.class_at(np.array([x, y])))


def test_lane_centrelines_are_road(crossing):
    assert at(crossing, 20.0, 2.0) == ROAD  # eastbound lane centre
    assert at(crossing, 20.0, -2.0) == ROAD  # westbound lane centre
    assert at(crossing, 52.0, -30.0) == ROAD


def test_sidewalk_lies_just_outside_the_road_edge(crossing):
    edge = W  # the eastbound lane's outer edge is at y = +4 (y down = the driver's right)
    assert at(crossing, 20.0, edge + 0.2) == SIDEWALK
    assert at(crossing, 20.0, edge + 2.8) == SIDEWALK
    assert at(crossing, 20.0, edge + 3.3) == OFFROAD
    assert at(crossing, 20.0, -edge - 0.2) == SIDEWALK
    assert at(crossing, 20.0, -edge - 3.3) == OFFROAD


def test_far_away_is_offroad_inside_and_outside_the_raster(crossing):
    assert at(crossing, 20.0, 30.0) == OFFROAD  # inside the raster, between the roads
    assert at(crossing, -5000.0, 3.0) == OFFROAD  # outside the raster


def test_junction_interior_stays_road(crossing):
    # where the north-south road crosses the east-west road's sidewalk band, the road wins
    assert at(crossing, 52.0, W + 1.5) == ROAD
    assert at(crossing, 50.0 + W + 1.5, 2.0) == ROAD


def test_two_way_centre_line_is_dashed_and_yellow_class(crossing):
    xs = np.arange(5.0, 45.0, 0.25)
    classes = crossing.class_at(np.stack([xs, np.zeros_like(xs)], -1))
    assert (classes == CENTRE_LINE).mean() == pytest.approx(0.5, abs=0.1)  # 3 m dashes every 6 m
    assert set(np.unique(classes)) == {ROAD, CENTRE_LINE}


def test_outer_edge_line_is_a_solid_marking_on_the_road(crossing):
    xs = np.arange(5.0, 45.0, 0.25)
    classes = crossing.class_at(np.stack([xs, np.full_like(xs, W - 0.1)], -1))
    assert (classes == LANE_MARKING).all()


def test_line_between_same_direction_lanes_is_a_lane_marking_not_a_centre_line():
    network = RoadNetwork()
    network.add_lane("a", "b", StraightLane((0, 2), (60, 2), W, (C, S)))
    network.add_lane("a", "b", StraightLane((0, 6), (60, 6), W, (S, C)))
    raster = rasterize(network)
    xs = np.arange(1.0, 59.0, 0.25)
    classes = raster.class_at(np.stack([xs, np.full_like(xs, 4.0)], -1))
    assert LANE_MARKING in classes
    assert CENTRE_LINE not in classes


def test_curved_lane_is_sampled_along_its_arc():
    network = RoadNetwork()
    arc = CircularLane((0, 0), 20.0, 0.0, np.pi / 2, clockwise=True, width=W, line_types=(N, N))
    network.add_lane("a", "b", arc)
    raster = rasterize(network)
    mid = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
    assert at(raster, *(mid * 20.0)) == ROAD
    assert at(raster, *(mid * (20.0 + W / 2 - 0.2))) == ROAD
    assert at(raster, *(mid * (20.0 + W / 2 + 1.0))) == SIDEWALK
    assert at(raster, *(mid * 10.0)) == OFFROAD  # the arc's inside, beyond the sidewalk


def test_raster_frame_covers_network_and_margin(crossing):
    assert crossing.resolution == 0.25
    h, w = crossing.classes.shape
    extent_x = w * crossing.resolution
    assert extent_x == pytest.approx(100 + 2 * (3.0 + 10.0), abs=0.5)  # road ends + sidewalk + margin
    assert crossing.origin[0] == pytest.approx(-(3.0 + 10.0), abs=0.25)
    assert crossing.origin[1] == pytest.approx(-(50 + 3.0 + 10.0), abs=0.25)
    assert crossing.classes.dtype == np.uint8 and h > 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"resolution": 0.0}, "resolution"),
        ({"sidewalk_width": -1.0}, "sidewalk_width"),
        ({"margin": -2}, "margin"),
    ],
)
def test_bad_arguments_raise_one_clear_error(kwargs, message):
    network = RoadNetwork()
    two_way_road(network, (0, 0), (10, 0), "r")
    with pytest.raises(ValueError, match=message):
        rasterize(network, **kwargs)


def test_empty_network_is_rejected():
    with pytest.raises(ValueError, match="without lanes"):
        rasterize(RoadNetwork())


@pytest.fixture(scope="module")
def grid_town():
    """The default grid town (~2.5 km of road), its raster and the seconds rasterizing took."""
    from mtlfd.sim.town import build_grid_town

    town = build_grid_town(seed=0)
    start = time.perf_counter()
    raster = rasterize(town.network)
    return town, raster, time.perf_counter() - start


def test_grid_town_rasterizes_well_under_a_second(grid_town):
    town, _, elapsed = grid_town
    assert elapsed < 1.0, f"rasterizing {town.road_length_m:.0f} m of road took {elapsed:.2f} s"


def test_grid_town_raster_has_every_class_and_whole_crossings(grid_town):
    town, raster, _ = grid_town
    counts = np.bincount(raster.classes.ravel(), minlength=6)
    assert counts[ROAD] * raster.resolution**2 > town.road_length_m * 2 * town.lane_width * 0.9
    assert (
        counts[SIDEWALK] > 0
        and counts[CENTRE_LINE] > 0
        and counts[LANE_MARKING] > 0
        and counts[STOP_LINE] > 0
    )
    # the middle of every 4-way crossing is all road: no sidewalk islands in the gaps between connectors
    half = town.road_half_width - 0.2
    grid = np.stack(np.meshgrid(np.linspace(-half, half, 30), np.linspace(-half, half, 30)), -1).reshape(
        -1, 2
    )
    crossings = [j.centre for j in town.junctions if len(j.arms) == 4]
    assert crossings
    for centre in crossings:
        assert (raster.class_at(centre + grid) == ROAD).all()


def test_stop_line_where_a_lane_enters_a_junction_only():
    network = RoadNetwork()
    network.add_lane("a", "b", StraightLane((0, 2), (40, 2), W, (N, C)))  # enters junction b
    network.add_lane("b", "c", StraightLane((44, 2), (90, 2), W, (N, C)))  # b -> c: straight on
    network.add_lane("b", "d", StraightLane((42, 6), (42, 50), W, (N, C)))  # b -> d: a right turn
    raster = rasterize(network)
    assert at(raster, 40.0 - STOP_LINE_SETBACK_M - 0.2, 2.0) == STOP_LINE
    assert at(raster, 30.0, 2.0) == ROAD
    # c and d lead nowhere: their lanes end without a stop line
    assert at(raster, 90.0 - STOP_LINE_SETBACK_M - 0.2, 2.0) == ROAD
    assert at(raster, 42.0, 50.0 - STOP_LINE_SETBACK_M - 0.2) == ROAD


def test_something_other_than_a_road_network_is_rejected():
    with pytest.raises(TypeError, match="RoadNetwork"):
        rasterize({"lanes": []})
