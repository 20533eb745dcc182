"""When scripted actors start: a `Trigger` fires on the ego's predicted arrival at a place, its distance
to it or the clock, as DOS's scenario_runner scenarios start theirs. `arrival_time` is the prediction, which
the behaviours that pace actors to the ego (`dos_envs.simulation.behaviours`) share."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dos_envs.simulation.scene import LightState


def arrival_time(distance: float, speed: float, accel: float, top_speed: float = np.inf) -> float:
    """Seconds to cover `distance` from `speed` at constant `accel` (>= 0) up to `top_speed`; inf when the
    mover stands and does not accelerate."""
    if distance <= 0.0:
        return 0.0
    speed, accel = max(speed, 0.0), max(accel, 0.0)
    if accel < 1e-6 or speed >= top_speed:
        return distance / speed if speed > 1e-3 else np.inf
    t_top = (top_speed - speed) / accel
    d_top = speed * t_top + 0.5 * accel * t_top**2
    if d_top >= distance:
        return (-speed + np.sqrt(speed**2 + 2 * accel * distance)) / accel
    return t_top + (distance - d_top) / top_speed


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
