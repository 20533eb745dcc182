"""Observation types, chosen by the env config's `observation: {"type": ...}` as in highway-env.

- `"sensors"` (the default, the benchmark's): the enabled cameras and LiDAR plus the measurements `speed`,
  `command`, `target_point` and `ego_pose` (dos_envs.contract).
- `"kinematics"`: `{"ego": (EGO_FEATURES,), "actors": (K, ACTOR_FEATURES)}` float32 in [-1, 1], the K nearest
  actors the sensors see now within `range` metres, nearest first, absent rows all zero.
- `"bev"`: `{"ego": (EGO_FEATURES,), "bev": (BEV_CHANNELS, 50, 50)}`, a uint8 raster of what the sensors see
  now on the labels' grid (`dos_envs.labels`: 1 m cells, 20 m behind to 30 m ahead, 25 m either side).

The kinematics and BEV types are functions of the `PerceptionView` alone (`dos_envs.views`): an actor the
sensors do not see is absent, exactly as it is for a non-privileged agent, and a traffic light's state
shows only while the light is seen. They render no image: the env only casts the rays that decide
visibility (the enabled sensors', or the paper rig's when none is enabled; enabling a subset, e.g. the LiDAR
alone, sees less and costs less).

Features (all in the ego frame, x forward, y left; scales in `SCALES`):
    ego: speed, command one-hot (4), target point (x, y), lateral offset from the route, heading error to
         the route (sin, cos), distance to the next stop line (1 = none within 60 m), stop sign there,
         light state one-hot (none/red/yellow/green), the route's free-flow speed.
    actor: present, car, truck, pedestrian, position (x, y), velocity (vx, vy), relative heading (cos, sin),
         length, width. Traffic lights and stop signs are not actors here (the ego features carry them).
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from dos_envs.contract import COMMANDS, EGO_LENGTH
from dos_envs.labels import BEV_SIZE, OCCUPANCY_SUBSAMPLES, cell_centres, grid_index, objects, occupancy
from dos_envs.plumbing.schema import Choice, Integer, Positive, Section
from dos_envs.simulation.geometry import wrap_angle
from dos_envs.simulation.scene import ActorKind, Ground, LightState, RoadMap
from dos_envs.views import PerceptionView, PrivilegedView

OBSERVATION_TYPES = ("sensors", "kinematics", "bev")
OBSERVATION_SCHEMA = Section({
    "type": Choice("sensors", OBSERVATION_TYPES),
    # kinematics: how many actors (K) and how far [m]
    "actors": Integer(16, 1, 256),
    "range": Positive(50.0, 500.0),
})

SCALES = {"speed": 15.0, "position": 50.0, "target": 20.0, "lateral": 3.0, "stop_line": 60.0, "size": 10.0}
EGO_FEATURE_NAMES: tuple[str, ...] = (
    "speed", *(f"command_{c}" for c in COMMANDS), "target_x", "target_y", "lateral", "heading_sin",
    "heading_cos", "stop_line", "stop_sign", *(f"light_{s.name.lower()}" for s in LightState), "free_speed")
ACTOR_FEATURE_NAMES: tuple[str, ...] = ("present", "car", "truck", "pedestrian", "x", "y", "vx", "vy",
                                        "heading_cos", "heading_sin", "length", "width")
BEV_CHANNEL_NAMES: tuple[str, ...] = ("road", "sidewalk", "route", "vehicles", "pedestrians", "stop_line")
EGO_FEATURES, ACTOR_FEATURES, BEV_CHANNELS = len(EGO_FEATURE_NAMES), len(ACTOR_FEATURE_NAMES), len(BEV_CHANNEL_NAMES)

# BEV "stop_line" channel: the next stop line across the route, by what the ego knows of it
STOP_LINE_VALUE = {LightState.NONE: 60, LightState.GREEN: 120, LightState.YELLOW: 190, LightState.RED: 255}
STOP_SIGN_VALUE = 255
ROAD_GROUNDS = (Ground.ROAD, Ground.LANE_MARK, Ground.STOP_LINE, Ground.CROSSWALK, Ground.PARKING)
WALK_GROUNDS = (Ground.SIDEWALK, Ground.CROSSWALK)
ROUTE_HALF_WIDTH = 1.5  # [m] the route channel's painted half width (about a lane)
_IS_ROAD, _IS_WALK = (np.isin(np.arange(256), grounds) for grounds in (ROAD_GROUNDS, WALK_GROUNDS))  # by ground class


class ObservationType:
    """Makes the env's observation from the step's ground truth. `renders_sensors`: the env renders the
    enabled cameras and LiDAR for it (otherwise it casts only the rays that decide visibility)."""

    renders_sensors = False

    def __init__(self, config: dict, sensor_space: spaces.Dict) -> None:
        self.config = config
        self.space = self._space(sensor_space)

    def _space(self, sensor_space: spaces.Dict) -> spaces.Space:
        raise NotImplementedError

    def observe(self, truth: PrivilegedView, roadmap: RoadMap, sensor_obs: dict[str, np.ndarray]) -> dict:
        raise NotImplementedError


class SensorObservation(ObservationType):
    """The benchmark's observation: the enabled sensors plus speed, command, target point and ego pose."""

    renders_sensors = True

    def _space(self, sensor_space: spaces.Dict) -> spaces.Dict:
        return spaces.Dict({
            **sensor_space.spaces,
            "speed": spaces.Box(0.0, 50.0, (1,), np.float32),
            "command": spaces.Discrete(len(COMMANDS)),
            "target_point": spaces.Box(-200.0, 200.0, (2,), np.float32),
            # a town is a few hundred metres across; the heading is wrapped to [-pi, pi)
            "ego_pose": spaces.Box(np.array([-1e4, -1e4, -np.pi], np.float32), np.array([1e4, 1e4, np.pi], np.float32)),
        })

    def observe(self, truth, roadmap, sensor_obs):
        return {**sensor_obs, "speed": np.array([truth.ego_speed], np.float32), "command": truth.command,
                "target_point": np.asarray(truth.target_point, np.float32),
                "ego_pose": np.array([*truth.scene.ego_position, wrap_angle(truth.scene.ego_heading)], np.float32)}


