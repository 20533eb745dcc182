"""`SensorSuite`: the agent's cameras and LiDAR, built from one config dict, plus the ego-visibility flags.

All enabled sensors' horizontal rays go through one `HorizontalRays.cast` call per observation; each sensor then
resolves its own pixels/beams from its slice. The `visible` flag of an actor is True exactly when some
camera pixel or LiDAR return of an enabled sensor lands on it, so an actor flagged hidden leaves no trace.
"""
from __future__ import annotations

from typing import Any, Union

import numpy as np
from gymnasium import spaces

from dos_envs.sensors.camera import Camera
from dos_envs.sensors.config import CAMERA_NAMES, LIDAR_NAME, resolve_config
from dos_envs.sensors.lidar import Lidar
from dos_envs.sensors.palette import actor_looks
from dos_envs.sensors.raycast import HorizontalRays, PixelHits, boxes_in_ego_frame
from dos_envs.sensors.visibility import RayVisibility
from dos_envs.simulation.scene import RoadMap, Scene

Sensor = Union[Camera, Lidar]


class _RayBundle:
    """The concatenated horizontal rays of several sensors (constant per config) and how to split them."""

    def __init__(self, sensors: dict[str, Sensor]) -> None:
        self.sensors = sensors
        sizes = [len(s.directions) for s in sensors.values()]
        self.bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.rays = HorizontalRays(
            np.concatenate([s.origins for s in sensors.values()]),
            np.concatenate([s.directions for s in sensors.values()]),
            np.concatenate([np.full(n, s.range) for n, s in zip(sizes, sensors.values())]),
        )
        # Cull distance around the ego centre: sensor range plus how far the mount sits from the centre.
        self.reach = float(max(s.range + np.hypot(*s.origins[0]) for s in sensors.values()))

    def cast(self, scene: Scene):
        """Boxes near the ego and each sensor's pixel hits."""
        boxes = boxes_in_ego_frame(scene, self.reach)
        columns = self.rays.cast(boxes)
        hits: dict[str, PixelHits] = {}
        for (name, sensor), start, stop in zip(self.sensors.items(), self.bounds[:-1], self.bounds[1:]):
            hits[name] = columns.rays(start, stop).resolve(sensor.grid, sensor.mount_height, boxes.height)
        return boxes, hits

    def visible(self, scene: Scene, boxes, hits: dict[str, PixelHits]) -> np.ndarray:
        flags = np.zeros(len(scene.actors), dtype=bool)
        for name, sensor in self.sensors.items():
            flags[boxes.index[sensor.boxes_seen(hits[name])]] = True
        return flags


def _build_sensors(config: dict[str, dict[str, Any]], only_enabled: bool) -> dict[str, Sensor]:
    sensors: dict[str, Sensor] = {
        name: Camera(name, config[name]) for name in CAMERA_NAMES if config[name]["enabled"] or not only_enabled
    }
    if config[LIDAR_NAME]["enabled"] or not only_enabled:
        sensors[LIDAR_NAME] = Lidar(config[LIDAR_NAME])
    return sensors


class SensorSuite:
    """Cameras ("front", "left", "right", "rear", "focus") and "lidar" over a `Scene`, with real occlusion.

    Args:
        config: overrides of `DEFAULT_SENSOR_CONFIG` (see `dos_envs.sensors.config`); ValueError on bad keys
            or values, naming the key and its valid range.

    Observation keys (enabled sensors only): camera name -> (H, W, 3) uint8; "lidar" -> (P, 4) float32
    points (x, y, z, intensity) in the ego frame; "lidar_mask" -> (P,) int8, 1 for valid points.
    """

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        self.config = resolve_config(config)
        self._bundle = _RayBundle(_build_sensors(self.config, only_enabled=True)) if self._any_enabled() else None
        # With every sensor disabled, privileged info still needs a visible flag: use the default rig.
        self._visibility_bundle = self._bundle or _RayBundle(_build_sensors(self.config, only_enabled=False))
        self._visibility = RayVisibility(self._visibility_bundle.sensors)
        self.observation_space = spaces.Dict(self._spaces())

    def _any_enabled(self) -> bool:
        return any(sub["enabled"] for sub in self.config.values())

    def _spaces(self) -> dict[str, spaces.Space]:
        out: dict[str, spaces.Space] = {}
        for name in CAMERA_NAMES:
            cfg = self.config[name]
            if cfg["enabled"]:
                out[name] = spaces.Box(0, 255, (cfg["height"], cfg["width"], 3), dtype=np.uint8)
        lidar = self.config[LIDAR_NAME]
        if lidar["enabled"]:
            out["lidar"] = spaces.Box(-np.inf, np.inf, (lidar["points"], 4), dtype=np.float32)
            out["lidar_mask"] = spaces.Box(0, 1, (lidar["points"],), dtype=np.int8)
        return out

    @property
    def sensors(self) -> dict[str, Sensor]:
        """The enabled sensors by name."""
        return dict(self._bundle.sensors) if self._bundle else {}

    def observe_with_visibility(self, scene: Scene, roadmap: RoadMap) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Observation dict (keys of `observation_space`) and the (N,) bool visible-to-ego flag per actor."""
        if self._bundle is None:
            return {}, self.visible(scene)
        boxes, hits = self._bundle.cast(scene)
        looks = actor_looks(scene.actors, boxes.index)
        obs: dict[str, np.ndarray] = {}
        for name, sensor in self._bundle.sensors.items():
            if isinstance(sensor, Lidar):
                obs["lidar"], obs["lidar_mask"] = sensor.scan(hits[name], looks, scene, roadmap)
            else:
                obs[name] = sensor.render(hits[name], looks, scene, roadmap)
        return obs, self._bundle.visible(scene, boxes, hits)

    def observe(self, scene: Scene, roadmap: RoadMap) -> dict[str, np.ndarray]:
        """Observation dict with the keys of `observation_space`."""
        return self.observe_with_visibility(scene, roadmap)[0]

    def visible(self, scene: Scene) -> np.ndarray:
        """(N,) bool: actor i is hit by some ray of an enabled sensor (the default rig if none is enabled).
        The same flags as `observe_with_visibility`'s, without rendering (`dos_envs.sensors.visibility`)."""
        boxes = boxes_in_ego_frame(scene, self._visibility_bundle.reach)
        flags = np.zeros(len(scene.actors), dtype=bool)
        flags[boxes.index[self._visibility(boxes)]] = True
        return flags
