"""2.5D pseudo-perspective semantic camera (pinhole, pitch 0) rendered from the shared ray-casting core.

Per image column one horizontal ray; per pixel the exact pinhole slope of its 3D ray, so boxes get their true
projected vertical extent. Ground pixels below the horizon map, through a cached row/column -> ground-point
table, to a world point whose `RoadMap` class gives the colour; sky above. Brightness falls off moderately
with distance and with how obliquely a face is seen, so shapes read well.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dos_envs.sensors import palette
from dos_envs.sensors.palette import ActorLooks
from dos_envs.sensors.raycast import PixelHits, SlopeGrid, ground_under
from dos_envs.simulation.scene import RoadMap, Scene

SHADE_LEVELS = 64
DARKEST = 0.35  # brightness of the farthest, most oblique surfaces
# A pixel is first written as one integer "code" into a single colour table, then the whole image is one
# gather: integer scatters are far cheaper than scattering RGB rows.
_ACTOR_CODES = 0  # + look * SHADE_LEVELS + level
_GROUND_CODES = len(palette.ACTOR_COLOURS) * SHADE_LEVELS  # + ground class * SHADE_LEVELS + level
_SKY_CODE = _GROUND_CODES + len(palette.GROUND_COLOURS) * SHADE_LEVELS
_HAZE_CODE = _SKY_CODE + 1
_COLOUR_TABLE = np.concatenate(
    [
        palette.shaded_table(palette.ACTOR_COLOURS, SHADE_LEVELS, DARKEST).reshape(-1, 3),
        palette.shaded_table(palette.GROUND_COLOURS, SHADE_LEVELS, DARKEST).reshape(-1, 3),
        [palette.SKY_COLOUR, palette.HAZE_COLOUR],
    ]
)


def _level(brightness: np.ndarray) -> np.ndarray:
    """Brightness in [DARKEST, 1] -> shading-table level (0 = full brightness)."""
    level = (1.0 - brightness) * ((SHADE_LEVELS - 1) / (1.0 - DARKEST)) + 0.5
    return np.clip(level, 0, SHADE_LEVELS - 1).astype(np.int64)


def _distance_brightness(distance: np.ndarray, fade_range: float) -> np.ndarray:
    return 1.0 - 0.45 * np.minimum(distance / fade_range, 1.0)


class Camera:
    """One camera: per-config constants (rays, slopes, ground table, background) and its `render`."""

    def __init__(self, name: str, cfg: dict[str, Any]) -> None:
        self.name = name
        self.width, self.height = cfg["width"], cfg["height"]
        self.range = cfg["range"]
        mount_x, mount_y, self.mount_height = cfg["mount"]
        focal = (self.width / 2) / np.tan(np.radians(cfg["fov"]) / 2)
        # Camera-frame tangents of each column (left positive) and row (up positive), at pixel centres.
        column_tan = (self.width / 2 - (np.arange(self.width) + 0.5)) / focal
        row_tan = (self.height / 2 - (np.arange(self.height) + 0.5)) / focal
        azimuth = np.radians(cfg["yaw"]) + np.arctan(column_tan)
        self.directions = np.stack([np.cos(azimuth), np.sin(azimuth)], axis=-1)  # (W, 2), ego frame
        self.origins = np.broadcast_to(np.array([mount_x, mount_y]), (self.width, 2))
        # The pinhole ray through (row, column) is (1, column_tan, row_tan) in the camera frame: it rises
        # row_tan over a horizontal track of length sqrt(1 + column_tan^2).
        track = np.sqrt(1.0 + column_tan**2)
        self.slopes = row_tan[:, None] / track[None, :]  # (H, W)
        self.grid = SlopeGrid(self.slopes, row_tan, track)

        with np.errstate(divide="ignore"):
            ground_distance = np.where(self.slopes < 0, -self.mount_height / self.slopes, np.inf)
        is_ground = ground_distance <= self.range
        self.ground_pixels = np.flatnonzero(is_ground)  # flat indices of pixels that can see the ground
        rows, cols = np.divmod(self.ground_pixels, self.width)
        distance = ground_distance[rows, cols]
        ground_points = self.origins[cols] + distance[:, None] * self.directions[cols]  # ego frame
        self.ground_x, self.ground_y = (np.ascontiguousarray(a) for a in ground_points.T)
        self.ground_level = _level(_distance_brightness(distance, self.range))
        self.ground_base = (_GROUND_CODES + self.ground_level).astype(np.int32)
        # With the default rigs the ground pixels are one tail of the image in row-major order (the bottom rows
        # of every column): then render writes that slice instead of scattering.
        self.ground_first = int(self.ground_pixels[0]) if self.ground_pixels.size else self.height * self.width
        self.ground_is_tail = np.array_equal(self.ground_pixels, np.arange(self.ground_first, self.height * self.width))
        self.background = np.where(self.slopes >= 0, _SKY_CODE, _HAZE_CODE).astype(np.int32).ravel()

    def boxes_seen(self, hits: PixelHits) -> np.ndarray:
        """Indices into EgoBoxes of boxes at least one pixel shows (with repeats)."""
        return hits.boxes_seen()

    def render(self, hits: PixelHits, looks: ActorLooks, scene: Scene, roadmap: RoadMap) -> np.ndarray:
        """(H, W, 3) uint8 image from this camera's pixel hits."""
        # Every ground pixel gets its ground code; boxes are then drawn over it.
        if self.ground_is_tail:
            code = np.empty(self.height * self.width, dtype=np.int32)
            code[: self.ground_first] = self.background[: self.ground_first]
            ground = code[self.ground_first :]
        else:
            code = self.background.copy()
            ground = np.empty(self.ground_pixels.size, dtype=np.int32)
        if ground.size:
            np.multiply(ground_under(scene, roadmap, self.ground_x, self.ground_y), SHADE_LEVELS, out=ground, dtype=np.int32)
            ground += self.ground_base
            if not self.ground_is_tail:
                code[self.ground_pixels] = ground
        flat, gather = hits.covered()
        if flat.size:
            box = hits.columns.box.ravel()[gather]
            distance, z, on_roof = hits.geometry(flat, gather)
            look = looks.at(box, z)
            facing = hits.columns.facing.ravel()[gather]
            brightness = _distance_brightness(distance, self.range) * np.where(on_roof, 0.9, 0.6 + 0.4 * facing)
            level = np.where(palette.EMISSIVE[look], 0, _level(brightness))
            code[flat] = _ACTOR_CODES + look * SHADE_LEVELS + level
        return _COLOUR_TABLE.take(code, axis=0).reshape(self.height, self.width, 3)