def ego_features(view: PerceptionView) -> np.ndarray:
    """(EGO_FEATURES,) float32 in [-1, 1]: the ego and navigation features of `view` (module docstring)."""
    scene, route = view.scene, view.route
    _, lateral = route.project(scene.ego_position[None])
    error = route.heading_at(view.route_s) - scene.ego_heading
    command = np.zeros(len(COMMANDS))
    command[view.command] = 1.0
    light = np.zeros(len(LightState))
    light[view.light_state] = 1.0
    stop = min(view.stop_line_distance, SCALES["stop_line"]) / SCALES["stop_line"]
    out = np.concatenate([
        [view.ego_speed / SCALES["speed"]], command, np.asarray(view.target_point) / SCALES["target"],
        [lateral[0] / SCALES["lateral"], np.sin(error), np.cos(error), stop, float(view.stop_sign)], light,
        [view.free_speed / SCALES["speed"]],
    ])
    return np.clip(out, -1.0, 1.0).astype(np.float32)


class KinematicsObservation(ObservationType):
    """The K nearest seen actors as feature rows, plus the ego features (module docstring)."""

    def _space(self, sensor_space):
        return spaces.Dict({
            "ego": spaces.Box(-1.0, 1.0, (EGO_FEATURES,), np.float32),
            "actors": spaces.Box(-1.0, 1.0, (self.config["actors"], ACTOR_FEATURES), np.float32),
        })

    def observe(self, truth, roadmap, sensor_obs):
        view = PerceptionView.of(truth)
        return {"ego": ego_features(view), "actors": self.actor_rows(view)}

    def actor_rows(self, view: PerceptionView) -> np.ndarray:
        scene = view.scene
        out = np.zeros((self.config["actors"], ACTOR_FEATURES), np.float32)
        actors = objects(scene.actors)
        if len(actors) == 0:
            return out
        rel = scene.to_ego_frame(actors.position)
        dist = np.hypot(rel[:, 0], rel[:, 1])
        near = np.flatnonzero(dist <= self.config["range"])
        near = near[np.argsort(dist[near], kind="stable")][: self.config["actors"]]
        c, s = np.cos(scene.ego_heading), np.sin(scene.ego_heading)
        vel = actors.velocity[near]
        dh = actors.heading[near] - scene.ego_heading
        kind = actors.kind[near]
        rows = out[: len(near)]  # the features in float64, clipped to [-1, 1], stored as float32
        rows[:, 0] = 1.0
        for column, k in ((1, ActorKind.CAR), (2, ActorKind.TRUCK), (3, ActorKind.PEDESTRIAN)):
            rows[:, column] = kind == k
        features = (rel[near, 0] / SCALES["position"], rel[near, 1] / SCALES["position"],
                    (c * vel[:, 0] + s * vel[:, 1]) / SCALES["speed"], (-s * vel[:, 0] + c * vel[:, 1]) / SCALES["speed"],
                    np.cos(dh), np.sin(dh), actors.length[near] / SCALES["size"], actors.width[near] / SCALES["size"])
        rows[:, 4:] = np.clip(np.stack(features, axis=-1), -1.0, 1.0)
        return out


