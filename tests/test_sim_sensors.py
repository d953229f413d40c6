"""Front camera and bird's-eye view: geometry (left/right, ahead/up, occlusion), culling and config errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import RoadNetwork

from mtlfd.registries import SENSORS
from mtlfd.registry import RegistryError
from mtlfd.sim.raster import rasterize
from mtlfd.sim.sensors import EGO_COLOUR, coloured_raster
from mtlfd.sim.state import RED, Agents, TrafficLights, WorldSnapshot

SIM_DEFAULT = Path(__file__).resolve().parents[1] / "conf" / "sim" / "default.yaml"
RED_CAR, BLUE_CAR = (220, 20, 20), (20, 20, 220)


@pytest.fixture(scope="module")
def raster():
    """A 200 m two-way east-west road (y = 0), one 4 m lane each way."""
    s, c, n = LineType.STRIPED, LineType.CONTINUOUS_LINE, LineType.NONE
    network = RoadNetwork()
    network.add_lane("w", "e", StraightLane((0, 2), (200, 2), 4.0, (s, c)))
    network.add_lane("e", "w", StraightLane((200, -2), (0, -2), 4.0, (n, c)))
    return rasterize(network)


@pytest.fixture(scope="module")
def grass():
    """A raster that is all off-road around the origin (one 1 m lane far away): geometry-only tests."""
    network = RoadNetwork()
    network.add_lane("a", "b", StraightLane((-200, -200), (-199, -200), 1.0, (LineType.NONE, LineType.NONE)))
    return rasterize(network, margin=300.0)


@pytest.fixture(scope="module")
def camera():
    return SENSORS.build({"type": "front_camera"})


@pytest.fixture(scope="module")
def bev():
    return SENSORS.build({"type": "bev"})


def agents(positions, heading=0.0, colour=RED_CAR, size=(4.5, 1.9, 1.5)) -> Agents:
    """Agents of one size (length, width, height in m) at ``positions`` (N, 2)."""
    pos = np.asarray(positions, float).reshape(-1, 2)
    n = len(pos)
    full = [np.full(n, float(v)) for v in (heading, 0.0, *size)]
    colours = np.broadcast_to(np.asarray(colour, np.uint8).reshape(-1, 3), (n, 3)).copy()
    return Agents(pos, *full, colours)


def join(*parts: Agents) -> Agents:
    """One Agents holding ``parts`` in order."""
    return Agents(*(np.concatenate([getattr(p, f) for p in parts]) for f in Agents.__dataclass_fields__))


def snapshot(ego=(50.0, 2.0), heading=0.0, vehicles=None, pedestrians=None, lights=None) -> WorldSnapshot:
    return WorldSnapshot(
        time=0.0,
        ego=agents([ego], heading),
        vehicles=vehicles if vehicles is not None else Agents.empty(),
        pedestrians=pedestrians if pedestrians is not None else Agents.empty(),
        lights=lights if lights is not None else TrafficLights.empty(),
    )


def ahead_of(ego, heading, forward: float, right: float) -> tuple[float, float]:
    """World point ``forward`` m ahead and ``right`` m to the driver's right of ``ego`` (y-down frame)."""
    f = np.array([np.cos(heading), np.sin(heading)])
    r = np.array([-np.sin(heading), np.cos(heading)])
    return tuple(np.asarray(ego) + forward * f + right * r)


def changed_columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Image columns where frames ``a`` and ``b`` differ."""
    return np.flatnonzero(np.any(a != b, axis=(0, 2)))


def mask_of(frame: np.ndarray, colour) -> np.ndarray:
    """Pixels of ``colour``'s hue, shaded or not: its dominant channel is > 90 and > 60 above the others."""
    dominant = int(np.argmax(colour))
    others = [k for k in range(3) if k != dominant]
    f = frame.astype(int)
    return (f[..., dominant] > 90) & np.all(f[..., [dominant]] - f[..., others] > 60, axis=-1)


