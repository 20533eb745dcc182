"""The one ray-casting core behind every camera, the LiDAR and the per-actor `visible` flag.

World model ("2.5D"): every actor is a vertical prism, its oriented footprint box extruded from the
ground (z = 0) to its height. A sensor ray is described by a horizontal direction (one per image column or
LiDAR azimuth) and a slope dz/dt (t = horizontal distance), one per image row or LiDAR channel.

Two steps, so the expensive per-pixel work is a few vectorised passes:
1. `cast_columns`: each horizontal ray against every footprint (slab test in the box frame). Along one
   horizontal ray, the vertical slice of a prism is the rectangle [t_in, t_out] x [0, height], and boxes that
   do not overlap give disjoint intervals, so sorting by t_in gives an exact front-to-back order.
2. `ColumnHits.resolve`: seen from a mount at height h, that rectangle covers the slope interval
   [-h / t_in, (height - h) / t_in] when the box is taller than the mount (front face only), or
   [-h / t_in, (height - h) / t_out] when it is lower (front face plus roof). The first layer whose interval
   holds a pixel's slope is what that pixel sees. Painting layers far to near is exact.

Everything works in the ego frame (x forward, y left, z up from the ground) so ray directions, slopes and
ground points are per-config constants.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dos_envs.common.scene import Ground, RoadMap, Scene

_TINY = 1e-12


@dataclass
class EgoBoxes:
    """Actors near the ego as prisms in the ego frame; `index` maps each back to its row in `scene.actors`."""

    index: np.ndarray  # (M,) int64
    centre: np.ndarray  # (M, 2)
    cos: np.ndarray  # (M,) cos(heading relative to the ego)
    sin: np.ndarray  # (M,)
    half_length: np.ndarray  # (M,)
    half_width: np.ndarray  # (M,)
    height: np.ndarray  # (M,)

    def __len__(self) -> int:
        return int(self.index.shape[0])


def boxes_in_ego_frame(scene: Scene, max_range: float) -> EgoBoxes:
    """Transform actors into the ego frame, dropping those wholly beyond `max_range` (broad-phase cull)."""
    actors = scene.actors
    centre = scene.to_ego_frame(actors.position) if len(actors) else np.zeros((0, 2))
    half_length, half_width = actors.length / 2, actors.width / 2
    reach = np.hypot(half_length, half_width)  # a box is within range if any part of it can be
    near = np.hypot(centre[:, 0], centre[:, 1]) - reach <= max_range
    index = np.flatnonzero(near)
    relative_heading = actors.heading[index] - scene.ego_heading
    return EgoBoxes(
        index=index,
        centre=centre[index],
        cos=np.cos(relative_heading),
        sin=np.sin(relative_heading),
        half_length=half_length[index],
        half_width=half_width[index],
        height=actors.height[index].astype(np.float64),
    )


def ground_under(scene: Scene, roadmap: RoadMap, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """`RoadMap` classes under ego-frame ground points (x, y arrays), OFFROAD outside the map.

    Same cells as `RoadMap.lookup(world_points)`, with the ego->world transform folded into the grid-index
    arithmetic: this runs on every ground pixel and beam of every observation.
    """
    c, s = np.cos(scene.ego_heading), np.sin(scene.ego_heading)
    scale = 1.0 / roadmap.resolution
    offset_j = (scene.ego_position[0] - roadmap.x_min) * scale
    offset_i = (scene.ego_position[1] - roadmap.y_min) * scale
    j = np.floor((c * scale) * x - (s * scale) * y + offset_j)
    i = np.floor((s * scale) * x + (c * scale) * y + offset_i)
    rows, cols = roadmap.grid.shape
    inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
    cell = np.where(inside, i * cols + j, 0).astype(np.int64)
    return np.where(inside, roadmap.grid.ravel()[cell], Ground.OFFROAD).astype(np.uint8)


@dataclass
class ColumnHits:
    """Per horizontal ray, the K nearest footprints it crosses, nearest first (missing layers: t_in = inf).

    All arrays are (R, K). `box` indexes `EgoBoxes` (0 where missing), `facing` is |cos| between the ray and
    the normal of the face it enters (1 = head-on), used for shading.
    """

    box: np.ndarray
    t_in: np.ndarray
    t_out: np.ndarray
    facing: np.ndarray

    def rays(self, start: int, stop: int) -> "ColumnHits":
        """The hits of rays start..stop-1, with layers that none of them uses trimmed away."""
        t_in = self.t_in[start:stop]
        depth = int(np.isfinite(t_in).sum(axis=1).max(initial=0))
        return ColumnHits(
            self.box[start:stop, :depth], t_in[:, :depth], self.t_out[start:stop, :depth], self.facing[start:stop, :depth]
        )

    def resolve(self, slopes: np.ndarray, mount_height: float, heights: np.ndarray) -> "PixelHits":
        """What each pixel sees: slopes (S, R) for the R rays of this bundle, mount height, box heights (M,)."""
        box_height = heights[self.box] if heights.size else np.zeros(self.box.shape)
        rise = box_height - mount_height
        with np.errstate(divide="ignore", invalid="ignore"):
            low = -mount_height / self.t_in  # slope to the bottom of the front face
            high = rise / np.where(rise > 0, self.t_in, self.t_out)  # top of the front face, or far roof edge
        low = np.where(np.isfinite(self.t_in), low, np.inf)  # missing layers cover nothing
        layer = np.full(slopes.shape, -1, dtype=np.int64)
        for k in range(self.t_in.shape[1] - 1, -1, -1):  # far to near, so nearer layers overwrite
            np.copyto(layer, k, where=(slopes >= low[:, k]) & (slopes <= high[:, k]))
        return PixelHits(self, layer, slopes, mount_height, box_height)


@dataclass
class PixelHits:
    """Per pixel (S, R): which layer of its column it sees (-1 = nothing), with lazy hit geometry."""

    columns: ColumnHits
    layer: np.ndarray  # (S, R) int64
    slopes: np.ndarray  # (S, R)
    mount_height: float
    box_height: np.ndarray  # (R, K)

    def covered(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat pixel indices that see a box, and their (ray, layer) gather index into (R, K) arrays."""
        flat = np.flatnonzero(self.layer >= 0)
        rays = flat % self.layer.shape[1]
        return flat, rays * self.columns.t_in.shape[1] + self.layer.ravel()[flat]

    def geometry(self, flat: np.ndarray, gather: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For covered pixels: horizontal hit distance, hit height above ground, and whether it is the roof."""
        slope = self.slopes.ravel()[flat]
        t_in = self.columns.t_in.ravel()[gather]
        top = self.box_height.ravel()[gather]
        z_front = self.mount_height + slope * t_in
        on_roof = z_front > top
        with np.errstate(divide="ignore", invalid="ignore"):
            t_roof = (top - self.mount_height) / slope
        return np.where(on_roof, t_roof, t_in), np.minimum(z_front, top), on_roof

    def boxes_seen(self) -> np.ndarray:
        """Indices into EgoBoxes of every box at least one pixel sees."""
        _, gather = self.covered()
        return np.unique(self.columns.box.ravel()[gather])


def cast_columns(origins: np.ndarray, directions: np.ndarray, ranges: np.ndarray, boxes: EgoBoxes) -> ColumnHits:
    """Intersect R horizontal rays (origins, unit directions (R, 2), max ranges (R,)) with all footprints."""
    n_rays, n_boxes = origins.shape[0], len(boxes)
    if n_boxes == 0:
        empty = np.zeros((n_rays, 0))
        return ColumnHits(empty.astype(np.int64), empty, empty, empty)
    # Ray origin and direction in each box's own frame: (R, M).
    dx = origins[:, 0:1] - boxes.centre[:, 0]
    dy = origins[:, 1:2] - boxes.centre[:, 1]
    ox = dx * boxes.cos + dy * boxes.sin
    oy = -dx * boxes.sin + dy * boxes.cos
    ux = directions[:, 0:1] * boxes.cos + directions[:, 1:2] * boxes.sin
    uy = -directions[:, 0:1] * boxes.sin + directions[:, 1:2] * boxes.cos
    ux = np.where(np.abs(ux) < _TINY, _TINY, ux)  # rays parallel to a face: slab bounds become +-huge
    uy = np.where(np.abs(uy) < _TINY, _TINY, uy)
    ax, bx = (-boxes.half_length - ox) / ux, (boxes.half_length - ox) / ux
    ay, by = (-boxes.half_width - oy) / uy, (boxes.half_width - oy) / uy
    enter_x, enter_y = np.minimum(ax, bx), np.minimum(ay, by)
    t_in = np.maximum(enter_x, enter_y)
    t_out = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
    facing = np.where(enter_x >= enter_y, np.abs(ux), np.abs(uy))
    t_in = np.maximum(t_in, _TINY)  # a mount inside a box sees that box's inside immediately
    hit = (t_out >= t_in) & (t_in <= ranges[:, None])
    t_in = np.where(hit, t_in, np.inf)
    depth = int(hit.sum(axis=1).max(initial=0))
    order = np.argsort(t_in, axis=1, kind="stable")[:, :depth]
    take = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
    return ColumnHits(order, take(t_in), take(t_out), take(facing))
