"""Behaviour of the sensor suite on hand-placed scenes: occlusion without leaks, heights, LiDAR geometry,
traffic-light colours and config errors."""
from __future__ import annotations

import numpy as np
import pytest

from dos_envs.sensors import CAMERA_NAMES, SensorSuite
from dos_envs.sensors.palette import ACTOR_COLOURS, GROUND_REFLECTIVITY, Look
from dos_envs.simulation.scene import Actors, ActorKind, Ground, LightState, RoadMap, Scene

CAR = dict(kind=ActorKind.CAR, length=4.5, width=1.8, height=1.5)
TRUCK = dict(kind=ActorKind.TRUCK, length=10.0, width=2.6, height=3.8)
PARKED = dict(CAR, parked=True)
CHILD = dict(kind=ActorKind.PEDESTRIAN, length=0.5, width=0.5, height=1.2)
ADULT = dict(CHILD, height=1.8)


def street() -> RoadMap:
    """A straight east-west street: 2 lanes each way, centre line, parking lanes, sidewalks."""
    roadmap = RoadMap.blank(-60.0, 160.0, -30.0, 30.0)
    strip = lambda y0, y1, ground: roadmap.paint_polygon(  # noqa: E731
        np.array([[-60.0, y0], [160.0, y0], [160.0, y1], [-60.0, y1]]), ground
    )
    strip(-8.0, 8.0, Ground.ROAD)
    strip(-0.15, 0.15, Ground.LANE_MARK)
    strip(-5.0, -3.0, Ground.PARKING)
    strip(-11.0, -8.0, Ground.SIDEWALK)
    strip(8.0, 11.0, Ground.SIDEWALK)
    return roadmap


def scene_with(*actors: dict, ego_position=(0.0, 0.0), ego_heading: float = 0.0) -> Scene:
    rows = [dict(a, id=i + 1) for i, a in enumerate(actors)]
    return Scene(0.0, np.asarray(ego_position, float), ego_heading, np.zeros(2), actors=Actors.from_rows(rows))


def at(template: dict, x: float, y: float, **extra) -> dict:
    return dict(template, position=(x, y), **extra)


