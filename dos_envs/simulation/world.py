"""The DOS world: actors on a highway-env road network, stepped at the simulation frequency.

Background and scripted vehicles follow fixed paths (sequences of highway-env lanes) with IDM longitudinal
control whose gaps are bumper-to-bumper (they use both vehicles' real lengths), stop at red lights and
stop signs and yield to anything in, or about to enter, their corridor. Pedestrians walk paths and may wait
at a point until a trigger fires. The ego uses highway-env's kinematic bicycle `Vehicle`.
Scripted actors start on a `Trigger`, as DOS's scenario_runner scenarios do.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property

import numba
import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

from dos_envs.simulation.behaviours import Behaviour, arrival_time
from dos_envs.simulation.geometry import box_overlaps
from dos_envs.simulation.layout import Layout
from dos_envs.simulation.path import Path, PathBundle, bundle_pose
from dos_envs.simulation.scene import Actors, ActorKind, LightState, Scene
from dos_envs.contract import EGO_SIZE

# Actor sizes: (length, width, height) [m]
CAR_SIZE = EGO_SIZE  # the ego is a sedan like the others
VAN_SIZE = (5.2, 2.0, 2.2)
TRUCK_SIZE = (10.0, 2.5, 3.6)
PEDESTRIAN_SIZE = (0.5, 0.5, 1.75)
CHILD_SIZE = (0.4, 0.4, 1.2)
LIGHT_POLE_SIZE = (0.5, 0.5, 4.5)
STOP_SIGN_SIZE = (0.3, 0.3, 2.2)
LOOKAHEAD = 50.0  # [m] how far ahead vehicles look for obstacles
HORIZONS = np.array([0.0, 1.0, 2.0])  # [s] an obstacle now and predicted at constant velocity
CORRIDOR_OFFSETS = np.arange(-2.0, LOOKAHEAD, 1.0)  # [m] a driver's corridor samples, along its path from it


@dataclass
class Trigger:
    """Fires once the ego's predicted time to reach `route_s` along its route (from its current speed and,
    when it speeds up, its acceleration: a launching ego is early) drops below `time`, or its distance below
    `distance` (so a cautious ego that slows down still meets its scenario), or the clock reaches `clock`.
    A standing ego fires it only by distance: the hazard waits for the ego's own progress."""

    route_s: float
    time: float
    distance: float = 8.0
    clock: float = np.inf
    green_for: str | None = None  # fires only while this approach's light is green (the ego's, for a runner)
    armed_from: float = -np.inf  # [m] fires only once the ego is past this route s (e.g. on the hazard's block)
    fired_at: float | None = None

    @classmethod
    def never(cls) -> "Trigger":
        """A trigger that never fires: the actor waits all episode (e.g. for a gap that never comes)."""
        return cls(route_s=np.inf, time=-1.0, distance=-np.inf)

    @classmethod
    def at_time(cls, clock: float) -> "Trigger":
        """A trigger that fires at a fixed episode time (actors timed against a signal plan)."""
        return cls(route_s=np.inf, time=-1.0, distance=-np.inf, clock=clock)

    def update(self, ego_s: float, ego_speed: float, ego_accel: float, now: float,
               light: LightState | None = None) -> bool:
        """`light`: the state of `green_for`'s light now, when it has one."""
        if self.fired_at is None and ego_s >= self.armed_from and (self.green_for is None or light == LightState.GREEN):
            gap = self.route_s - ego_s
            if now >= self.clock - 1e-9 or gap <= self.distance or arrival_time(gap, ego_speed, ego_accel) <= self.time:
                self.fired_at = now
        return self.fired_at is not None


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


