"""A drivable (or walkable) path: a dense polyline with arc length, sampled from highway-env lanes."""
from __future__ import annotations

from bisect import bisect_right
from typing import Sequence

import numba
import numpy as np
from highway_env.road.lane import AbstractLane

SAMPLE_STEP = 1.0  # [m] polyline resolution; lanes are straight or gently curved


class Path:
    """Polyline with cumulative arc length `s`; positions/headings interpolated, projection vectorised."""

    def __init__(self, points: np.ndarray):
        pts = np.asarray(points, dtype=np.float64)
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6]
        self.points = pts[keep]  # (K, 2)
        seg = np.diff(self.points, axis=0)  # (K-1, 2)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.seg_dir = seg / self.seg_len[:, None]
        self.s = np.r_[0.0, np.cumsum(self.seg_len)]  # (K,)
        self.length = float(self.s[-1])
        self.seg_heading = np.arctan2(self.seg_dir[:, 1], self.seg_dir[:, 0])
        self._s_list = self.s.tolist()  # scalar look-ups via bisect are much cheaper than numpy calls
        # per segment (start x, y, direction x, y, start s) and heading as Python floats, for `position`
        self._rows = np.column_stack([self.points[:-1], self.seg_dir, self.s[:-1]]).tolist()
        self._headings = self.seg_heading.tolist()
        self._occupied: dict[float, np.ndarray] = {}  # maybe_near's grid cells, per radius

    def __eq__(self, other) -> bool:
        return isinstance(other, Path) and np.array_equal(self.points, other.points)

    __hash__ = None

    @classmethod
    def from_lanes(cls, lanes: Sequence[AbstractLane]) -> "Path":
        pts = []
        for lane in lanes:
            n = max(int(np.ceil(lane.length / SAMPLE_STEP)), 1)
            pts.extend(lane.position(s, 0.0) for s in np.linspace(0.0, lane.length, n + 1))
        return cls(np.array(pts))

    @classmethod
    def through(cls, waypoints: Sequence[Sequence[float]]) -> "Path":
        """A piecewise-straight path through waypoints (used for pedestrians), densified."""
        wp = np.asarray(waypoints, dtype=np.float64)
        pts = [wp[0]]
        for a, b in zip(wp[:-1], wp[1:]):
            n = max(int(np.ceil(np.linalg.norm(b - a) / SAMPLE_STEP)), 1)
            pts.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
        return cls(np.array(pts))

    def _segment(self, s: float) -> int:
        return min(max(bisect_right(self._s_list, s) - 1, 0), len(self.seg_len) - 1)

    def position(self, s: float) -> np.ndarray:
        """Point at arc length s; beyond the ends the path extends straight."""
        return self.pose(s)[0]

    def heading_at(self, s: float) -> float:
        return self._headings[self._segment(s)]

    def pose(self, s: float) -> tuple[np.ndarray, float]:
        """`position(s)` and `heading_at(s)` with one segment look-up."""
        i = self._segment(s)
        x, y, dx, dy, s0 = self._rows[i]
        return np.array((x + dx * (s - s0), y + dy * (s - s0))), self._headings[i]

    def poses(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised `position` and `heading_at` for an array of arc lengths: ((..., 2), (...))."""
        s = np.asarray(s, dtype=np.float64)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.seg_len) - 1)
        return self.points[i] + self.seg_dir[i] * (s - self.s[i])[..., None], self.seg_heading[i]

    def maybe_near(self, points: np.ndarray, radius: float) -> np.ndarray:
        """A cheap superset of the points (M, 2) within `radius` of the path: those in or next to a grid cell
        that holds one of the path's points sampled every radius / 2 (a point within `radius` of the path is
        within 1.25 radius of a sample, and the cells are that big). Culls long paths before a `project`."""
        cell = 1.25 * radius

        def cells(p: np.ndarray) -> np.ndarray:
            ij = np.floor(p / cell).astype(np.int64)
            return ij[:, 0] * 1_000_003 + ij[:, 1]

        occupied = self._occupied.get(radius)
        if occupied is None:  # once per radius: the path never changes
            samples, _ = self.poses(np.r_[np.arange(0.0, self.length, radius / 2), self.length])
            ring = np.array([[di, dj] for di in (-1, 0, 1) for dj in (-1, 0, 1)]) * cell
            occupied = self._occupied[radius] = np.unique(cells((samples[None] + ring[:, None]).reshape(-1, 2)))
        return np.isin(cells(np.asarray(points, dtype=np.float64)), occupied)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left +) of world points (M, 2) on the path."""
        s, lateral, _ = self.project_full(points)
        return s, lateral

    def crossing(self, other: "Path") -> tuple[float, float]:
        """Arc lengths on this path and on `other` where they come closest (their crossing point), on `other`
        itself (not on its straight extensions beyond its ends, which a long route may well cross)."""
        s_other, lat = other.project(self.points)
        k = int(np.argmin(np.where((s_other >= 0.0) & (s_other <= other.length), np.abs(lat), np.inf)))
        return float(self.s[k]), float(s_other[k])

    def project_full(self, points: np.ndarray, s_from: float | None = None,
                     s_to: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like `project`, plus the path heading at each projection; optionally only onto [s_from, s_to]
        (a window around a vehicle keeps the per-step cost independent of the path's length)."""
        i0 = 0 if s_from is None else self._segment(s_from)
        i1 = len(self.seg_len) if s_to is None else self._segment(s_to) + 1
        points = np.ascontiguousarray(np.atleast_2d(points), dtype=np.float64)
        return _project(points, self.points, self.seg_dir, self.seg_len, self.s, self.seg_heading, i0, i1)


@numba.njit(cache=True)
def _project(points, path_points, seg_dir, seg_len, s, seg_heading, i0, i1):
    """`Path.project_full` onto segments i0..i1-1: per point the nearest point of those segments (the first
    of equal ones), where the path's first and last segments extend straight beyond its ends."""
    n_seg = seg_len.size
    out_s, out_lat, out_heading = np.empty(points.shape[0]), np.empty(points.shape[0]), np.empty(points.shape[0])
    for m in range(points.shape[0]):
        best, best_k, best_t, best_px, best_py = np.inf, i0, 0.0, 0.0, 0.0
        for k in range(i0, i1):
            px, py = points[m, 0] - path_points[k, 0], points[m, 1] - path_points[k, 1]
            t = px * seg_dir[k, 0] + py * seg_dir[k, 1]
            # before the first segment and after the last the path extends straight (the last's rule wins
            # on a one-segment path, as it did)
            lower = -np.inf if k == 0 and k < n_seg - 1 else 0.0
            upper = np.inf if k == n_seg - 1 else seg_len[k]
            t_c = min(max(t, lower), upper)
            dx, dy = px - t_c * seg_dir[k, 0], py - t_c * seg_dir[k, 1]
            if dx * dx + dy * dy < best:
                best, best_k, best_t, best_px, best_py = dx * dx + dy * dy, k, t_c, px, py
        out_lat[m] = seg_dir[best_k, 0] * best_py - seg_dir[best_k, 1] * best_px
        out_s[m] = s[best_k] + best_t
        out_heading[m] = seg_heading[best_k]
    return out_s, out_lat, out_heading


class PathBundle:
    """Many paths' segments in one set of arrays, for compiled look-ups of many poses at once (the world samples
    every vehicle's corridor each step). The segments of all paths are laid end to end on one arc-length axis
    (each path shifted past the one before); a look-up (`bundle_pose`) is clipped to its own path's segments,
    so it extends straight beyond the ends as `Path.poses` does, with the same numbers."""

    def __init__(self, paths: Sequence[Path]):
        seg_counts = np.array([len(p.seg_len) for p in paths])
        self.first = np.r_[0, np.cumsum(seg_counts)[:-1]]  # (P,) each path's first segment
        self.last = self.first + seg_counts - 1
        shift = np.r_[0.0, np.cumsum([p.length + 1.0 for p in paths])[:-1]]  # (P,)
        self.shift = shift
        self.starts = np.concatenate([p.points[:-1] for p in paths])  # (S, 2) segment start points
        self.s0 = np.concatenate([p.s[:-1] for p in paths])  # (S,) segment start arc length, on its own path
        self.axis = np.concatenate([p.s[:-1] + d for p, d in zip(paths, shift)])  # (S,) increasing
        self.dir = np.concatenate([p.seg_dir for p in paths])
        self.heading = np.concatenate([p.seg_heading for p in paths])

    def arrays(self) -> tuple:
        """What `bundle_pose` takes after the path index and arc length."""
        return self.first, self.last, self.shift, self.starts, self.s0, self.axis, self.dir, self.heading


@numba.njit(cache=True)
def bundle_pose(w, s, first, last, shift, starts, s0, axis, direction, heading):
    """(x, y, heading) at arc length s along path w of a `PathBundle` (its `arrays()`)."""
    i = min(max(np.searchsorted(axis, s + shift[w], side="right") - 1, first[w]), last[w])
    t = s - s0[i]
    return starts[i, 0] + direction[i, 0] * t, starts[i, 1] + direction[i, 1] * t, heading[i]
