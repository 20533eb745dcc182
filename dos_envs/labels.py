"""Privileged training labels (design §5), computed from a recorded episode (a list of `Scene`s at 10 Hz).

Grid convention (used by every BEV label here and by everything that consumes them):
    ego frame of the labelled frame t: x forward, y left, metres.
    BEV grid BEV_SIZE × BEV_SIZE = 50 × 50 cells of RES = 1 m, x ∈ X_RANGE = [−20, 30), y ∈ Y_RANGE = [−25, 25).
    array[..., row, col] with row = floor((x − X_RANGE[0]) / RES), col = floor((y − Y_RANGE[0]) / RES),
    i.e. the row is the x (forward) cell and the column the y (left) cell; cell centres at x = −19.5 + row.

Labels of frame t (`build_labels`):
- "bev_map" (8, 50, 50) float32, the CenterPoint target: 0 object heat (Gaussian around each actor's centre
  cell, radius from the box size as in CenterPoint/CornerNet, pedestrian boxes scaled ×PEDESTRIAN_SCALE for
  the radius as in the paper), 1–2 offset (x, y) of the actor centre from its cell centre in metres,
  3–4 extent (length, width), 5–6 heading relative to ego as (sin, cos), 7 speed (m/s). The heading is
  encoded as sin/cos because oncoming traffic sits at ±π, where a wrapped angle jumps. Channels 1–7
  are written only at each actor's centre cell (the heat peak, value 1). Cars, trucks and pedestrians are
  objects (parked or moving); traffic lights and stop signs are not (they are the traffic-sign label).
- "occupancy" (4, 50, 50) float32 in [0, 1]: the objects at t + k·0.5 s (k = 1..4), occluded ones included,
  in the frame-t ego frame: the fraction of each cell covered by boxes (4×4 samples per cell), and 1 at
  each object's centre cell so that a pedestrian smaller than a cell still leaves a mark.
- "occupancy_hidden" (4, 50, 50) bool, when the ids of the actors hidden from the ego's sensors at t are
  given: the cells the occupancy of those actors alone covers (splits occupancy metrics into seen/unseen).
- "bev_map_visible" (8, 50, 50) float32, with the same ids: "bev_map" of the objects the sensors see at t only,
  the label of a single-frame detector (a hidden actor is nothing it can know of; it is what memory must add).
- "future_valid" (4,) bool: False for the steps past the end of the episode (the last state is repeated).
- "waypoints" (4, 2) float32: the ego's own positions at t + k·0.5 s in the frame-t ego frame.
- "light_state" int64 (LightState), "stop_sign" int64 (0/1): passed through from the simulator.
"""
from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from dos_envs.simulation.geometry import box_corners, polygon_mask
from dos_envs.simulation.scene import ActorKind, Actors, Scene

BEV_SIZE = 50
RES = 1.0
X_RANGE = (-20.0, 30.0)
Y_RANGE = (-25.0, 25.0)
BEV_CHANNELS = 8
FUTURE_STEPS = 4  # T_f
FUTURE_DT = 0.5  # seconds between future steps
# m: a BEV label centre whose box length (channel 3) is below this is a pedestrian's (0.5 m; cars are 4 m+);
# the heat map is class-agnostic, and losses and metrics that treat pedestrians apart read the class this way
PEDESTRIAN_MAX_LENGTH = 1.5
PEDESTRIAN_SCALE = 2.0  # paper appendix: box scale factor for pedestrians (and bicycles) in the heat map
MIN_OVERLAP = 0.1  # CenterPoint's Gaussian-radius parameter
MIN_RADIUS = 0.5  # cells (CenterPoint's 2-cell minimum would erase the pedestrian scaling at 1 m cells)
OCCUPANCY_SUBSAMPLES = 4  # samples per cell side for the coverage fraction
OBJECT_KINDS = (ActorKind.CAR, ActorKind.TRUCK, ActorKind.PEDESTRIAN)
_IS_OBJECT = np.isin(np.arange(len(ActorKind)), OBJECT_KINDS)  # by kind: a look-up costs less than np.isin