@dataclass
class TrafficSignal:
    """Fixed-time plan shared by one signal group: list of (state, duration) for each approach, cyclic."""

    plans: dict[str, list[tuple[LightState, float]]]
    offset: float = 0.0
    offsets: dict[str, float] = field(default_factory=dict)  # per approach, where it differs from `offset`
    _cycles: dict[str, float] = field(default_factory=dict, repr=False, compare=False)  # plan lengths, as asked

    @classmethod
    def north_south_first(cls, green: float = 60.0, yellow: float = 3.0, all_red: float = 1.0,
                          cross_green: float = 29.0, green_at: float = 0.0) -> "TrafficSignal":
        """Two phases, each ending in yellow and an all-red: north/south approaches green, then east/west.
        The north/south green starts at episode time `green_at` (before that, the east/west phase ends)."""
        ns_red = all_red + cross_green + yellow + all_red
        ns = [(LightState.GREEN, green), (LightState.YELLOW, yellow), (LightState.RED, ns_red)]
        ew = [(LightState.RED, green + yellow + all_red), (LightState.GREEN, cross_green),
              (LightState.YELLOW, yellow), (LightState.RED, all_red)]
        cycle = green + yellow + ns_red
        if not 0.0 <= green_at <= ns_red:
            raise ValueError(f"green_at must be in [0, {ns_red}] s, got {green_at}")
        return cls({"s": ns, "n": ns, "e": ew, "w": ew}, offset=(cycle - green_at) % cycle)

    @classmethod
    def combine(cls, signals: dict[str, "TrafficSignal"]) -> "TrafficSignal":
        """One signal for many junctions, each with its own plan: approach `a` of `signals[name]` becomes
        approach `{name}{a}` (the approach names of a `Junction` called `name`)."""
        plans, offsets = {}, {}
        for name, signal in signals.items():
            for approach, plan in signal.plans.items():
                plans[name + approach] = plan
                offsets[name + approach] = signal.offsets.get(approach, signal.offset)
        return cls(plans, offsets=offsets)

    def state(self, approach: str, t: float) -> LightState:
        plan = self.plans.get(approach)
        if not plan:
            return LightState.NONE
        cycle = self._cycles.get(approach)
        if cycle is None:  # every driver asks each step: the plan's length once
            cycle = self._cycles[approach] = sum(d for _, d in plan)
        tau = (t + self.offsets.get(approach, self.offset)) % cycle
        for state, d in plan:
            if tau < d:
                return state
            tau -= d
        return plan[-1][0]


