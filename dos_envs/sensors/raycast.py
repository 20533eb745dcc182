"""The one ray-casting core behind every camera, the LiDAR and the per-actor `visible` flag.

World model ("2.5D"): every actor is a vertical prism, its oriented footprint box extruded from the
ground (z = 0) to its height. A sensor ray is described by a horizontal direction (one per image column or
LiDAR azimuth) and a slope dz/dt (t = horizontal distance), one per image row or LiDAR channel.

Two steps, so the expensive per-pixel work is a few vectorised passes:
1. `HorizontalRays.cast`: each horizontal ray against the footprints (slab test in the box frame). Along one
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

from dos_envs.simulation.scene import RoadMap, Scene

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
    # float32 is exact enough (a millionth of a cell for maps a few km wide) and halves the memory traffic;
    # in-place passes over two buffers, int32 cells (the uint32 view of a negative index is huge: outside).
    x, y = np.asarray(x, dtype=np.float32), np.asarray(y, dtype=np.float32)
    rows, cols = roadmap.grid.shape
    index = []
    for a, b, offset in ((c * scale, -s * scale, offset_j), (s * scale, c * scale, offset_i)):
        value = np.multiply(x, np.float32(a))
        value += np.multiply(y, np.float32(b))  # == a x - (-b) y exactly
        value += np.float32(offset)
        np.floor(value, out=value)
        index.append(value.astype(np.int32))
    j, i = index
    inside = i.view(np.uint32) < rows
    inside &= j.view(np.uint32) < cols
    i *= cols
    i += j
    i *= inside
    out = roadmap.grid.ravel().take(i)
    out *= inside  # OFFROAD (0) outside
    return out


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

    def resolve(self, grid: "SlopeGrid", mount_height: float, heights: np.ndarray) -> "PixelHits":
        """What each pixel of `grid` (S, R slopes for the R rays of this bundle) sees; box heights (M,).

        Along one column the layers' bottom slopes -h / t_in grow with t_in, i.e. from near to far, so the part
        of layer k that no nearer layer hides is one slope interval: low_k <= s <= high_k and s > max_{j<k}
        high_j. Slopes are monotone down a column, so that is one run of rows: found per (ray, layer) by a
        binary search with an exact check at its ends, never by testing every pixel against every layer.
        """
        ray, layer = np.nonzero(np.isfinite(self.t_in))  # by ray, then near to far
        depth = self.t_in.shape[1]
        gather = ray * depth + layer
        box_height = heights[self.box] if heights.size else np.zeros(self.box.shape)
        t_in = self.t_in.ravel()[gather]
        top = box_height.ravel()[gather]
        rise = top - mount_height
        low = -mount_height / t_in  # slope to the bottom of the front face
        high = rise / np.where(rise > 0, t_in, self.t_out.ravel()[gather])  # top of the front face, or far roof edge
        covered_above = np.full(self.t_in.shape, -np.inf)  # max high of the nearer layers of the same ray
        covered_above.ravel()[gather] = high
        covered_above = np.maximum.accumulate(covered_above, axis=1)
        nearer = np.concatenate([np.full((self.t_in.shape[0], 1), -np.inf), covered_above[:, :-1]], axis=1)
        above = grid.count_above(np.concatenate([high, nearer.ravel()[gather]]), np.concatenate([ray, ray]))
        start = above[: ray.size]  # first row with s <= high
        stop = np.minimum(grid.count_at_least(low, ray), above[ray.size :])
        counts = np.maximum(stop - start, 0)
        seen = counts > 0
        return PixelHits(self, grid, mount_height, box_height, ray[seen], gather[seen], start[seen], counts[seen])


class SlopeGrid:
    """A sensor's per-pixel ray slopes (S, R), monotone down every column, with exact per-column row counts.

    `base` (S,) is decreasing and `scale` (R,) positive, with slope[row, c] ~= base[row'] / scale[c], where row'
    runs down the column in decreasing-slope order (`reversed`: slopes increase with the row index). The
    estimate from the binary search in `base` is then corrected against the exact `slopes` table.
    """

    def __init__(self, slopes: np.ndarray, base: np.ndarray, scale: np.ndarray, reversed: bool = False) -> None:
        self.slopes = slopes
        self.flat = np.ascontiguousarray(slopes).ravel()
        self.shape = slopes.shape
        self.reversed = reversed
        self.descending = np.ascontiguousarray((slopes[::-1] if reversed else slopes).ravel())  # row' major
        self._neg_base = -np.asarray(base, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)

    def _count(self, x: np.ndarray, ray: np.ndarray, strict: bool) -> np.ndarray:
        """Per entry, how many rows of column `ray` have slope > x (strict) or >= x."""
        rows, cols = self.shape
        with np.errstate(invalid="ignore"):
            guess = -x * self.scale[ray]
        n = np.searchsorted(self._neg_base, guess, side="left" if strict else "right")
        table = self.descending
        holds = (lambda s: s > x) if strict else (lambda s: s >= x)  # noqa: E731
        # The estimate differs from the exact count by at most one row (rounding of x * scale): check both
        # neighbouring rows against the exact slopes.
        n += (n < rows) & holds(table.take(np.minimum(n, rows - 1) * cols + ray))
        n -= (n > 0) & ~holds(table.take(np.maximum(n - 1, 0) * cols + ray))
        return n

    def count_above(self, x: np.ndarray, ray: np.ndarray) -> np.ndarray:
        return self._count(x, ray, strict=True)

    def count_at_least(self, x: np.ndarray, ray: np.ndarray) -> np.ndarray:
        return self._count(x, ray, strict=False)


@dataclass
class PixelHits:
    """What the pixels of one sensor see, as runs of rows: per run, its ray, (ray, layer) gather index into the
    (R, K) arrays, first row (in decreasing-slope order) and length. Per-pixel arrays are built on demand."""

    columns: ColumnHits
    grid: SlopeGrid
    mount_height: float
    box_height: np.ndarray  # (R, K)
    run_ray: np.ndarray  # (L,) int64
    run_gather: np.ndarray  # (L,) int64, ray * K + layer
    run_start: np.ndarray  # (L,) int64
    run_count: np.ndarray  # (L,) int64, >= 1
    _covered: tuple[np.ndarray, np.ndarray] | None = None
    lidar_returns: tuple | None = None  # the LiDAR's in-range returns, cached for its visibility flags

    def covered(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat pixel indices that see a box, and their (ray, layer) gather index into (R, K) arrays."""
        if self._covered is None:
            rows = _ragged_arange(self.run_start, self.run_count)
            if self.grid.reversed:
                rows = (self.grid.shape[0] - 1) - rows
            flat = rows * self.grid.shape[1] + np.repeat(self.run_ray, self.run_count)
            self._covered = flat, np.repeat(self.run_gather, self.run_count)
        return self._covered

    @property
    def flat(self) -> np.ndarray:
        return self.covered()[0]

    def geometry(self, flat: np.ndarray, gather: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For covered pixels: horizontal hit distance, hit height above ground, and whether it is the roof."""
        slope = self.grid.flat.take(flat)
        t_in = self.columns.t_in.ravel().take(gather)
        top = self.box_height.ravel().take(gather)
        z_front = self.mount_height + slope * t_in
        on_roof = z_front > top
        with np.errstate(divide="ignore", invalid="ignore"):
            t_roof = (top - self.mount_height) / slope
        return np.where(on_roof, t_roof, t_in), np.minimum(z_front, top), on_roof

    def boxes_seen(self) -> np.ndarray:
        """Indices into EgoBoxes of every box at least one pixel sees (with repeats)."""
        return self.columns.box.ravel().take(self.run_gather)


def _ragged_arange(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenation of arange(start, start + count) for each pair, without a Python loop."""
    total = int(counts.sum())
    offsets = np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(starts, counts) + (np.arange(total) - offsets)


class HorizontalRays:
    """R horizontal rays (origins, unit directions (R, 2), max ranges (R,)), constant per sensor config.

    `cast` first finds, per box, the rays whose azimuth falls inside the box's angular span as seen from
    their origin (binary search in the rays sorted by azimuth, per distinct origin), then runs the exact slab
    test only on those (ray, box) pairs. Work scales with the pixels boxes cover, not rays x boxes.
    """

    def __init__(self, origins: np.ndarray, directions: np.ndarray, ranges: np.ndarray) -> None:
        self.origins, self.directions, self.ranges = origins, directions, ranges
        self.count = origins.shape[0]
        unique_origins, group = np.unique(origins, axis=0, return_inverse=True)
        azimuth = np.arctan2(directions[:, 1], directions[:, 0])  # in [-pi, pi]
        self.groups = []  # per distinct origin: (origin, ray ids by azimuth, sorted azimuths, max range)
        for g, origin in enumerate(unique_origins):
            ids = np.flatnonzero(group.ravel() == g)
            ids = ids[np.argsort(azimuth[ids], kind="stable")]
            self.groups.append((origin, ids, azimuth[ids], float(ranges[ids].max())))

    def _candidates(self, boxes: EgoBoxes) -> tuple[np.ndarray, np.ndarray]:
        """(ray, box) pairs whose ray may cross the box: angular span test per origin."""
        corners = np.stack(  # (M, 4, 2) footprint corners in the ego frame
            [boxes.centre + np.stack([sl * boxes.half_length * boxes.cos - sw * boxes.half_width * boxes.sin,
                                      sl * boxes.half_length * boxes.sin + sw * boxes.half_width * boxes.cos], -1)
             for sl, sw in ((1, 1), (-1, 1), (-1, -1), (1, -1))],
            axis=1,
        )
        reach = np.hypot(boxes.half_length, boxes.half_width)
        rays, hit_boxes = [], []
        for origin, ids, azimuth, max_range in self.groups:
            offset = boxes.centre - origin
            distance = np.hypot(offset[:, 0], offset[:, 1])
            heading = np.arctan2(offset[:, 1], offset[:, 0])
            rel = corners - origin
            delta = np.arctan2(rel[..., 1], rel[..., 0]) - heading[:, None]
            delta = (delta + np.pi) % (2 * np.pi) - np.pi  # corners lie within +-pi/2 of the centre direction
            low = heading + delta.min(axis=1) - 1e-9
            width = delta.max(axis=1) - delta.min(axis=1) + 2e-9
            surrounds = distance <= reach  # the origin may be inside: every ray is a candidate
            low = np.where(surrounds, -np.pi, (low + np.pi) % (2 * np.pi) - np.pi)
            high = np.where(surrounds, np.pi, low + width)
            near = distance - reach <= max_range
            # [low, high] within [-pi, pi + 2 pi): the part past pi wraps around to [-pi, high - 2 pi].
            first = np.searchsorted(azimuth, low, side="left")
            last = np.searchsorted(azimuth, np.minimum(high, np.pi), side="right")
            wrap_last = np.searchsorted(azimuth, high - 2 * np.pi, side="right")
            box_ids = np.arange(len(boxes))
            for starts, stops in ((first, last), (np.zeros_like(first), np.where(high > np.pi, wrap_last, 0))):
                counts = np.where(near, np.maximum(stops - starts, 0), 0)
                rays.append(ids[_ragged_arange(starts, counts)])
                hit_boxes.append(np.repeat(box_ids, counts))
        return np.concatenate(rays), np.concatenate(hit_boxes)

    def cast(self, boxes: EgoBoxes) -> ColumnHits:
        """Per ray, the boxes it crosses within its range, nearest first (exact slab test per pair)."""
        if len(boxes) == 0:
            empty = np.zeros((self.count, 0))
            return ColumnHits(empty.astype(np.int64), empty, empty, empty)
        ray, box = self._candidates(boxes)
        cos, sin = boxes.cos[box], boxes.sin[box]
        # Ray origin and direction in the box's own frame.
        dx = self.origins[ray, 0] - boxes.centre[box, 0]
        dy = self.origins[ray, 1] - boxes.centre[box, 1]
        ox, oy = dx * cos + dy * sin, -dx * sin + dy * cos
        ux = self.directions[ray, 0] * cos + self.directions[ray, 1] * sin
        uy = -self.directions[ray, 0] * sin + self.directions[ray, 1] * cos
        ux = np.where(np.abs(ux) < _TINY, _TINY, ux)  # rays parallel to a face: slab bounds become +-huge
        uy = np.where(np.abs(uy) < _TINY, _TINY, uy)
        half_length, half_width = boxes.half_length[box], boxes.half_width[box]
        ax, bx = (-half_length - ox) / ux, (half_length - ox) / ux
        ay, by = (-half_width - oy) / uy, (half_width - oy) / uy
        enter_x, enter_y = np.minimum(ax, bx), np.minimum(ay, by)
        t_in = np.maximum(np.maximum(enter_x, enter_y), _TINY)  # a mount inside a box sees it at once
        t_out = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
        facing = np.where(enter_x >= enter_y, np.abs(ux), np.abs(uy))
        hit = (t_out >= t_in) & (t_in <= self.ranges[ray])
        ray, box, t_in, t_out, facing = ray[hit], box[hit], t_in[hit], t_out[hit], facing[hit]

        order = np.lexsort((t_in, ray))  # by ray, then near to far
        ray, box, t_in, t_out, facing = ray[order], box[order], t_in[order], t_out[order], facing[order]
        first_of_ray = np.searchsorted(ray, ray, side="left")
        layer = np.arange(ray.size) - first_of_ray
        depth = int(layer.max(initial=-1)) + 1
        dense = lambda values, fill: _scatter(self.count, depth, ray, layer, values, fill)  # noqa: E731
        return ColumnHits(dense(box, 0), dense(t_in, np.inf), dense(t_out, np.inf), dense(facing, 0.0))


def _scatter(rows: int, depth: int, ray: np.ndarray, layer: np.ndarray, values: np.ndarray, fill) -> np.ndarray:
    out = np.full((rows, depth), fill, dtype=values.dtype)
    out[ray, layer] = values
    return out