# ------------------------------------------------------------------------------------------- camera
def test_camera_frame_has_the_configured_shape_and_is_not_blank(raster, camera):
    frame = camera.render(raster, snapshot())
    assert frame.shape == camera.shape == (180, 320, 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 20
    top, bottom = frame[0, 160].astype(int), frame[-1, 160].astype(int)
    assert top[2] > top[0]  # sky is blue at the top
    assert abs(bottom[0] - bottom[2]) < 15 and bottom.mean() < 100  # dark grey road under the car


def test_camera_frame_changes_as_the_ego_moves(raster, camera):
    a = camera.render(raster, snapshot(ego=(50.0, 2.0)))
    b = camera.render(raster, snapshot(ego=(51.5, 2.0)))
    c = camera.render(raster, snapshot(ego=(50.0, 2.0), heading=0.2))
    assert np.mean(a != b) > 0.01
    assert np.mean(a != c) > 0.05


@pytest.mark.parametrize("heading", [0.0, np.pi / 2, -2.0])
def test_vehicle_ahead_is_centred_and_vehicle_to_the_right_is_right_of_centre(grass, camera, heading):
    raster = grass
    ego = (30.0, 2.0)
    empty = camera.render(raster, snapshot(ego, heading))
    centre = camera.render(
        raster, snapshot(ego, heading, vehicles=agents([ahead_of(ego, heading, 10, 0)], heading))
    )
    right = camera.render(
        raster, snapshot(ego, heading, vehicles=agents([ahead_of(ego, heading, 10, 4)], heading))
    )
    left = camera.render(
        raster, snapshot(ego, heading, vehicles=agents([ahead_of(ego, heading, 10, -4)], heading))
    )
    cols = changed_columns(empty, centre)
    assert len(cols) > 10
    assert abs(cols.mean() - 159.5) < 8
    assert changed_columns(empty, right).mean() > 180
    assert changed_columns(empty, left).mean() < 140


def test_nearer_vehicle_hides_a_farther_one_whatever_the_array_order(raster, camera):
    near, far = (60.0, 2.0), (75.0, 2.0)
    alone = mask_of(camera.render(raster, snapshot(vehicles=agents([near], colour=RED_CAR))), RED_CAR).sum()
    assert alone > 200
    for order in ([near, far], [far, near]):
        colours = [RED_CAR if p == near else BLUE_CAR for p in order]
        frame = camera.render(raster, snapshot(vehicles=agents(order, colour=colours)))
        assert mask_of(frame, RED_CAR).sum() == alone  # nothing of the far car is drawn over the near one
        assert mask_of(frame, BLUE_CAR).sum() == 0  # same size, straight behind: fully hidden


def test_taller_far_object_shows_above_a_nearer_car(raster, camera):
    truck = agents([(80.0, 2.0)], colour=BLUE_CAR, size=(10.0, 2.5, 4.0))
    car = agents([(60.0, 2.0)], colour=RED_CAR)
    empty = camera.render(raster, snapshot())
    car_only = camera.render(raster, snapshot(vehicles=car))
    both = camera.render(raster, snapshot(vehicles=join(car, truck)))
    car_rows = np.flatnonzero(np.any(car_only != empty, axis=(1, 2)))
    truck_rows = np.flatnonzero(np.any(both != car_only, axis=(1, 2)))
    assert truck_rows.min() < car_rows.min()  # the truck's top rises above the car's roof
    car_pixels = cv2.erode(np.any(car_only != empty, axis=-1).astype(np.uint8), np.ones((3, 3))) > 0
    assert car_pixels.sum() > 100
    assert np.array_equal(both[car_pixels], car_only[car_pixels])  # the car is drawn over the truck


@pytest.mark.parametrize("position", [(35.0, 2.0), (50.0 + 70.0, 2.0), (50.0, 40.0)])
def test_objects_behind_beyond_range_or_outside_the_fov_are_not_drawn(raster, camera, position):
    # behind the ego, 70 m ahead (max_range 60 m), and 38 m to the right at 0 m ahead
    empty = camera.render(raster, snapshot())
    frame = camera.render(raster, snapshot(vehicles=agents([position])))
    np.testing.assert_array_equal(frame, empty)


def test_vehicle_alongside_the_camera_is_clipped_not_dropped(raster, camera):
    empty = camera.render(raster, snapshot())
    frame = camera.render(raster, snapshot(vehicles=agents([(50.5, 5.0)])))  # beside the ego, to its right
    cols = changed_columns(empty, frame)
    assert len(cols) > 0 and cols.min() > 160


def test_pedestrian_and_traffic_light_are_drawn(raster, camera):
    empty = camera.render(raster, snapshot())
    walker = agents([(62.0, 5.0)], colour=(250, 150, 0), size=(0.6, 0.6, 1.7))
    frame = camera.render(raster, snapshot(pedestrians=walker))
    assert 0 < len(changed_columns(empty, frame)) < 40  # thin

    facing_ego = TrafficLights(np.array([[65.0, 5.0]]), np.array([np.pi]), np.array([RED], np.int8))
    lit = camera.render(raster, snapshot(lights=facing_ego))
    assert mask_of(lit, (255, 40, 30)).sum() > 3
    facing_away = TrafficLights(np.array([[65.0, 5.0]]), np.array([0.0]), np.array([RED], np.int8))
    dark = camera.render(raster, snapshot(lights=facing_away))
    assert mask_of(dark, (255, 40, 30)).sum() == 0
    assert len(changed_columns(empty, dark)) > 0  # the pole and the back of the head still show


@pytest.mark.parametrize(
    ("cfg", "message"),
    [
        ({"fov_deg": 0.0}, "fov_deg"),
        ({"fov_deg": 180.0}, "fov_deg"),
        ({"fov_deg": -30.0}, "fov_deg"),
        ({"width": 0}, "width"),
        ({"width": 320.5}, "positive integer"),
        ({"height": -5}, "height"),
        ({"max_range": 0.0}, "max_range"),
        ({"pitch_deg": 90.0}, "pitch_deg"),
    ],
)
def test_bad_camera_config_raises_at_build_time(cfg, message):
    with pytest.raises(ValueError, match=message):
        SENSORS.build({"type": "front_camera", **cfg})


def test_unknown_sensor_lists_the_valid_names():
    with pytest.raises(RegistryError, match="bev, focus_camera, front_camera"):
        SENSORS.build({"type": "lidar"})


def test_snapshot_without_an_ego_is_rejected(raster, camera):
    bad = WorldSnapshot(0.0, Agents.empty(), Agents.empty(), Agents.empty())
    with pytest.raises(ValueError, match="exactly one ego"):
        camera.render(raster, bad)


# ---------------------------------------------------------------------------------------------- bev
def _pixels(frame: np.ndarray, colour) -> np.ndarray:
    """(K, 2) (row, col) of pixels exactly ``colour``."""
    return np.argwhere(np.all(frame == np.asarray(colour, np.uint8), axis=-1))


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5])
def test_bev_is_heading_aligned_with_the_ego_below_centre(raster, bev, heading):
    ego = (100.0, 2.0)
    ahead = agents([ahead_of(ego, heading, 10, 0)], heading, colour=RED_CAR)
    right = agents([ahead_of(ego, heading, 0, 5)], heading, colour=BLUE_CAR)
    pedestrians = agents(np.empty((0, 2)))
    vehicles = join(ahead, right)
    frame = bev.render(raster, snapshot(ego, heading, vehicles=vehicles, pedestrians=pedestrians))
    assert frame.shape == bev.shape == (128, 128, 3)
    ego_px, red_px, blue_px = _pixels(frame, EGO_COLOUR), _pixels(frame, RED_CAR), _pixels(frame, BLUE_CAR)
    assert len(ego_px) > 10 and len(red_px) > 10 and len(blue_px) > 10
    scale = 128 / 40.0
    expected_ego_row = 63.5 + 0.3 * 40.0 * scale  # the view centre is 12 m ahead of the ego
    assert ego_px[:, 0].mean() == pytest.approx(expected_ego_row, abs=1.5)
    assert ego_px[:, 1].mean() == pytest.approx(63.5, abs=1.5)
    assert red_px[:, 0].mean() == pytest.approx(expected_ego_row - 10 * scale, abs=1.5)  # ahead = up
    assert red_px[:, 1].mean() == pytest.approx(63.5, abs=1.5)
    assert blue_px[:, 1].mean() == pytest.approx(63.5 + 5 * scale, abs=1.5)  # right = right
    # the ego is drawn lengthwise along the image's vertical axis
    assert np.ptp(ego_px[:, 0]) > np.ptp(ego_px[:, 1])