def grid_index(points_ego: np.ndarray) -> np.ndarray:
    """Ego-frame points (..., 2) -> integer (row, col) cells (..., 2); may lie outside [0, BEV_SIZE)."""
    p = np.asarray(points_ego, dtype=np.float64)
    origin = np.array([X_RANGE[0], Y_RANGE[0]])
    return np.floor((p - origin) / RES).astype(np.int64)


def inside_grid(x, y):
    """Whether ego-frame points (x, y) (scalars or arrays alike) lie inside the BEV grid."""
    return (x >= X_RANGE[0]) & (x < X_RANGE[1]) & (y >= Y_RANGE[0]) & (y < Y_RANGE[1])


def cell_centres(cells: np.ndarray) -> np.ndarray:
    """Integer (row, col) cells (..., 2) -> ego-frame (x, y) of the cell centres."""
    origin = np.array([X_RANGE[0], Y_RANGE[0]])
    return origin + (np.asarray(cells) + 0.5) * RES


def objects(actors: Actors) -> Actors:
    """The actors that are BEV objects (cars, trucks, pedestrians)."""
    return actors.subset(_IS_OBJECT[actors.kind])


def heat_radius(length: np.ndarray, width: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Gaussian radius in cells per box: CornerNet's `gaussian_radius` (used by CenterPoint) in float.

    The three quadratics are solved exactly (the original omits the 1/(2a) and relies on CenterPoint's
    2-cell minimum); the radius then scales linearly with the box, so the paper's ×PEDESTRIAN_SCALE of
    pedestrian boxes doubles their radius. Clipped below at MIN_RADIUS.
    """
    scale = np.where(np.asarray(kind) == ActorKind.PEDESTRIAN, PEDESTRIAN_SCALE, 1.0)
    h = np.asarray(length, dtype=np.float64) * scale / RES
    w = np.asarray(width, dtype=np.float64) * scale / RES
    m = MIN_OVERLAP

    def root(a, b, c):  # larger root of a r^2 - b r + c = 0 written as CornerNet's (a, b, c)
        return (b + np.sqrt(b**2 - 4 * a * c)) / (2 * a)

    r1 = root(1.0, h + w, w * h * (1 - m) / (1 + m))
    r2 = root(4.0, 2 * (h + w), (1 - m) * w * h)
    r3 = root(4 * m, -2 * m * (h + w), (m - 1) * w * h)
    return np.maximum(np.minimum(np.minimum(r1, r2), r3), MIN_RADIUS)


def bev_map(scene: Scene, actors: Actors | None = None) -> np.ndarray:
    """The (8, 50, 50) CenterPoint target of the objects among `actors` (default: all of `scene`'s) in
    `scene`'s ego frame."""
    out = np.zeros((BEV_CHANNELS, BEV_SIZE, BEV_SIZE), dtype=np.float32)
    obj = objects(scene.actors if actors is None else actors)
    if len(obj) == 0:
        return out
    centres = scene.to_ego_frame(obj.position)
    cells = grid_index(centres)
    inside = np.all((cells >= 0) & (cells < BEV_SIZE), axis=1)
    radii = heat_radius(obj.length, obj.width, obj.kind)
    offsets = centres - cell_centres(cells)
    headings = obj.heading - scene.ego_heading
    speeds = np.hypot(obj.velocity[:, 0], obj.velocity[:, 1])
    rows, cols = np.meshgrid(np.arange(BEV_SIZE), np.arange(BEV_SIZE), indexing="ij")
    for i in np.flatnonzero(inside):
        r, c = cells[i]
        sigma = (2 * radii[i] + 1) / 6  # CenterNet: diameter / 6
        d2 = (rows - r) ** 2 + (cols - c) ** 2
        window = (np.abs(rows - r) <= np.ceil(radii[i])) & (np.abs(cols - c) <= np.ceil(radii[i]))
        heat = np.where(window, np.exp(-d2 / (2 * sigma**2)), 0.0)
        np.maximum(out[0], heat, out=out[0])
        out[1:, r, c] = (*offsets[i], obj.length[i], obj.width[i], np.sin(headings[i]), np.cos(headings[i]), speeds[i])
    return out


def occupancy(actors: Actors, frame: Scene) -> np.ndarray:
    """(50, 50) coverage in [0, 1] of the objects among `actors` (any time) rasterised in `frame`'s ego frame."""
    obj = objects(actors)
    n_sub = BEV_SIZE * OCCUPANCY_SUBSAMPLES
    fine = np.zeros((n_sub, n_sub), dtype=bool)
    if len(obj) == 0:
        return np.zeros((BEV_SIZE, BEV_SIZE), dtype=np.float32)
    corners = frame.to_ego_frame(box_corners(obj.position, obj.heading, obj.length, obj.width))  # (N, 4, 2)
    for poly in corners:
        # polygon_mask indexes [i, j] = [its y, its x]; swapping the coordinates gives [row, col] = [x, y].
        mask, (i0, j0) = polygon_mask(poly[:, ::-1], Y_RANGE[0], X_RANGE[0], RES / OCCUPANCY_SUBSAMPLES, fine.shape)
        if mask is not None:
            fine[i0 : i0 + mask.shape[0], j0 : j0 + mask.shape[1]] |= mask
    coarse = _coverage(fine, OCCUPANCY_SUBSAMPLES)
    cells = grid_index(frame.to_ego_frame(obj.position))
    cells = cells[np.all((cells >= 0) & (cells < BEV_SIZE), axis=1)]
    coarse[cells[:, 0], cells[:, 1]] = 1.0
    return coarse.astype(np.float32)


@numba.njit(cache=True)
def _coverage(fine, k):
    """The share of each k x k block of `fine` that is True (numpy's multi-axis mean of the same blocks costs
    about 0.8 ms; this, a few microseconds)."""
    out = np.zeros((fine.shape[0] // k, fine.shape[1] // k))
    for i in range(fine.shape[0]):
        for j in range(fine.shape[1]):
            if fine[i, j]:
                out[i // k, j // k] += 1.0
    return out / (k * k)


def future_frames(num_frames: int, t: int, frame_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices of t + k·FUTURE_DT (k = 1..T_f), clipped to the episode, and whether each is real."""
    step = int(round(FUTURE_DT * frame_rate))
    wanted = t + step * np.arange(1, FUTURE_STEPS + 1)
    return np.minimum(wanted, num_frames - 1), wanted < num_frames


def build_labels(
    scenes: Sequence[Scene], t: int, frame_rate: float = 10.0, light_state: int = 0, stop_sign: bool = False,
    hidden_ids: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """All labels of frame `t` of an episode recorded as `scenes` at `frame_rate` Hz (see module docstring);
    `hidden_ids`: ids of the actors the ego's sensors do not see at t (adds "occupancy_hidden" and "bev_map_visible")."""
    if not 0 <= t < len(scenes):
        raise IndexError(f"frame {t} outside an episode of {len(scenes)} frames")
    now = scenes[t]
    idx, valid = future_frames(len(scenes), t, frame_rate)
    out = {
        "bev_map": bev_map(now),
        "occupancy": np.stack([occupancy(scenes[k].actors, now) for k in idx]),
        "future_valid": valid,
        "waypoints": np.stack([now.to_ego_frame(scenes[k].ego_position) for k in idx]).astype(np.float32),
        "light_state": np.int64(light_state),
        "stop_sign": np.int64(bool(stop_sign)),
    }
    if hidden_ids is not None:
        hidden = [scenes[k].actors.subset(np.isin(scenes[k].actors.id, hidden_ids)) for k in idx]
        out["occupancy_hidden"] = np.stack([occupancy(a, now) > 0 for a in hidden])
        out["bev_map_visible"] = bev_map(now, now.actors.subset(~np.isin(now.actors.id, hidden_ids)))
    return out
