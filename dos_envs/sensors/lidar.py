"""Multi-channel spinning LiDAR over the same prism geometry as the cameras (shared ray-casting core).

Beams: `azimuth_steps` horizontal directions x `channels` elevations. A beam returns the first box surface it
meets (front face or roof) or, failing that, the ground, if within `range` (3D distance from the mount).
Output: float32 (P, 4) points (x, y, z, intensity) in the ego frame (x forward, y left, z up from the ground)
and an int8 (P,) validity mask; when more than P beams return, an evenly spaced subset is kept, so the drop
is deterministic and spread over the whole sweep.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dos_envs.sensors import palette
from dos_envs.sensors.palette import ActorLooks
from dos_envs.sensors.raycast import PixelHits, SlopeGrid, ground_under
from dos_envs.simulation.scene import RoadMap, Scene


class Lidar:
    """Per-config constants (beam directions, slopes, ground returns) and `scan`."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.range = cfg["range"]
        self.points = cfg["points"]
        mount_x, mount_y, self.mount_height = cfg["mount"]
        elevation = np.radians(np.linspace(cfg["elevation_min"], cfg["elevation_max"], cfg["channels"]))
        azimuth = np.arange(cfg["azimuth_steps"]) * (2 * np.pi / cfg["azimuth_steps"])
        self.directions = np.stack([np.cos(azimuth), np.sin(azimuth)], axis=-1)  # (A, 2)
        self.origins = np.broadcast_to(np.array([mount_x, mount_y]), self.directions.shape)
        self.slopes = np.repeat(np.tan(elevation)[:, None], azimuth.size, axis=1)  # (C, A)
        self.grid = SlopeGrid(self.slopes, np.tan(elevation)[::-1], np.ones(azimuth.size), reversed=True)

        with np.errstate(divide="ignore"):
            ground_distance = np.where(self.slopes < 0, -self.mount_height / self.slopes, np.inf)
        self.ground_returns = (np.hypot(ground_distance, self.mount_height) <= self.range).ravel()  # (C*A,)
        ground_points = self.origins[None] + np.where(self.slopes < 0, ground_distance, 0)[..., None] * self.directions[None]
        # Every beam's flat-ground return (x, y, z=0, intensity=0), copied then overwritten per scan.
        self.ground_cloud = np.zeros((self.slopes.size, 4), dtype=np.float32)
        self.ground_cloud[:, :2] = ground_points.reshape(-1, 2)
        self.ground_beams = np.flatnonzero(self.ground_returns)
        self.ground_x = np.ascontiguousarray(self.ground_cloud[self.ground_beams, 0])
        self.ground_y = np.ascontiguousarray(self.ground_cloud[self.ground_beams, 1])

    def returns_from_boxes(self, hits: PixelHits) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Beams that hit a box within range: flat beam index, (ray, layer) gather index, distance, height."""
        cached = hits.lidar_returns  # computed once per observation, shared by scan and boxes_seen
        if cached is None:
            flat, gather = hits.covered()
            distance, z, _ = hits.geometry(flat, gather)
            in_range = np.hypot(distance, z - self.mount_height) <= self.range
            cached = flat[in_range], gather[in_range], distance[in_range], z[in_range]
            hits.lidar_returns = cached
        return cached

    def boxes_seen(self, hits: PixelHits) -> np.ndarray:
        """Indices into EgoBoxes of boxes that return at least one point (with repeats)."""
        _, gather, _, _ = self.returns_from_boxes(hits)
        return hits.columns.box.ravel().take(gather)

    def scan(self, hits: PixelHits, looks: ActorLooks, scene: Scene, roadmap: RoadMap) -> tuple[np.ndarray, np.ndarray]:
        """(P, 4) float32 points and (P,) int8 mask."""
        cloud = self.ground_cloud.copy()
        if self.ground_beams.size:  # every ground beam's intensity; beams a box stops are dropped below
            cloud[self.ground_beams, 3] = palette.GROUND_REFLECTIVITY.take(ground_under(scene, roadmap, self.ground_x, self.ground_y))
        valid = self.ground_returns.copy()
        valid[hits.flat] = False  # beams a box stops (in range or not) do not reach the ground

        flat, gather, distance, z = self.returns_from_boxes(hits)
        if flat.size:
            rays = flat % hits.grid.shape[1]
            cloud[flat, 0] = self.origins[0, 0] + distance * self.directions[rays, 0]
            cloud[flat, 1] = self.origins[0, 1] + distance * self.directions[rays, 1]
            cloud[flat, 2] = z
            box = hits.columns.box.ravel().take(gather)
            cloud[flat, 3] = palette.ACTOR_REFLECTIVITY.take(looks.at(box, z))
            valid[flat] = True

        returned = np.flatnonzero(valid)
        if returned.size > self.points:  # evenly spaced subset: deterministic and unbiased over the sweep
            returned = returned[np.linspace(0, returned.size - 1, self.points).astype(np.int64)]
        points = np.zeros((self.points, 4), dtype=np.float32)
        np.take(cloud, returned, axis=0, out=points[: returned.size])
        mask = np.zeros(self.points, dtype=np.int8)
        mask[: returned.size] = 1
        return points, mask
