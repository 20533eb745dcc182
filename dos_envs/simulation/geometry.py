"""Small vectorised geometry helpers shared by the simulator, sensors, labels and rendering."""
from __future__ import annotations

from dataclasses import dataclass

import math

import numba
import numpy as np


@dataclass(frozen=True)
class Frame:
    """A local frame placed in the world: local points are rotated by `angle`, then moved to `origin`. The
    identity frame maps every point to itself bit for bit."""

    origin: tuple[float, float] = (0.0, 0.0)
    angle: float = 0.0

    def point(self, p) -> np.ndarray:
        c, s = np.cos(self.angle), np.sin(self.angle)
        return np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]]) + np.asarray(self.origin, float)

    def local(self, p) -> np.ndarray:
        """The inverse of `point`: a world point in the frame."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        d = np.asarray(p, float) - np.asarray(self.origin, float)
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def box_corners(position: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) of oriented boxes, counter-clockwise from front-left... front-right."""
    position = np.atleast_2d(position)
    heading, length, width = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (heading, length, width))
    c, s = np.cos(heading), np.sin(heading)
    fwd = np.stack([c, s], -1) * (length / 2)[:, None]  # (N, 2)
    left = np.stack([-s, c], -1) * (width / 2)[:, None]
    return np.stack([position + fwd + left, position - fwd + left, position - fwd - left, position + fwd - left], 1)


def boxes_overlap(corners_a: np.ndarray, corners_b: np.ndarray) -> np.ndarray:
    """Separating-axis test for pairs of oriented boxes: (N, 4, 2) x (N, 4, 2) -> (N,) bool."""
    a, b = np.asarray(corners_a), np.asarray(corners_b)
    axes = np.concatenate([a[:, 1:3] - a[:, 0:2], b[:, 1:3] - b[:, 0:2]], axis=1)  # (N, 4, 2) edge normals
    axes = np.stack([-axes[..., 1], axes[..., 0]], -1)
    pa = np.einsum("nkd,nad->nka", axes, a)  # (N, 4 axes, 4 corners)
    pb = np.einsum("nkd,nad->nka", axes, b)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)


@numba.njit(cache=True)
def _corners(x, y, heading, length, width):
    """One box's corners (4, 2), as box_corners makes them."""
    c, s = math.cos(heading), math.sin(heading)
    fx, fy, lx, ly = c * (length / 2), s * (length / 2), -s * (width / 2), c * (width / 2)
    return np.array([[x + fx + lx, y + fy + ly], [x - fx + lx, y - fy + ly],
                     [x - fx - lx, y - fy - ly], [x + fx - lx, y + fy - ly]])


@numba.njit(cache=True)
def box_overlaps(position, heading, length, width, positions, headings, lengths, widths):
    """(N,) bool: the box (position (2,), heading, length, width) overlaps box n of (N, 2), (N,)...: the test of
    boxes_overlap(box_corners(...)) compiled for one box against few (a step's contact check)."""
    a = _corners(position[0], position[1], heading, length, width)
    out = np.zeros(positions.shape[0], np.bool_)
    for n in range(positions.shape[0]):
        b = _corners(positions[n, 0], positions[n, 1], headings[n], lengths[n], widths[n])
        out[n] = not (_separated(a, b, a) or _separated(a, b, b))
    return out


@numba.njit(cache=True)
def _separated(a, b, edges):
    """Whether a normal of the first two edges of `edges` (one of the boxes) separates boxes a and b."""
    for e in range(2):
        nx, ny = -(edges[e + 1, 1] - edges[e, 1]), edges[e + 1, 0] - edges[e, 0]
        pa, pb = a[:, 0] * nx + a[:, 1] * ny, b[:, 0] * nx + b[:, 1] * ny
        if pa.max() < pb.min() or pb.max() < pa.min():
            return True
    return False


def polygon_mask(polygon, x_min, y_min, resolution, shape):
    """Boolean mask of grid cells whose centres lie inside `polygon` (K, 2), cropped to its bounding box.

    Returns (mask, (i0, j0)) with mask[i, j] <-> cell (i0 + i, j0 + j), or (None, (0, 0)) if off-grid.
    Even-odd rule, so concave polygons work.
    """
    mask, i0, j0 = _polygon_mask(np.ascontiguousarray(polygon, dtype=np.float64), float(x_min), float(y_min),
                                 float(resolution), int(shape[0]), int(shape[1]))
    return (mask, (i0, j0)) if mask.size else (None, (0, 0))


@numba.njit(cache=True)
def _polygon_mask(poly, x_min, y_min, resolution, rows, cols):
    """`polygon_mask` compiled (a layout paints hundreds of strips per reset, a BEV raster a polygon per
    object): the cells of the polygon's bounding box, then the even-odd rule over its edges."""
    j0 = max(math.floor((poly[:, 0].min() - x_min) / resolution), 0)
    j1 = min(math.ceil((poly[:, 0].max() - x_min) / resolution), cols)
    i0 = max(math.floor((poly[:, 1].min() - y_min) / resolution), 0)
    i1 = min(math.ceil((poly[:, 1].max() - y_min) / resolution), rows)
    if j1 <= j0 or i1 <= i0:
        return np.zeros((0, 0), np.bool_), 0, 0
    inside = np.zeros((i1 - i0, j1 - j0), np.bool_)
    n = poly.shape[0]
    for k in range(n):
        x1, y1, x2, y2 = poly[k, 0], poly[k, 1], poly[(k + 1) % n, 0], poly[(k + 1) % n, 1]
        for i in range(i1 - i0):
            py = y_min + (i0 + i + 0.5) * resolution
            if (y1 > py) == (y2 > py):
                continue
            x_at = x1 + (py - y1) * (x2 - x1) / (y2 - y1 + 1e-12)
            for j in range(j1 - j0):
                if x_min + (j0 + j + 0.5) * resolution < x_at:
                    inside[i, j] = not inside[i, j]
    return inside, i0, j0


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
