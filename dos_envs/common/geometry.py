"""Small vectorised geometry helpers shared by the simulator, sensors, labels and rendering."""
from __future__ import annotations

from dataclasses import dataclass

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


def polygon_mask(polygon, x_min, y_min, resolution, shape):
    """Boolean mask of grid cells whose centres lie inside `polygon` (K, 2), cropped to its bounding box.

    Returns (mask, (i0, j0)) with mask[i, j] <-> cell (i0 + i, j0 + j), or (None, (0, 0)) if off-grid.
    Even-odd rule, so concave polygons work.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    j0 = max(int(np.floor((poly[:, 0].min() - x_min) / resolution)), 0)
    j1 = min(int(np.ceil((poly[:, 0].max() - x_min) / resolution)), shape[1])
    i0 = max(int(np.floor((poly[:, 1].min() - y_min) / resolution)), 0)
    i1 = min(int(np.ceil((poly[:, 1].max() - y_min) / resolution)), shape[0])
    if j1 <= j0 or i1 <= i0:
        return None, (0, 0)
    xs = x_min + (np.arange(j0, j1) + 0.5) * resolution
    ys = y_min + (np.arange(i0, i1) + 0.5) * resolution
    px, py = np.meshgrid(xs, ys)  # (rows, cols)
    inside = np.zeros(px.shape, dtype=bool)
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    for k in range(len(poly)):  # loop over polygon edges (few), vectorised over cells
        crosses = (y1[k] > py) != (y2[k] > py)
        x_at = x1[k] + (py - y1[k]) * (x2[k] - x1[k]) / (y2[k] - y1[k] + 1e-12)
        inside ^= crosses & (px < x_at)
    return inside, (i0, j0)


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