def test_bev_shows_the_road_around_the_ego(raster, bev):
    frame = bev.render(raster, snapshot(ego=(100.0, 2.0), heading=0.0))
    picture = coloured_raster(raster)
    road_colour = picture[int((2.0 - raster.origin[1]) / raster.resolution), 400]
    # heading east: the road runs up the image; columns left and right of it are sidewalk / grass
    assert np.all(frame[5, 64] == road_colour)
    assert not np.all(frame[5, 5] == road_colour)


def test_bev_draws_a_lit_turn_arrow_as_a_green_dot_on_the_turns_side(raster, bev):
    def colour_columns(arrows, colour):
        light = TrafficLights(
            np.array([[56.0, 5.0]]), np.array([np.pi]), np.array([RED], np.int8), np.array([arrows])
        )
        return np.nonzero(mask_of(bev.render(raster, snapshot(lights=light)), colour))[1]

    green, red = (40, 230, 80), (255, 40, 30)
    assert len(colour_columns([False, False], green)) == 0
    ball = colour_columns([True, False], red).mean()
    assert colour_columns([True, False], green).mean() < ball < colour_columns([False, True], green).mean()


def test_bev_follows_size_and_rejects_bad_settings(raster):
    small = SENSORS.build({"type": "bev", "size": 64, "metres": 30.0, "ahead": 0.0})
    assert small.render(raster, snapshot()).shape == small.shape == (64, 64, 3)
    for cfg, message in [({"size": 0}, "size"), ({"metres": -1.0}, "metres"), ({"ahead": 0.6}, "ahead")]:
        with pytest.raises(ValueError, match=message):
            SENSORS.build({"type": "bev", **cfg})