def assert_same_observation(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture(scope="module")
def suite() -> SensorSuite:
    return SensorSuite()


@pytest.fixture(scope="module")
def roadmap() -> RoadMap:
    return street()


def test_observation_matches_space(suite, roadmap):
    obs = suite.observe(scene_with(at(CAR, 15, 0), at(TRUCK, 30, -3.5)), roadmap)
    assert set(obs) == {*CAMERA_NAMES, "lidar", "lidar_mask"}
    assert suite.observation_space.contains(obs)
    assert obs["front"].shape == (224, 224, 3) and obs["rear"].shape == (128, 128, 3)


def test_car_hidden_behind_truck_leaves_no_trace(suite, roadmap):
    truck, hidden = at(TRUCK, 20, 0), at(CAR, 35, 0)
    obs, visible = suite.observe_with_visibility(scene_with(truck, hidden), roadmap)
    assert visible.tolist() == [True, False]

    without, visible_without = suite.observe_with_visibility(scene_with(truck), roadmap)
    assert_same_observation(obs, without)
    assert visible_without.tolist() == [True]
    moved_but_hidden, _ = suite.observe_with_visibility(scene_with(truck, at(CAR, 40, 0.3, heading=0.3)), roadmap)
    assert_same_observation(obs, moved_but_hidden)

    out_in_the_open, visible_open = suite.observe_with_visibility(scene_with(truck, at(CAR, 35, 5.0)), roadmap)
    assert visible_open.tolist() == [True, True]
    for key in ("front", "focus", "lidar"):
        assert not np.array_equal(obs[key], out_in_the_open[key]), key
    assert suite.visible(scene_with(truck, hidden)).tolist() == [True, False]


def test_car_does_not_hide_truck_top(suite, roadmap):
    car, truck = at(CAR, 12, 0), at(TRUCK, 30, 0)
    obs, visible = suite.observe_with_visibility(scene_with(car, truck), roadmap)
    assert visible.tolist() == [True, True]
    front = obs["front"]
    truck_hue = ACTOR_COLOURS[Look.TRUCK].astype(float)
    # Truck pixels: a positive multiple of the truck colour (shading only scales brightness).
    pixel = front.reshape(-1, 3).astype(float)
    scale = pixel @ truck_hue / (truck_hue @ truck_hue)
    is_truck = (np.abs(pixel - scale[:, None] * truck_hue).max(axis=1) < 3) & (scale > 0.2)
    rows = np.flatnonzero(is_truck.reshape(front.shape[:2]).any(axis=1))
    assert rows.size > 0
    horizon = front.shape[0] // 2
    assert rows.min() < horizon  # the truck's top shows above the car, which stays below the horizon
    lidar_on_truck = obs["lidar_mask"].astype(bool) & (obs["lidar"][:, 2] > 2.0) & (obs["lidar"][:, 0] > 24)
    assert lidar_on_truck.any()


def test_child_between_parked_cars_hidden_from_low_viewpoint(roadmap):
    parked = [at(PARKED, 12.0, -4.2), at(PARKED, 21.0, -4.2)]  # gap from x = 14.25 to 18.75
    child_in_gap = at(CHILD, 16.5, -4.5)  # the near car covers every line of sight from the mounts
    default_rig = SensorSuite()
    assert default_rig.visible(scene_with(*parked, child_in_gap)).tolist() == [True, True, False]
    # The same child, stepped out into the lane, is seen...
    assert default_rig.visible(scene_with(*parked, at(CHILD, 16.5, -1.5))).tolist() == [True, True, True]
    # ... and so is the child in the gap from a high viewpoint (it is hidden by height, not by chance).
    high = SensorSuite({name: {"mount": (1.3, 0.0, 8.0)} for name in ("front", "left", "right", "focus")})
    assert high.visible(scene_with(*parked, child_in_gap)).tolist() == [True, True, True]
    # An adult in the same gap shows its head over the 1.5 m roofs to the 1.6 m cameras.
    cameras_only = SensorSuite({"lidar": {"enabled": False}})
    assert cameras_only.visible(scene_with(*parked, at(ADULT, 16.5, -4.5))).tolist() == [True, True, True]


def test_lidar_ground_returns_on_flat_ground(roadmap):
    channels, steps = 32, 360
    lidar = SensorSuite(
        {**{name: {"enabled": False} for name in CAMERA_NAMES}, "lidar": {"points": channels * steps, "azimuth_steps": steps}}
    )
    obs = lidar.observe(scene_with(ego_position=(20.0, 3.0), ego_heading=0.7), roadmap)
    points = obs["lidar"][obs["lidar_mask"].astype(bool)]
    np.testing.assert_allclose(points[:, 2], 0.0, atol=1e-6)
    elevation = np.radians(np.linspace(-30.0, 10.0, channels))
    expected = 2.5 / np.tan(-elevation[elevation < 0])
    expected = expected[np.hypot(expected, 2.5) <= 50.0]
    measured = np.hypot(points[:, 0], points[:, 1])
    nearest = np.abs(measured[:, None] - expected[None, :]).min(axis=1)
    np.testing.assert_array_less(nearest, 1e-3 * measured)
    assert points.shape[0] == expected.size * steps  # one return per beam of every ground-reaching channel
    np.testing.assert_allclose(np.sort(np.unique(np.round(measured, 3))), np.sort(np.round(expected, 3)), atol=2e-3)
    intensity = points[:, 3]
    assert np.isin(intensity, GROUND_REFLECTIVITY).all()
    for ground in (Ground.ROAD, Ground.LANE_MARK, Ground.SIDEWALK):  # the street's classes all return
        assert (intensity == GROUND_REFLECTIVITY[ground]).any()


def test_lidar_keeps_a_deterministic_subset_when_full(roadmap):
    small = SensorSuite({"lidar": {"points": 1000}})
    scene = scene_with(at(TRUCK, 20, 0), at(CAR, 10, 4))
    a, b = small.observe(scene, roadmap), small.observe(scene, roadmap)
    assert a["lidar_mask"].sum() == 1000
    np.testing.assert_array_equal(a["lidar"], b["lidar"])
    azimuth = np.arctan2(a["lidar"][:, 1], a["lidar"][:, 0])
    assert azimuth.min() < -2.5 and azimuth.max() > 2.5  # spread over the sweep, not one sector


@pytest.mark.parametrize("state, lamp", [(LightState.RED, Look.LAMP_RED), (LightState.GREEN, Look.LAMP_GREEN)])
def test_traffic_light_lamp_colour_in_focus_view_at_40m(suite, roadmap, state, lamp):
    light = at(dict(kind=ActorKind.TRAFFIC_LIGHT, length=0.4, width=0.4, height=5.0), 40.0, 1.0, light_state=state)
    focus = suite.observe(scene_with(light), roadmap)["focus"].reshape(-1, 3)
    colours = {tuple(c) for c in focus}
    assert tuple(ACTOR_COLOURS[lamp]) in colours
    other = Look.LAMP_GREEN if lamp == Look.LAMP_RED else Look.LAMP_RED
    assert tuple(ACTOR_COLOURS[other]) not in colours


def test_visibility_does_not_depend_on_world_pose():
    scene = scene_with(at(TRUCK, 20, 0), at(CAR, 35, 0), at(CAR, 35, 6), at(PARKED, 12, -4), at(CHILD, 15.5, -4))
    turn, shift = 2.1, np.array([300.0, -40.0])
    c, s = np.cos(turn), np.sin(turn)
    rotate = np.array([[c, -s], [s, c]])
    moved = scene_with(ego_position=shift, ego_heading=turn)
    moved.actors = scene.actors.subset(np.ones(len(scene.actors), bool))
    moved.actors.position = scene.actors.position @ rotate.T + shift
    moved.actors.heading = scene.actors.heading + turn
    suite = SensorSuite()
    assert suite.visible(scene).tolist() == suite.visible(moved).tolist() == [True, False, True, True, False]


def test_all_sensors_disabled_still_gives_visibility(roadmap):
    off = SensorSuite({name: {"enabled": False} for name in (*CAMERA_NAMES, "lidar")})
    assert len(off.observation_space.spaces) == 0
    scene = scene_with(at(TRUCK, 20, 0), at(CAR, 35, 0), at(CAR, -15, 0))
    obs, visible = off.observe_with_visibility(scene, roadmap)
    assert obs == {} and visible.tolist() == [True, False, True]


def test_only_enabled_sensors_are_observed(roadmap):
    rear_only = SensorSuite({**{name: {"enabled": False} for name in ("front", "left", "right", "focus", "lidar")}})
    assert list(rear_only.observation_space.spaces) == ["rear"]
    # The car ahead is visible to the default rig but not to a rear camera alone.
    assert rear_only.visible(scene_with(at(CAR, 15, 0), at(CAR, -15, 0))).tolist() == [False, True]


@pytest.mark.parametrize(
    "config, key, valid",
    [
        ({"front": {"width": 0}}, "front.width", "[1, 4096]"),
        ({"focus": {"height": 0}}, "focus.height", "[1, 4096]"),
        ({"left": {"fov": 180}}, "left.fov", "(0.0, 180.0)"),
        ({"rear": {"fov": 0.0}}, "rear.fov", "(0.0, 180.0)"),
        ({"lidar": {"channels": 0}}, "lidar.channels", "[1, 256]"),
        ({"lidar": {"points": 0}}, "lidar.points", "[1, "),
        ({"lidar": {"elevation_min": 5.0, "elevation_max": -5.0}}, "lidar.elevation_max", "[5.0, 90.0)"),
        ({"camera": {}}, "camera", "front, left, right, rear, focus, lidar"),
        ({"front": {"size": 3}}, "front.size", "width"),
    ],
)
def test_bad_config_raises_naming_key_and_range(config, key, valid):
    with pytest.raises(ValueError) as error:
        SensorSuite(config)
    assert f"'{key}'" in str(error.value) and valid in str(error.value)


def test_dashboard_composes_all_panels(suite, roadmap):
    from dos_envs.sensors.dashboard import dashboard_image

    scene = scene_with(at(TRUCK, 20, 0), at(CAR, 35, 0), at(CAR, 10, 4))
    obs, visible = suite.observe_with_visibility(scene, roadmap)
    bev = np.zeros((50, 50), dtype=np.float32)
    bev[20:30, 20:30] = 1.0
    image = dashboard_image(obs, scene, roadmap, visible, {"BEV label": bev})
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[0] >= 400 and image.shape[1] >= 800  # 2 rows of 4 panels
    assert (image.reshape(-1, 3) == (255, 0, 0)).all(axis=1).any()  # the hidden car's red marker


def test_ground_sampler_matches_roadmap_lookup(roadmap):
    from dos_envs.sensors.raycast import ground_under

    scene = scene_with(ego_position=(37.3, -2.1), ego_heading=2.4)
    ego_points = np.random.default_rng(0).uniform(-150, 150, size=(5000, 2))
    expected = roadmap.lookup(_ego_to_world(scene, ego_points))
    np.testing.assert_array_equal(ground_under(scene, roadmap, ego_points[:, 0], ego_points[:, 1]), expected)


def _ego_to_world(scene: Scene, points: np.ndarray) -> np.ndarray:
    c, s = np.cos(scene.ego_heading), np.sin(scene.ego_heading)
    return points @ np.array([[c, s], [-s, c]]) + scene.ego_position


def test_broad_phase_cast_matches_brute_force_edge_intersections():
    """The angular broad phase must never drop a (ray, box) pair, including spans across +-pi."""
    from dos_envs.simulation.geometry import box_corners
    from dos_envs.sensors.raycast import HorizontalRays, boxes_in_ego_frame

    rng = np.random.default_rng(1)
    rows = [dict(kind=ActorKind.CAR, position=rng.uniform(-40, 40, 2), heading=rng.uniform(-np.pi, np.pi),
                 length=rng.uniform(0.3, 12), width=rng.uniform(0.3, 3), height=1.5) for _ in range(60)]
    rows.append(dict(kind=ActorKind.CAR, position=(-1.0, 0.2), length=1.0, width=1.0, height=1.0))  # around a mount
    scene = scene_with(*rows)
    origin_choices = np.array([[1.3, 0.0], [-1.3, 0.0], [0.0, 0.0]])
    origins = origin_choices[rng.integers(0, 3, 3000)]
    angle = np.concatenate([rng.uniform(-np.pi, np.pi, 2990), [np.pi, -np.pi, 0.0, np.pi / 2, -np.pi / 2] * 2])
    directions = np.stack([np.cos(angle), np.sin(angle)], -1)
    ranges = rng.uniform(10, 60, 3000)
    boxes = boxes_in_ego_frame(scene, 80.0)
    hits = HorizontalRays(origins, directions, ranges).cast(boxes)

    # Reference: intersect each ray with the 4 edges of every box; t_in = nearest crossing (0 if inside).
    corners = scene.to_ego_frame(box_corners(scene.actors.position, scene.actors.heading,
                                             scene.actors.length, scene.actors.width))[boxes.index]
    a, b = corners, np.roll(corners, -1, axis=1)  # (M, 4, 2) edges a -> b
    edge = b - a
    o, d = origins[:, None, None, :], directions[:, None, None, :]
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
    denom = cross(d, edge)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(a - o, edge) / denom
        s = cross(a - o, d) / denom
    t = np.where((s >= 0) & (s <= 1) & (t >= 0), t, np.inf).min(axis=-1)  # (R, M)
    inside = (cross(edge, o - a) >= 0).all(axis=-1)  # corners run counter-clockwise
    t = np.where(inside, 0.0, t)
    t = np.where(t <= ranges[:, None], t, np.inf)
    for r in range(3000):
        expected = np.flatnonzero(np.isfinite(t[r]))
        got = hits.box[r][np.isfinite(hits.t_in[r])]
        assert sorted(got.tolist()) == sorted(expected.tolist()), r
        np.testing.assert_allclose(np.sort(hits.t_in[r][np.isfinite(hits.t_in[r])]), np.sort(t[r, expected]), atol=1e-6)


@pytest.mark.parametrize("config", [None, {**{name: {"enabled": False} for name in ("front", "left", "right", "rear", "focus")},
                                           "lidar": {"range": 20.0, "mount": [0.0, 0.0, 8.0]}},
                                    {"lidar": {"enabled": False}, "front": {"mount": [0.5, 0.3, 2.4]}}],
                         ids=["paper-rig", "high-short-lidar", "cameras-high-front"])
def test_visibility_without_rendering_matches_the_rendered_pixels(config, roadmap):
    """`visible` (the compiled pass of dos_envs.sensors.visibility) flags exactly the actors that some rendered
    pixel or LiDAR return of `observe_with_visibility` lands on, over random crowded scenes."""
    suite = SensorSuite(config)
    rng = np.random.default_rng(7)
    templates = [CAR, TRUCK, CHILD, ADULT, PARKED, dict(kind=ActorKind.STOP_SIGN, length=0.3, width=0.3, height=2.2)]
    flagged = 0
    for _ in range(150):
        actors = [dict(templates[rng.integers(len(templates))], heading=rng.uniform(-np.pi, np.pi),
                       position=tuple(rng.uniform([-60, -25], [110, 25]) * rng.choice([0.2, 1.0])))
                  for _ in range(rng.integers(1, 30))]
        scene = scene_with(*actors, ego_heading=rng.uniform(-0.3, 0.3))
        _, rendered = suite.observe_with_visibility(scene, roadmap)
        assert suite.visible(scene).tolist() == rendered.tolist()
        flagged += int(rendered.sum())
    assert flagged > 300  # the scenes hide and show many actors
