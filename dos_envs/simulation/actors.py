"""The world's actors: their sizes, the static ones (parked vehicles, traffic-light poles, stop signs), the
moving ones (vehicles and pedestrians on paths, with their driver model's parameters and their script), the
ego (highway-env's kinematic bicycle), and `ActorRegistry`, which numbers them and keeps what every reader
of a step asks for (who is present and where, the static actors' scene rows)."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple, Protocol

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from dos_envs.contract import EGO_SIZE
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import Actors, ActorKind, LightState
from dos_envs.simulation.triggers import Trigger

# Actor sizes: (length, width, height) [m]
CAR_SIZE = EGO_SIZE  # the ego is a sedan like the others
VAN_SIZE = (5.2, 2.0, 2.2)
TRUCK_SIZE = (10.0, 2.5, 3.6)
PEDESTRIAN_SIZE = (0.5, 0.5, 1.75)
CHILD_SIZE = (0.4, 0.4, 1.2)
LIGHT_POLE_SIZE = (0.5, 0.5, 4.5)
STOP_SIGN_SIZE = (0.3, 0.3, 2.2)


class WorldState(Protocol):
    """What a behaviour reads of the world its actor moves in: the clock, the ego and its progress along its
    route, and the lights. `dos_envs.simulation.world.World` is one; naming only these lets the actors be
    declared below the world that is built of them."""

    time: float
    ego: "EgoVehicle"
    ego_s: float  # the ego's progress along its route [m]
    ego_accel: float  # [m/s^2], smoothed

    def light_state(self, approach: str) -> LightState: ...


class Behaviour:
    """Paces a scripted actor to the ego (design §2): sets the actor's cruise speed every simulation step;
    the actor's driver model still brakes for whatever is in its way, within its own acceleration limits.
    The kinds are in `dos_envs.simulation.behaviours`."""

    def target_speed(self, world: WorldState, actor: "MovingActor") -> float:
        raise NotImplementedError


@dataclass
class StaticActor:
    id: int
    kind: ActorKind
    position: np.ndarray
    heading: float
    size: tuple[float, float, float]
    parked: bool = False
    approach: str | None = None  # traffic lights: the approach they control


@dataclass
class MovingActor:
    """A vehicle or pedestrian moving along `path` (arc length `s`)."""

    id: int
    kind: ActorKind
    path: Path
    s: float
    speed: float
    size: tuple[float, float, float]
    target_speed: float
    hazard: bool = False
    obeys_lights: bool = True
    yields: bool = True
    start: Trigger | None = None  # stands still at `wait_s` until this fires
    wait_s: float | None = None  # where to wait for `start` (None: where placed)
    # not in the world (indoors, in a garage, out of view) until this fires, then on its way; the same trigger
    # as `start` for an actor that appears and goes at once
    appears_on: Trigger | None = None
    launch_speed: float | None = None  # speed set when the trigger fires (scripted actors start "rolling")
    stop_points: list[tuple[float, str]] = field(default_factory=list)  # (path s of stop line, approach)
    max_accel: float = 2.0
    comfort_decel: float = 3.0
    max_decel: float = 8.0
    headway: float = 1.2
    min_gap: float = 2.0
    crashed: bool = False
    stopped_at_sign: set = field(default_factory=set)
    behaviour: Behaviour | None = None  # sets target_speed every step (dos_envs.simulation.behaviours)
    leaves_at_end: bool = False  # leaves the world once past its path's end (town traffic driving out of view)
    blind_until_s: float = -np.inf  # [m] before this path s it yields to nobody (a car pulling out into traffic)

    _pose_at: tuple = field(default=(None, None, None), repr=False, compare=False)  # (s, position, heading)

    def _pose(self) -> tuple:
        if self._pose_at[0] != self.s:  # many readers per step: the path lookup once per move
            self._pose_at = (self.s, *self.path.pose(self.s))
        return self._pose_at

    @property
    def absent(self) -> bool:
        """Not in the world yet: it appears on a trigger that has not fired."""
        return self.appears_on is not None and self.appears_on.fired_at is None

    @property
    def position(self) -> np.ndarray:
        return self._pose()[1]

    @property
    def heading(self) -> float:
        return self._pose()[2]

    @cached_property
    def radius(self) -> float:
        """The radius of the box's bounding circle [m]."""
        return float(np.hypot(*self.size[:2]) / 2)