class BEVObservation(ObservationType):
    """A uint8 raster of the seen scene and the map on the labels' BEV grid, plus the ego features.

    Channels (BEV_CHANNEL_NAMES): road and sidewalk ground (255 where the cell centre is of that class),
    the route ahead (from 20 m behind), the seen vehicles and pedestrians (the share of each cell their
    boxes cover, 255 at their centre cell), and the next stop line across the route, by what the ego
    knows of it (STOP_LINE_VALUE per seen light state, STOP_SIGN_VALUE for a stop sign)."""

    def __init__(self, config, sensor_space):
        super().__init__(config, sensor_space)
        rows, cols = np.meshgrid(np.arange(BEV_SIZE), np.arange(BEV_SIZE), indexing="ij")
        self._cells = cell_centres(np.stack([rows, cols], -1)).reshape(-1, 2)  # (2500, 2) ego frame

    def _space(self, sensor_space):
        return spaces.Dict({
            "ego": spaces.Box(-1.0, 1.0, (EGO_FEATURES,), np.float32),
            "bev": spaces.Box(0, 255, (BEV_CHANNELS, BEV_SIZE, BEV_SIZE), np.uint8),
        })

    def observe(self, truth, roadmap, sensor_obs):
        view = PerceptionView.of(truth)
        return {"ego": ego_features(view), "bev": self.raster(view, roadmap)}

    def raster(self, view: PerceptionView, roadmap: RoadMap) -> np.ndarray:
        scene = view.scene
        out = np.zeros((BEV_CHANNELS, BEV_SIZE, BEV_SIZE), np.uint8)
        c, s = np.cos(scene.ego_heading), np.sin(scene.ego_heading)
        x, y = self._cells[:, 0], self._cells[:, 1]
        world = scene.ego_position + np.stack([c * x - s * y, s * x + c * y], -1)
        ground = roadmap.lookup(world).reshape(BEV_SIZE, BEV_SIZE)
        out[0][_IS_ROAD[ground]] = 255
        out[1][_IS_WALK[ground]] = 255
        self._paint_route(out[2], view)
        actors = objects(scene.actors)
        for channel, is_kind in ((3, actors.kind != ActorKind.PEDESTRIAN), (4, actors.kind == ActorKind.PEDESTRIAN)):
            if is_kind.any():
                out[channel] = np.round(255 * occupancy(actors.subset(is_kind), scene)).astype(np.uint8)
        self._paint_stop_line(out[5], view)
        return out

    @staticmethod
    def _paint(channel: np.ndarray, view: PerceptionView, s: np.ndarray, half_width: float, value: int) -> None:
        """Paint the route's cross-section at arc lengths `s`, `half_width` either side of its centre line."""
        centres, heading = view.route.poses(s)
        normal = np.stack([-np.sin(heading), np.cos(heading)], -1)
        across = np.arange(-half_width, half_width + 1e-9, 1.0 / OCCUPANCY_SUBSAMPLES)
        points = centres[:, None] + normal[:, None] * across[None, :, None]
        cells = grid_index(view.scene.to_ego_frame(points.reshape(-1, 2)))
        cells = cells[np.all((cells >= 0) & (cells < BEV_SIZE), axis=1)]
        channel[cells[:, 0], cells[:, 1]] = value

    def _paint_route(self, channel: np.ndarray, view: PerceptionView) -> None:
        s = np.arange(max(view.route_s - 20.0, 0.0), min(view.route_s + 45.0, view.route.length), 0.5)
        self._paint(channel, view, s, ROUTE_HALF_WIDTH, 255)

    def _paint_stop_line(self, channel: np.ndarray, view: PerceptionView) -> None:
        if not np.isfinite(view.stop_line_distance) or view.stop_line_distance > 35.0:
            return
        s_line = view.route_s + EGO_LENGTH / 2 + view.stop_line_distance
        value = STOP_SIGN_VALUE if view.stop_sign else STOP_LINE_VALUE[LightState(view.light_state)]
        self._paint(channel, view, np.array([s_line]), ROUTE_HALF_WIDTH + 0.5, value)


OBSERVATIONS: dict[str, type[ObservationType]] = {
    "sensors": SensorObservation, "kinematics": KinematicsObservation, "bev": BEVObservation}


def make_observation(config: dict, sensor_space: spaces.Dict) -> ObservationType:
    """The observation type the resolved `observation` config names."""
    return OBSERVATIONS[config["type"]](config, sensor_space)
