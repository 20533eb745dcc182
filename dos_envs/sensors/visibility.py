"""Which actors the sensors see, without rendering them: one compiled pass over the rays.

The kinematics and BEV observations, the perception view of a sensors-off env and the top-down render need
only the per-actor `visible` flag, not the images. `SensorSuite.observe_with_visibility` reads the flags off
the pixel hits it renders from; `RayVisibility` decides the same thing from the same geometry
(`dos_envs.sensors.raycast`: prisms, horizontal rays, per-column slopes) in one numba loop per ray: the slab
test against every box near the ray, the layers sorted near to far, and for each layer a binary search for a
pixel row that sees it past the nearer layers (for the LiDAR, a row whose return is also within range). On
the paper rig it costs about 0.1 ms where casting and resolving every pixel costs about 1.8 ms; the two agree
flag for flag (tests/test_sensors.py compares them on every scenario).
"""
from __future__ import annotations

import math
from typing import Union

import numba
import numpy as np

from dos_envs.sensors.camera import Camera
from dos_envs.sensors.lidar import Lidar
from dos_envs.sensors.raycast import _TINY, EgoBoxes

Sensor = Union[Camera, Lidar]


class RayVisibility:
    """The rays, slopes and ranges of a set of sensors, packed once per config for `_seen_boxes`."""

    def __init__(self, sensors: dict[str, Sensor]) -> None:
        rays = [(s.origins, s.directions, np.full(len(s.directions), s.range)) for s in sensors.values()]
        origins, directions, ranges = (np.ascontiguousarray(np.concatenate(part)) for part in zip(*rays))
        self.origin_x, self.origin_y = origins[:, 0].copy(), origins[:, 1].copy()
        self.direction_x, self.direction_y = directions[:, 0].copy(), directions[:, 1].copy()
        self.ranges = ranges.astype(np.float64)
        sizes = [len(s.directions) for s in sensors.values()]
        self.sensor = np.repeat(np.arange(len(sensors)), sizes)  # (R,) which sensor a ray belongs to
        self.column = np.concatenate([np.arange(n) for n in sizes])  # (R,) its column in that sensor's grid
        grids = [s.grid for s in sensors.values()]
        self.rows = np.array([g.shape[0] for g in grids], np.int64)
        self.cols = np.array([g.shape[1] for g in grids], np.int64)
        self.offset = np.concatenate([[0], np.cumsum(self.rows * self.cols)[:-1]]).astype(np.int64)
        self.slopes = np.concatenate([g.descending for g in grids])  # every grid, rows by decreasing slope
        self.mount = np.array([s.mount_height for s in sensors.values()], np.float64)
        # A LiDAR return counts only within its 3D range; a camera pixel sees whatever its ray meets.
        self.return_range = np.array([s.range if isinstance(s, Lidar) else np.inf for s in sensors.values()])

    def __call__(self, boxes: EgoBoxes) -> np.ndarray:
        """(M,) bool: box m of `boxes` is what some pixel or in-range LiDAR beam sees first."""
        seen = np.zeros(len(boxes), dtype=np.bool_)
        if len(boxes):
            _seen_boxes(self.origin_x, self.origin_y, self.direction_x, self.direction_y, self.ranges, self.sensor,
                        self.column, self.rows, self.cols, self.offset, self.slopes, self.mount, self.return_range,
                        boxes.centre[:, 0].copy(), boxes.centre[:, 1].copy(), boxes.cos, boxes.sin,
                        boxes.half_length, boxes.half_width, boxes.height, seen)
        return seen


@numba.njit(cache=True)
def _rows_above(slopes, offset, cols, column, rows, x, strict):
    """How many rows of the column (stored by decreasing slope) have slope > x (strict) or >= x."""
    lo, hi = 0, rows
    while lo < hi:
        mid = (lo + hi) // 2
        s = slopes[offset + mid * cols + column]
        if s > x or (not strict and s == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _seen_boxes(origin_x, origin_y, direction_x, direction_y, ranges, sensor, column, rows, cols, offset, slopes,
                mount, return_range, centre_x, centre_y, cos, sin, half_length, half_width, height, seen):
    n_boxes = centre_x.size
    reach = np.sqrt(half_length**2 + half_width**2)
    t_ins = np.empty(n_boxes)
    t_outs = np.empty(n_boxes)
    ids = np.empty(n_boxes, np.int64)
    for r in range(origin_x.size):
        ox, oy, ux0, uy0 = origin_x[r], origin_y[r], direction_x[r], direction_y[r]
        n = 0
        for m in range(n_boxes):
            ex, ey = centre_x[m] - ox, centre_y[m] - oy
            along = ex * ux0 + ey * uy0
            if abs(ey * ux0 - ex * uy0) > reach[m] + 1e-9 or along < -reach[m] - 1e-9:
                continue  # the ray's line misses the box's circle, or the box is behind the ray
            # the slab test of HorizontalRays.cast, operation for operation
            dx, dy = ox - centre_x[m], oy - centre_y[m]
            bx_, by_ = dx * cos[m] + dy * sin[m], -dx * sin[m] + dy * cos[m]
            ux = ux0 * cos[m] + uy0 * sin[m]
            uy = -ux0 * sin[m] + uy0 * cos[m]
            if abs(ux) < _TINY:
                ux = _TINY
            if abs(uy) < _TINY:
                uy = _TINY
            ax, bx = (-half_length[m] - bx_) / ux, (half_length[m] - bx_) / ux
            ay, by = (-half_width[m] - by_) / uy, (half_width[m] - by_) / uy
            t_in = max(max(min(ax, bx), min(ay, by)), _TINY)
            t_out = min(max(ax, bx), max(ay, by))
            if not (t_out >= t_in and t_in <= ranges[r]):
                continue
            k = n  # insertion by t_in, after equal ones (the stable order of the sort in HorizontalRays.cast)
            while k > 0 and t_ins[k - 1] > t_in:
                t_ins[k], t_outs[k], ids[k] = t_ins[k - 1], t_outs[k - 1], ids[k - 1]
                k -= 1
            t_ins[k], t_outs[k], ids[k] = t_in, t_out, m
            n += 1
        s = sensor[r]
        h, n_rows, n_cols, base, c = mount[s], rows[s], cols[s], offset[s], column[r]
        covered = -np.inf  # the highest slope a nearer layer of this ray covers
        for k in range(n):
            m, t_in = ids[k], t_ins[k]
            top = height[m]
            rise = top - h
            high = rise / (t_in if rise > 0 else t_outs[k])  # the front face's top, or the roof's far edge
            if not seen[m]:
                low = -h / t_in
                start = _rows_above(slopes, base, n_cols, c, n_rows, high, True)
                stop = min(_rows_above(slopes, base, n_cols, c, n_rows, low, False),
                           _rows_above(slopes, base, n_cols, c, n_rows, covered, True))
                if math.isinf(return_range[s]):
                    seen[m] = stop > start
                else:
                    for j in range(start, stop):  # PixelHits.geometry, then the LiDAR's range
                        slope = slopes[base + j * n_cols + c]
                        z_front = h + slope * t_in
                        distance = (top - h) / slope if z_front > top else t_in
                        if np.hypot(distance, min(z_front, top) - h) <= return_range[s]:
                            seen[m] = True
                            break
            covered = max(covered, high)