def test_coloured_raster_is_cached_per_raster(raster):
    assert coloured_raster(raster) is coloured_raster(raster)


@pytest.mark.parametrize("name", ["rgb", "bev"])
def test_the_default_sim_config_sensors_build_and_render_their_shape(raster, name):
    cfg = yaml.safe_load(SIM_DEFAULT.read_text())["sensors"][name]
    sensor = SENSORS.build(cfg)
    frame = sensor.render(raster, snapshot())
    assert frame.shape == sensor.shape and frame.dtype == np.uint8
    if name == "rgb":
        assert sensor.shape == (cfg["height"], cfg["width"], 3)
    else:
        assert sensor.shape[:2] == (cfg["size"], cfg["size"])


def test_a_protected_turn_shows_a_green_arrow_pointing_its_way(raster, camera):
    def render(arrows):
        light = TrafficLights(
            np.array([[56.0, 5.0]]), np.array([np.pi]), np.array([RED], np.int8), np.array([arrows])
        )
        return camera.render(raster, snapshot(lights=light))

    green, red = (40, 230, 80), (255, 40, 30)
    plain, left, right = render([False, False]), render([True, False]), render([False, True])
    assert mask_of(plain, green).sum() == 0
    for frame in (left, right):
        assert mask_of(frame, red).sum() > 0  # the ball stays red for the straight-on movement
        assert mask_of(frame, green).sum() > 3
    left_cols, right_cols = (np.nonzero(mask_of(f, green))[1] for f in (left, right))
    assert left_cols.mean() < right_cols.mean()
    # the left arrow's tip is its narrowest column, on the left: fewer green rows there than at its base
    rows = mask_of(left, green).sum(axis=0)
    assert rows[left_cols.min()] <= rows[left_cols.max()]


def test_vehicle_fades_into_the_haze_as_it_nears_max_range(raster, camera):
    empty = camera.render(raster, snapshot())
    redness = []
    for distance in (20.0, 45.0, 55.0):
        frame = camera.render(raster, snapshot(vehicles=agents([(50.5 + distance, 2.0)], colour=RED_CAR)))
        changed = np.any(frame != empty, axis=-1)
        assert changed.sum() > 0
        pixels = frame[changed].astype(int)
        redness.append(np.median(pixels[:, 0] - pixels[:, 2]))
    assert redness[0] > redness[1] > redness[2]