class World:
    """All actors and the clock. `step(acceleration, steering)` advances one simulation step."""

    def __init__(self, layout: Layout, route: Path, ego_s: float, ego_speed: float, dt: float,
                 signal: TrafficSignal | None = None, stop_sign_approaches: set[str] | None = None):
        self.layout, self.route, self.dt, self.time = layout, route, dt, 0.0
        self.signal = signal or TrafficSignal({})
        self.stop_sign_approaches = stop_sign_approaches or set()
        self.road = Road(layout.network)
        pos, heading = route.position(ego_s), route.heading_at(ego_s)
        self.ego = EgoVehicle(self.road, pos, heading, ego_speed)
        self.moving: list[MovingActor] = []
        self.static: list[StaticActor] = []
        self._next_id = 1
        self._static_actors: Actors | None = None  # the static actors' rows of the scene, built once
        self._lights: list[tuple[int, str]] = []  # their traffic lights: (row, approach)
        self._paths: tuple[dict[int, int], PathBundle] | None = None  # the moving actors' paths, bundled once
        self._static_radius = np.zeros(0)  # the static actors' bounding-circle radii, built with their rows
        # (clock and actor count, present actors, their positions, their bounding-circle radii)
        self._present: tuple = (None, [], np.zeros((0, 2)), np.zeros(0))
        self._lights_at: tuple[float | None, dict] = (None, {})  # (clock, approach -> light state then)
        self.ego_s = ego_s
        self.ego_accel = 0.0  # [m/s^2] over the last step, smoothed (a launching ego arrives early)
        self.ego_stop_points = self.stop_points_on(route)  # (route s of stop line, approach)

    # -- building -----------------------------------------------------------------------------------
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
        self._static_actors = None
        return actor

    def remove_parked(self, where: Callable[[StaticActor], bool]) -> None:
        """Take away the parked vehicles `where` says (a scenario parks its own vehicles there)."""
        self.static = [a for a in self.static if not (a.parked and where(a))]
        self._static_actors = None

    def add_signal_poles(self) -> None:
        for approach, (position, heading) in self.layout.light_poles.items():
            if approach in self.signal.plans:
                self.add_static(kind=ActorKind.TRAFFIC_LIGHT, position=position, heading=heading + np.pi,
                                size=LIGHT_POLE_SIZE, approach=approach)

    def add_stop_signs(self) -> None:
        for approach in sorted(self.stop_sign_approaches):  # a set's order changes between processes
            line = self.layout.stop_lines[approach]
            h = line.heading
            right = np.array([np.sin(h), -np.cos(h)])
            self.add_static(kind=ActorKind.STOP_SIGN, position=line.position + right * (line.half_width + 1.5),
                            heading=h + np.pi, size=STOP_SIGN_SIZE, approach=approach)

    def stop_points_on(self, path: Path) -> list[tuple[float, str]]:
        """Stop lines a path crosses heading the same way: (path s, approach)."""
        out = []
        for approach, line in self.layout.stop_lines.items():
            s, lat = path.project(line.position[None])
            if abs(lat[0]) <= line.half_width + 0.5 and 0 < s[0] < path.length:
                if abs(np.cos(path.heading_at(s[0]) - line.heading)) > 0.9:
                    out.append((float(s[0]), approach))
        return sorted(out)

    # -- state --------------------------------------------------------------------------------------
    def light_state(self, approach: str) -> LightState:
        """The light's state now; kept per clock tick, since every driver asks for every stop line ahead."""
        if self._lights_at[0] != self.time:
            self._lights_at = (self.time, {})
        states = self._lights_at[1]
        if approach not in states:
            states[approach] = self.signal.state(approach, self.time)
        return states[approach]

    def light_id(self, approach: str) -> int | None:
        """The id of the traffic light that controls `approach` (None where there is none)."""
        return next((a.id for a in self.static if a.kind == ActorKind.TRAFFIC_LIGHT and a.approach == approach), None)

    def present(self) -> list[MovingActor]:
        """Moving actors that exist now (scripted ones that appear on a trigger are absent before it). Who is
        present and where changes only in `step` (which advances the clock) and when a pedestrian is hit, so
        the list and the positions are kept until then: every rule and view reads them each step."""
        key = (self.time, len(self.moving))
        if self._present[0] != key:
            present = [a for a in self.moving if not a.absent]
            self._present = (key, present, np.array([a.position for a in present]).reshape(-1, 2),
                             np.array([a.radius for a in present]))
        return self._present[1]

    def present_near(self, radius: float) -> list[MovingActor]:
        """The present actors within `radius` of the ego: a rule that looks a bounded distance ahead culls a
        town's traffic with this before projecting it onto the route."""
        present = self.present()
        near = np.hypot(*(self._present[2] - self.ego.position).T) < radius
        return [a for a, keep in zip(present, near) if keep]

    def scene(self) -> Scene:
        present = self.present()
        n = len(present)
        heading = np.array([a.heading for a in present], np.float64)
        size = np.array([a.size for a in present], np.float64).reshape(n, 3)
        # each velocity by the scalar maths, as it always was (numpy's vector cos may differ in the last bit)
        velocity = np.array([(a.speed * math.cos(h), a.speed * math.sin(h))
                             for a, h in zip(present, heading.tolist())], np.float64).reshape(n, 2)
        moving = Actors(id=np.array([a.id for a in present], np.int64), kind=np.array([a.kind for a in present], np.int8),
                        position=self._present[2].copy(), heading=heading, velocity=velocity, length=size[:, 0],
                        width=size[:, 1], height=size[:, 2], light_state=np.zeros(n, np.int8),
                        parked=np.zeros(n, bool), hazard=np.array([a.hazard for a in present], bool))
        e = self.ego
        vel = e.speed * np.array([np.cos(e.heading), np.sin(e.heading)])
        return Scene(self.time, e.position.copy(), float(e.heading), vel, (*CAR_SIZE,),
                     moving.concat(self._static_scene()))

    def _static_scene(self, lights: bool = True) -> Actors:
        """The static actors' rows (a town has hundreds of poles, signs and parked cars): built once, with
        only the traffic lights' states filled in at each call (`lights`; the cache itself otherwise, which
        the caller must not change)."""
        if self._static_actors is None:
            self._static_actors = Actors.from_rows([
                dict(id=a.id, kind=a.kind, position=a.position, heading=a.heading, length=a.size[0],
                     width=a.size[1], height=a.size[2], parked=a.parked) for a in self.static])
            self._lights = [(k, a.approach) for k, a in enumerate(self.static) if a.kind == ActorKind.TRAFFIC_LIGHT]
            self._static_radius = np.hypot(self._static_actors.length, self._static_actors.width) / 2
        if not lights:
            return self._static_actors
        states = self._static_actors.light_state.copy()
        for k, approach in self._lights:
            states[k] = self.light_state(approach)
        return replace(self._static_actors, light_state=states)  # concat copies: the cache is never handed out

    # -- dynamics -----------------------------------------------------------------------------------
    def _boxes(self):
        """Positions, headings, velocities, sizes of every actor that can block a vehicle: ego first. Parked
        vehicles stand in parking lanes, which no vehicle's lane corridor reaches (tests/test_town.py checks
        every parked vehicle of the DOS streets and the town), so they are left out: a town has hundreds."""
        e = self.ego
        present = self.present()
        pos = np.concatenate([e.position[None], self._present[2]])
        hd = [e.heading] + [a.heading for a in present]
        sp = [e.speed] + [a.speed for a in present]
        size = [CAR_SIZE] + [a.size for a in present]
        return present, pos, np.array(hd), np.array(sp), np.array(size)

    def _leader_gaps(self, drivers: list[MovingActor], rows: list[int], pos, hd, sp, size):
        """Bumper-to-bumper gap and along-path speed of the nearest obstacle in each driver's corridor ahead,
        now or predicted (constant velocity) within 2 s. Each corridor is the driver's path sampled every
        metre over the next LOOKAHEAD metres; `rows` are the drivers' rows in the arrays. Only (driver,
        obstacle) pairs that can meet are evaluated: an obstacle farther from the driver than the corridor's
        reach plus its own 2 s of travel cannot be in it, so the cull changes no result (and keeps a town's
        traffic from costing drivers x obstacles). The pairs are one compiled loop (`_nearest_in_corridors`)."""
        if self._paths is None:  # every vehicle's path, once (actors never join a world after it is built)
            self._paths = {id(a): k for k, a in enumerate(self.moving)}, PathBundle([a.path for a in self.moving])
        index, bundle = self._paths
        path = np.array([index[id(d)] for d in drivers])
        rows = np.asarray(rows)
        reach = LOOKAHEAD + 15.0 + sp * HORIZONS[-1]  # (M,) corridor length, its width and 2 s of travel
        yields = np.array([d.yields and d.s >= d.blind_until_s for d in drivers])
        own = np.array([(d.s, d.size[0], d.size[1] / 2, d.speed) for d in drivers]).reshape(-1, 4)  # s, length, half width, speed
        gaps, lead_speeds = np.full(len(drivers), np.inf), np.zeros(len(drivers))
        _nearest_in_corridors(path, *bundle.arrays(), CORRIDOR_OFFSETS, rows, yields, own, pos, hd, np.cos(hd),
                              np.sin(hd), sp, size, reach, HORIZONS, gaps, lead_speeds)
        return np.maximum(gaps, 0.0), np.maximum(lead_speeds, 0.0)

    def _stop_gap(self, actor: MovingActor) -> float:
        """Gap to the first stop line this vehicle must stop at (red, catchable yellow, unserved stop sign)."""
        front = actor.s + actor.size[0] / 2
        for s_line, approach in actor.stop_points:
            d = s_line - front
            if d < -1.0:
                continue
            if approach in self.stop_sign_approaches and approach not in actor.stopped_at_sign:
                if actor.speed < 0.3 and d < 3.0:
                    actor.stopped_at_sign.add(approach)
                    continue
                return max(d, 0.0)
            if not actor.obeys_lights:
                continue
            state = self.light_state(approach)
            if state == LightState.RED or (state == LightState.YELLOW and d > actor.speed**2 / (2 * actor.comfort_decel)):
                return max(d, 0.0)
        return np.inf

    def _idm(self, actor: MovingActor, gap: float, leader_speed: float) -> float:
        v, v0 = actor.speed, actor.target_speed
        acc = actor.max_accel * (1 - (v / max(v0, 0.1)) ** 4)
        if math.isfinite(gap):
            dv = v - leader_speed
            s_star = actor.min_gap + v * actor.headway + v * dv / (2 * math.sqrt(actor.max_accel * actor.comfort_decel))
            acc -= actor.max_accel * (max(s_star, actor.min_gap) / max(gap, 0.1)) ** 2
        return float(max(acc, -actor.max_decel))

    def step(self, acceleration: float, steering: float) -> None:
        dt = self.dt
        present, pos, hd, sp, size = self._boxes()
        row = {a.id: i for i, a in enumerate(present, start=1)}
        ego_speed = self.ego.speed

        def fires(trigger: Trigger) -> bool:
            light = self.light_state(trigger.green_for) if trigger.green_for else None
            return trigger.update(self.ego_s, ego_speed, self.ego_accel, self.time, light)

        drivers = []
        for a in self.moving:
            if a.crashed:
                a.speed = 0.0
                continue
            if a.appears_on is not None and not fires(a.appears_on):
                a.speed = 0.0
                continue
            if a.start is not None and not fires(a.start):
                if a.wait_s is None or a.s >= a.wait_s:
                    a.speed = 0.0
                    continue
            elif a.start is not None and a.launch_speed is not None and a.start.fired_at == self.time:
                a.speed = max(a.speed, a.launch_speed)
            if a.kind == ActorKind.PEDESTRIAN:
                fired = a.start is not None and a.start.fired_at is not None
                a.speed = a.launch_speed if (fired and a.launch_speed) else a.target_speed
            elif a.id in row:  # (one that appeared this very step starts looking next step)
                if a.behaviour is not None:
                    a.target_speed = a.behaviour.target_speed(self, a)
                drivers.append(a)
        if drivers:
            gaps, lead_speeds = self._leader_gaps(drivers, [row[a.id] for a in drivers], pos, hd, sp, size)
            for a, gap, lead_v in zip(drivers, gaps, lead_speeds):
                stop = self._stop_gap(a)
                if stop < gap:
                    gap, lead_v = stop, 0.0
                a.speed = max(a.speed + self._idm(a, gap, lead_v) * dt, 0.0)
        left = False
        for a in self.moving:
            if not a.crashed:
                a.s += a.speed * dt
                left |= a.leaves_at_end and a.s - a.size[0] / 2 > a.path.length
        if left:
            self.moving = [a for a in self.moving if not (a.leaves_at_end and a.s - a.size[0] / 2 > a.path.length)]
        self.ego.act({"acceleration": float(acceleration), "steering": float(steering)})
        self.ego.step(dt)
        if self.ego.speed < 0:
            self.ego.speed = 0.0
        self.ego_accel += 0.5 * ((self.ego.speed - ego_speed) / dt - self.ego_accel)
        self.time += dt

    def ego_contacts(self) -> list[tuple[int, ActorKind, bool]]:
        """Actors whose box overlaps the ego's now: (id, kind, parked), moving ones first. Boxes can touch only
        where their bounding circles do, so the exact test runs on those alone (most steps: none)."""
        present = self.present()
        static = self._static_scene(lights=False)
        ego_radius = np.hypot(*CAR_SIZE[:2]) / 2
        near_moving = np.flatnonzero(np.hypot(*(self._present[2] - self.ego.position).T) <= self._present[3] + ego_radius)
        near_static = np.flatnonzero(np.hypot(*(static.position - self.ego.position).T) <= self._static_radius + ego_radius)
        if not len(near_moving) and not len(near_static):
            return []
        moving = [present[k] for k in near_moving]
        pos = np.concatenate([self._present[2][near_moving], static.position[near_static]])
        heading = np.concatenate([np.array([a.heading for a in moving], float), static.heading[near_static]])
        length = np.concatenate([np.array([a.size[0] for a in moving], float), static.length[near_static]])
        width = np.concatenate([np.array([a.size[1] for a in moving], float), static.width[near_static]])
        hit = box_overlaps(self.ego.position, float(self.ego.heading), CAR_SIZE[0], CAR_SIZE[1], pos, heading, length, width)
        found = [(a.id, a.kind, False) for a in moving]
        found += [(int(static.id[k]), ActorKind(static.kind[k]), bool(static.parked[k])) for k in near_static]
        return [f for f, h in zip(found, hit) if h]

    def crash(self, actor_id: int) -> None:
        """A hit vehicle stops where it is; a hit pedestrian is knocked out of the scene (so the route can
        go on, as in CARLA where the walker is thrown aside)."""
        for a in self.moving:
            if a.id == actor_id:
                a.crashed = True
                if a.kind == ActorKind.PEDESTRIAN:
                    self.moving.remove(a)
                return