class EgoVehicle(Vehicle):
    """highway-env's kinematic bicycle; the lane lookup over the whole network is skipped (the env tracks
    route progress itself), which is where stock highway-env spends most of a step."""

    LENGTH, WIDTH = CAR_SIZE[0], CAR_SIZE[1]
    MIN_SPEED = 0.0

    def on_state_update(self) -> None:
        pass


class Present(NamedTuple):
    """The moving actors in the world now (scripted ones that appear on a trigger are absent before it)."""

    actors: list[MovingActor]
    position: np.ndarray  # (N, 2)
    radius: np.ndarray  # (N,) their boxes' bounding-circle radii


class StaticRows(NamedTuple):
    """The static actors' scene rows, built once: a town has hundreds of poles, signs and parked cars."""

    actors: Actors  # light states all NONE: the world fills in its lights' states
    radius: np.ndarray  # (N,) their boxes' bounding-circle radii
    lights: list[tuple[int, str]]  # the traffic lights: (row, approach)


class ActorRegistry:
    """Every actor of a world but the ego, each with an id unique in its world: the moving ones (`moving`) and
    the static ones (`static`), in the order they were added."""

    def __init__(self) -> None:
        self.moving: list[MovingActor] = []
        self.static: list[StaticActor] = []
        self._next_id = 1
        self._static_rows: StaticRows | None = None
        self._moves = 0  # how often the actors have moved (`advance`), which dates `_present`
        self._present: tuple = (None, Present([], np.zeros((0, 2)), np.zeros(0)))  # (date, what was present)

    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def add_moving(self, **kwargs) -> MovingActor:
        actor = MovingActor(id=self.new_id(), **kwargs)
        self.moving.append(actor)
        return actor

    def add_static(self, **kwargs) -> StaticActor:
        actor = StaticActor(id=self.new_id(), **kwargs)
        self.static.append(actor)
        self._static_rows = None
        return actor

    def remove_parked(self, where: Callable[[StaticActor], bool]) -> None:
        """Take away the parked vehicles `where` says (a scenario parks its own vehicles there)."""
        self.static = [a for a in self.static if not (a.parked and where(a))]
        self._static_rows = None

    def light_id(self, approach: str) -> int | None:
        """The id of the traffic light that controls `approach` (None where there is none)."""
        return next((a.id for a in self.static if a.kind == ActorKind.TRAFFIC_LIGHT and a.approach == approach), None)

    def present(self) -> Present:
        """The moving actors present now, with their positions. Who is present and where changes only when
        the actors move (`advance`) and when one is taken away (a hit pedestrian), so they are kept until
        then: every rule and view reads them each step."""
        date = (self._moves, len(self.moving))
        if self._present[0] != date:
            present = [a for a in self.moving if not a.absent]
            self._present = (date, Present(present, np.array([a.position for a in present]).reshape(-1, 2),
                                           np.array([a.radius for a in present])))
        return self._present[1]

    def static_rows(self) -> StaticRows:
        """The static actors' scene rows, built once (and again after a static actor is added or taken away).
        The cache itself: the caller must not change it."""
        if self._static_rows is None:
            rows = Actors.from_rows([
                dict(id=a.id, kind=a.kind, position=a.position, heading=a.heading, length=a.size[0],
                     width=a.size[1], height=a.size[2], parked=a.parked) for a in self.static])
            lights = [(k, a.approach) for k, a in enumerate(self.static) if a.kind == ActorKind.TRAFFIC_LIGHT]
            self._static_rows = StaticRows(rows, np.hypot(rows.length, rows.width) / 2, lights)
        return self._static_rows

    def advance(self, dt: float) -> None:
        """Move every moving actor that has not crashed along its path at its speed for `dt` seconds, and take
        away those that left the world past their path's end."""
        left = False
        for a in self.moving:
            if not a.crashed:
                a.s += a.speed * dt
                left |= a.leaves_at_end and a.s - a.size[0] / 2 > a.path.length
        if left:
            self.moving = [a for a in self.moving if not (a.leaves_at_end and a.s - a.size[0] / 2 > a.path.length)]
        self._moves += 1
