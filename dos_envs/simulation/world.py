"""The DOS world: actors on a highway-env road network, stepped at the simulation frequency.

`World` is the clock, the ego (highway-env's kinematic bicycle `Vehicle`) and its progress along its route,
composed with the parts that do the rest: the actors and their registry (`dos_envs.simulation.actors`),
the traffic signals (`signals`), the driver model that moves the vehicles (`drivers`: IDM on
bumper-to-bumper gaps, stop lines, yielding to anything in or about to enter a vehicle's corridor) and the
ego's contacts (`contacts`). Pedestrians walk paths and may wait at a point until a trigger fires; scripted
actors start on a `Trigger` (`triggers`), as DOS's scenario_runner scenarios do, and may be paced to the ego
by a behaviour (`behaviours`).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from highway_env.road.road import Road

from dos_envs.simulation.actors import (CAR_SIZE, LIGHT_POLE_SIZE, STOP_SIGN_SIZE, ActorRegistry, EgoVehicle,
                                        MovingActor)
from dos_envs.simulation.contacts import Contacts
from dos_envs.simulation.drivers import DriverModel, Obstacles
from dos_envs.simulation.layout import Layout
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import Actors, ActorKind, LightState, Scene
from dos_envs.simulation.signals import Signals, TrafficSignal
from dos_envs.simulation.triggers import Trigger


class World:
    """The clock, the ego and every other actor. `step(acceleration, steering)` advances one simulation step.

    Its parts: `actors` (every actor but the ego, by id), `signals` (the lights' plan and the stop-sign
    approaches), `drivers` (the vehicles' driver model) and `contacts` (what the ego touches)."""

    def __init__(self, layout: Layout, route: Path, ego_s: float, ego_speed: float, dt: float,
                 signal: TrafficSignal | None = None, stop_sign_approaches: set[str] | None = None):
        self.layout, self.route, self.dt, self.time = layout, route, dt, 0.0
        self.signals = Signals(signal or TrafficSignal({}), stop_sign_approaches or set())
        self.road = Road(layout.network)
        pos, heading = route.position(ego_s), route.heading_at(ego_s)
        self.ego = EgoVehicle(self.road, pos, heading, ego_speed)
        self.actors = ActorRegistry()
        self.drivers = DriverModel(self.actors, self.signals)
        self.contacts = Contacts(self.actors, self.ego)
        self.ego_s = ego_s
        self.ego_accel = 0.0  # [m/s^2] over the last step, smoothed (a launching ego arrives early)
        self.ego_stop_points = layout.stop_points_on(route)  # (route s of stop line, approach)

    # -- building -----------------------------------------------------------------------------------
    def add_signal_poles(self) -> None:
        """A traffic-light pole at each of the layout's pole places whose approach the signal plan controls."""
        for approach, (position, heading) in self.layout.light_poles.items():
            if approach in self.signals.plan.plans:
                self.actors.add_static(kind=ActorKind.TRAFFIC_LIGHT, position=position, heading=heading + np.pi,
                                       size=LIGHT_POLE_SIZE, approach=approach)

    def add_stop_signs(self) -> None:
        """A stop sign beside the stop line of each stop-sign approach, at the right of its traffic."""
        for approach in sorted(self.signals.stop_sign_approaches):  # a set's order changes between processes
            line = self.layout.stop_lines[approach]
            h = line.heading
            right = np.array([np.sin(h), -np.cos(h)])
            self.actors.add_static(kind=ActorKind.STOP_SIGN, position=line.position + right * (line.half_width + 1.5),
                                   heading=h + np.pi, size=STOP_SIGN_SIZE, approach=approach)

    # -- state --------------------------------------------------------------------------------------
    def light_state(self, approach: str) -> LightState:
        """The state of `approach`'s light now."""
        return self.signals.light_state(approach, self.time)

    def present_near(self, radius: float) -> list[MovingActor]:
        """The present actors within `radius` of the ego: a rule that looks a bounded distance ahead culls a
        town's traffic with this before projecting it onto the route."""
        present = self.actors.present()
        near = np.hypot(*(present.position - self.ego.position).T) < radius
        return [a for a, keep in zip(present.actors, near) if keep]

    def scene(self) -> Scene:
        present = self.actors.present()
        n = len(present.actors)
        heading = np.array([a.heading for a in present.actors], np.float64)
        size = np.array([a.size for a in present.actors], np.float64).reshape(n, 3)
        # each velocity by the scalar maths, as it always was (numpy's vector cos may differ in the last bit)
        velocity = np.array([(a.speed * math.cos(h), a.speed * math.sin(h))
                             for a, h in zip(present.actors, heading.tolist())], np.float64).reshape(n, 2)
        moving = Actors(id=np.array([a.id for a in present.actors], np.int64),
                        kind=np.array([a.kind for a in present.actors], np.int8), position=present.position.copy(),
                        heading=heading, velocity=velocity, length=size[:, 0], width=size[:, 1], height=size[:, 2],
                        light_state=np.zeros(n, np.int8), parked=np.zeros(n, bool),
                        hazard=np.array([a.hazard for a in present.actors], bool))
        e = self.ego
        vel = e.speed * np.array([np.cos(e.heading), np.sin(e.heading)])
        return Scene(self.time, e.position.copy(), float(e.heading), vel, (*CAR_SIZE,),
                     moving.concat(self._static_scene()))

    def _static_scene(self) -> Actors:
        """The static actors' rows (built once by the registry) with the traffic lights' states now."""
        rows = self.actors.static_rows()
        states = rows.actors.light_state.copy()
        for k, approach in rows.lights:
            states[k] = self.light_state(approach)
        return replace(rows.actors, light_state=states)  # concat copies: the cache is never handed out

    # -- dynamics -----------------------------------------------------------------------------------
    def step(self, acceleration: float, steering: float) -> None:
        dt = self.dt
        present = self.actors.present()
        obstacles = Obstacles.of(self.ego, present)  # as everyone stands before anyone moves
        row = {a.id: i for i, a in enumerate(present.actors, start=1)}
        ego_speed = self.ego.speed
        drivers = self._start_and_pace(row, ego_speed)
        if drivers:
            self.drivers.drive(drivers, [row[a.id] for a in drivers], obstacles, self.time, dt)
        self.actors.advance(dt)
        self.ego.act({"acceleration": float(acceleration), "steering": float(steering)})
        self.ego.step(dt)
        if self.ego.speed < 0:
            self.ego.speed = 0.0
        self.ego_accel += 0.5 * ((self.ego.speed - ego_speed) / dt - self.ego_accel)
        self.time += dt

    def _start_and_pace(self, row: dict[int, int], ego_speed: float) -> list[MovingActor]:
        """The script of this step: actors wait for their triggers (crashed ones stand), those whose trigger
        fires now start at their launch speed, pedestrians walk at their own pace, and behaviours set the
        vehicles' cruise speeds. Returns the vehicles the driver model drives this step: those present at its
        start (`row`, their rows in its obstacles)."""

        def fires(trigger: Trigger) -> bool:
            light = self.light_state(trigger.green_for) if trigger.green_for else None
            return trigger.update(self.ego_s, ego_speed, self.ego_accel, self.time, light)

        drivers = []
        for a in self.actors.moving:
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
        return drivers