@numba.njit(cache=True)
def _nearest_in_corridors(path, first, last, shift, starts, s0, axis, direction, heading, offsets, rows, yields, own,
                          pos, hd, cos_hd, sin_hd, sp, size, reach, horizons, gaps, lead_speeds):
    """`World._leader_gaps`'s pair loop: for each yielding driver d (row rows[d] of pos, hd, sp, size; path
    path[d] of the PathBundle whose arrays follow; own (D, 4): path s, length, half width, speed), its corridor
    sampled at `offsets` along its path, then the smallest gap to an obstacle m within reach[m] of it whose box,
    now or at a horizon, lies across the corridor sample nearest to it; the first of equal gaps in
    (horizon, m) order. Writes gaps[d] and the obstacle's speed along the corridor (now; 0 for a predicted
    one) into lead_speeds[d]."""
    n_off = offsets.size
    px, py, ph = np.empty(n_off), np.empty(n_off), np.empty(n_off)
    for d in range(rows.size):
        if not yields[d]:
            continue
        r = rows[d]
        s, length, half_width, speed = own[d, 0], own[d, 1], own[d, 2], own[d, 3]
        for j in range(n_off):
            px[j], py[j], ph[j] = bundle_pose(path[d], s + offsets[j], first, last, shift, starts, s0, axis,
                                              direction, heading)
        for h in range(horizons.size):
            t = horizons[h]
            for m in range(pos.shape[0]):
                ax, ay = pos[r, 0] - pos[m, 0], pos[r, 1] - pos[m, 1]
                if m == r or not math.sqrt(ax * ax + ay * ay) < reach[m]:
                    continue
                qx, qy = pos[m, 0] + sp[m] * cos_hd[m] * t, pos[m, 1] + sp[m] * sin_hd[m] * t
                k, nearest = 0, np.inf
                for j in range(n_off):
                    dx, dy = qx - px[j], qy - py[j]
                    if dx * dx + dy * dy < nearest:
                        k, nearest = j, dx * dx + dy * dy
                dx, dy = qx - px[k], qy - py[k]
                c, sn = math.cos(ph[k]), math.sin(ph[k])
                along = dx * c + dy * sn
                lat = -dx * sn + dy * c
                rel = hd[m] - ph[k]
                half_across = abs(size[m, 0] / 2 * math.sin(rel)) + abs(size[m, 1] / 2 * math.cos(rel))
                half_along = abs(size[m, 0] / 2 * math.cos(rel)) + abs(size[m, 1] / 2 * math.sin(rel))
                gap = offsets[k] + along - length / 2 - half_along
                inside = abs(lat) < half_width + half_across + 0.3 and abs(along) <= 0.75
                # a predicted intrusion only matters if the driver would be there by then
                if inside and gap > -length / 2 and (t == 0 or gap < speed * t + 5.0) and gap < gaps[d]:
                    gaps[d] = gap
                    lead_speeds[d] = sp[m] * math.cos(rel) if t == 0 else 0.0
