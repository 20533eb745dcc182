"""The world state as plain numpy arrays: the one interface between the simulator and everything that
observes it (sensors, privileged labels, scoring, rendering).

Conventions: world frame in metres, x east, y north, heading in radians counter-clockwise from +x.
The ego frame has x forward, y left. Arrays are struct-of-arrays over N actors (ego excluded).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import IntEnum

import numpy as np


class ActorKind(IntEnum):
    CAR = 0
    TRUCK = 1
    PEDESTRIAN = 2
    TRAFFIC_LIGHT = 3  # a pole with a lamp box on top; `light_state` says its colour
    STOP_SIGN = 4


class LightState(IntEnum):
    """Traffic-light state, also the label class of design §5 (none/red/yellow/green)."""

    NONE = 0
    RED = 1
    YELLOW = 2
    GREEN = 3


class Ground(IntEnum):
    """Semantic classes of the rasterised road map (`RoadMap.grid`)."""

    OFFROAD = 0  # grass / building lots
    ROAD = 1
    LANE_MARK = 2
    SIDEWALK = 3
    STOP_LINE = 4
    CROSSWALK = 5
    PARKING = 6  # parking lane along the curb


def fields_equal(a, b) -> bool:
    """Value equality of two dataclass instances whose fields may be numpy arrays (fields declared with
    `compare=False` are left out)."""
    if type(a) is not type(b):
        return NotImplemented
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
               for x, y in ((getattr(a, f.name), getattr(b, f.name)) for f in fields(a) if f.compare))


@dataclass(eq=False)
class Actors:
    """N actors as arrays. `parked` marks static parked vehicles; `hazard` the scenario's scripted hazard."""

    id: np.ndarray  # (N,) int64, stable over an episode
    kind: np.ndarray  # (N,) int8, ActorKind
    position: np.ndarray  # (N, 2) float64, box centre, world frame
    heading: np.ndarray  # (N,) float64
    velocity: np.ndarray  # (N, 2) float64, world frame
    length: np.ndarray  # (N,) float64, along heading
    width: np.ndarray  # (N,) float64
    height: np.ndarray  # (N,) float64, box top above ground
    light_state: np.ndarray  # (N,) int8, LightState (NONE for non-lights)
    parked: np.ndarray  # (N,) bool
    hazard: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return int(self.id.shape[0])

    @classmethod
    def empty(cls) -> "Actors":
        return cls.from_rows([])

    @classmethod
    def from_rows(cls, rows: list[dict]) -> "Actors":
        """Build from a list of dicts with the field names above (missing flags default to False/NONE)."""
        n = len(rows)

        def col(name, dtype, default, shape=()):
            out = np.zeros((n, *shape), dtype=dtype)
            for i, r in enumerate(rows):
                out[i] = r.get(name, default)
            return out

        return cls(
            id=col("id", np.int64, 0),
            kind=col("kind", np.int8, 0),
            position=col("position", np.float64, 0.0, (2,)),
            heading=col("heading", np.float64, 0.0),
            velocity=col("velocity", np.float64, 0.0, (2,)),
            length=col("length", np.float64, 0.0),
            width=col("width", np.float64, 0.0),
            height=col("height", np.float64, 0.0),
            light_state=col("light_state", np.int8, 0),
            parked=col("parked", bool, False),
            hazard=col("hazard", bool, False),
        )

    def subset(self, mask: np.ndarray) -> "Actors":
        return Actors(**{k: v[mask] for k, v in self.__dict__.items()})

    def concat(self, other: "Actors") -> "Actors":
        return Actors(**{k: np.concatenate([v, getattr(other, k)]) for k, v in self.__dict__.items()})

    __eq__ = fields_equal


@dataclass(eq=False)
class Scene:
    """One instant of the world: ego state plus all other actors."""

    time: float
    ego_position: np.ndarray  # (2,)
    ego_heading: float
    ego_velocity: np.ndarray  # (2,)
    ego_extent: tuple[float, float, float] = (4.6, 1.9, 1.5)  # length, width, height
    actors: Actors = field(default_factory=Actors.empty)

    __eq__ = fields_equal

    @property
    def ego_speed(self) -> float:
        return float(np.hypot(*self.ego_velocity))

    def to_ego_frame(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> ego frame (x forward, y left)."""
        c, s = np.cos(self.ego_heading), np.sin(self.ego_heading)
        d = np.asarray(points, dtype=np.float64) - self.ego_position
        out = np.empty_like(d)  # filled column by column: np.stack costs more than the arithmetic here
        out[..., 0] = c * d[..., 0] + s * d[..., 1]
        out[..., 1] = -s * d[..., 0] + c * d[..., 1]
        return out


@dataclass
class RoadMap:
    """Rasterised ground semantics. grid[i, j] covers x in [x_min + j*res, +res), y in [y_min + i*res, +res)."""

    grid: np.ndarray  # (rows, cols) uint8, Ground
    x_min: float
    y_min: float
    resolution: float = 0.25

    @classmethod
    def blank(cls, x_min: float, x_max: float, y_min: float, y_max: float, resolution: float = 0.25) -> "RoadMap":
        cols = int(np.ceil((x_max - x_min) / resolution))
        rows = int(np.ceil((y_max - y_min) / resolution))
        return cls(np.zeros((rows, cols), dtype=np.uint8), x_min, y_min, resolution)

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Ground class at world points (..., 2); OFFROAD outside the map."""
        p = np.asarray(points)
        j = np.floor((p[..., 0] - self.x_min) / self.resolution).astype(np.int64)
        i = np.floor((p[..., 1] - self.y_min) / self.resolution).astype(np.int64)
        inside = (i >= 0) & (i < self.grid.shape[0]) & (j >= 0) & (j < self.grid.shape[1])
        out = np.zeros(p.shape[:-1], dtype=np.uint8)
        out[inside] = self.grid[i[inside], j[inside]]
        return out

    def paint_polygon(self, polygon: np.ndarray, ground: int) -> None:
        """Fill a convex or concave polygon (K, 2) in world coordinates with a ground class."""
        from dos_envs.simulation.geometry import polygon_mask

        mask, (i0, j0) = polygon_mask(polygon, self.x_min, self.y_min, self.resolution, self.grid.shape)
        if mask is not None:
            self.grid[i0 : i0 + mask.shape[0], j0 : j0 + mask.shape[1]][mask] = ground