def test_sensors_render_the_real_town_world_as_the_ego_drives():
    from mtlfd.sim.env import TownEnv

    env = TownEnv()  # the default town, 120 vehicles, 140 pedestrians, 320x180 camera + bev
    obs, _ = env.reset(seed=3)
    first_rgb, first_bev = obs["rgb"], env.render_sensor("bev")
    for _ in range(12):  # 2 s from standstill: ~5 m along a straight road
        obs, *_ = env.step(np.array([0.0, 0.6, 0.0], np.float32))
    assert obs["rgb"].shape == (180, 320, 3) and obs["rgb"].dtype == np.uint8
    assert first_rgb.std() > 20 and obs["rgb"].std() > 20
    assert np.mean(obs["rgb"] != first_rgb) > 0.02  # a frozen camera changes nothing (seen: 0.047)
    assert np.mean(env.render_sensor("bev") != first_bev) > 0.01  # a straight road: dashes and agents move
    assert len(_pixels(env.render_sensor("bev"), EGO_COLOUR)) > 10


def test_ground_and_objects_share_one_projection(raster, camera):
    snap = snapshot(ego=(50.0, 2.0), vehicles=agents([(70.0, 2.0)], colour=RED_CAR))
    frame = camera.render(raster, snap)
    empty = camera.render(raster, snapshot(ego=(50.0, 2.0)))
    yellow_dash, lane_centre = (61.5, 0.0, 0.0), (61.5, 2.0, 0.0)  # centre-line dashes cover x in [60, 63]
    (u1, v1), (u2, v2) = np.round(camera.project(snap, np.array([yellow_dash, lane_centre]))).astype(int)
    r, g, b = frame[v1, u1].astype(int)
    assert r > 150 and g > 120 and b < 90  # the yellow centre line lies where the camera projects it
    assert abs(int(frame[v2, u2, 0]) - int(frame[v2, u2, 2])) < 15  # grey road at the lane centre
    # the car's rear bottom edge (x = 70 - 4.5 / 2) sits on the ground row the projection predicts
    [[_, v_rear]] = camera.project(snap, np.array([(67.75, 2.0, 0.0)]))
    car_rows = np.flatnonzero(np.any(frame != empty, axis=(1, 2)))
    assert abs(car_rows.max() - v_rear) <= 1.5
    assert np.isnan(camera.project(snap, np.array([(40.0, 2.0, 0.0)]))).all()  # behind the camera


# ------------------------------------------------------------------------------------- focus camera
def _car_width_px(frame: np.ndarray) -> int:
    return len(np.flatnonzero(mask_of(frame, RED_CAR).any(axis=0)))


def test_focus_view_is_the_native_centre_crop_and_magnifies_the_lead(raster):
    focus = SENSORS.build({"type": "focus_camera", "width": 256, "height": 72})  # 51 deg focus view
    native = SENSORS.build({"type": "front_camera", "width": 320, "height": 180})  # the paper's camera
    ego = (50.0, 2.0)
    snap = snapshot(ego, vehicles=agents([ahead_of(ego, 0.0, 20, 0)]))
    frame = focus.render(raster, snap)
    assert frame.shape == focus.shape == (72, 256, 3)
    wide, zoom = frame[:, :128], frame[:, 128:]
    np.testing.assert_array_equal(wide, focus.wide.render(raster, snap))  # the left half is the wide view
    native_frame = native.render(raster, snap)
    lead = {"wide": _car_width_px(wide), "focus": _car_width_px(zoom), "native": _car_width_px(native_frame)}
    assert abs(lead["focus"] - lead["native"]) <= 1, lead  # the native 320-px camera's centre crop (16 px)
    assert lead["focus"] >= 1.8 * lead["wide"] > 0, lead  # 8 px in the 128-px, 100-degree view


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"width": 255}, "width must be even"),
        ({"focus_fov_deg": 100.0}, r"focus_fov_deg must be in \(0, fov_deg=100"),
    ],
)
def test_focus_camera_rejects_bad_settings(settings, message):
    with pytest.raises(ValueError, match=message):
        SENSORS.build({"type": "focus_camera", **settings})
