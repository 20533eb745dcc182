"""Scripted behaviours that make a scenario meet the ego however it drives (design §2).

A behaviour sets a moving actor's cruise speed every simulation step (`MovingActor.behaviour`); the actor's
IDM control still brakes for whatever is in its way, within its own acceleration limits. Adding a way for an
actor to adapt to the ego is adding a class here.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dos_envs.simulation.actors import Behaviour, MovingActor, WorldState
from dos_envs.simulation.triggers import arrival_time


@dataclass
class PaceEgo(Behaviour):
    """Holds the actor's rear `offset` metres ahead of the ego's front along the route (negative: behind),
    matching the ego's speed between `min_speed` and `max_speed`: a platoon beside the ego that neither falls
    behind a slower ego nor runs away from a faster one, so it keeps occluding whatever the ego's pace. It
    never slows below `min_speed` for the ego (traffic does not stop because a car beside it does), and
    corrects its place by at most `max_correction` m/s, so that braking for a hazard is not undone by the
    formation. `shift` maps the actor's path s to route s (parallel lanes)."""

    offset: float
    shift: float
    min_speed: float
    max_speed: float = 15.0
    gain: float = 0.3  # [1/s] closing speed per metre of formation error
    max_correction: float = 1.5  # [m/s]

    def target_speed(self, world: WorldState, actor: MovingActor) -> float:
        rear = actor.s + self.shift - actor.size[0] / 2
        error = world.ego_s + world.ego.LENGTH / 2 + self.offset - rear
        correction = float(np.clip(self.gain * error, -self.max_correction, self.max_correction))
        return float(np.clip(world.ego.speed + correction, self.min_speed, self.max_speed))


class EgoArrival(NamedTuple):
    """A prediction of when the ego reaches a conflict point."""

    eta: float  # [s] from now
    hesitating: bool = False  # it stands although it may go


@dataclass
class CruiseArrival:
    """The ego's predicted arrival at route s `conflict_s` (for `SyncArrival`) when nothing holds it: its speed
    now, and its acceleration while it speeds up (`arrival_time`); a standing ego is far off."""

    conflict_s: float

    def __call__(self, world: WorldState) -> EgoArrival:
        v = world.ego.speed
        if v < 0.5:
            return EgoArrival(30.0, hesitating=True)
        return EgoArrival(arrival_time(self.conflict_s - world.ego_s, v, max(world.ego_accel, 0.0), max(v, 1.0)))


@dataclass
class SyncArrival(Behaviour):
    """Paces the actor to reach its path s `conflict_s` when the ego reaches the conflict, by the ego's
    predicted arrival `predict(world)`, within [min_speed, max_speed] (scenario_runner's SyncArrival, bounded
    by what a car can do). It adapts for as long as it is hidden: it speeds up for an ego that comes early and
    slows for a late one, so an ego that eases off in its turn and then speeds up again still meets it. Within
    `commit_distance` of the conflict (before it can come into the ego's view past the occluder) it commits to
    the speed it wants then and from then on moves at constant velocity, as any driver would predict it.
    Once it has slowed
    for an ego that waits of its own accord, it never speeds up again: an agent that saw it and waits for it
    to pass is not run down by a car that rushes when the ego goes."""

    conflict_s: float
    predict: Callable[[WorldState], EgoArrival]
    min_speed: float
    max_speed: float
    commit_distance: float = 20.0  # [m]
    committed: float | None = None  # the speed it committed to
    cap: float = np.inf  # the lowest speed it has slowed to for a hesitating ego

    def target_speed(self, world: WorldState, actor: MovingActor) -> float:
        if self.committed is not None:
            return self.committed
        distance = self.conflict_s - (actor.s + actor.size[0] / 2)
        arrival = self.predict(world)
        wanted = distance / arrival.eta if arrival.eta > 1e-3 else self.max_speed
        wanted = float(np.clip(wanted, self.min_speed, self.max_speed))
        if arrival.hesitating:
            self.cap = min(self.cap, wanted)
        if distance <= self.commit_distance:
            self.committed = min(wanted, self.cap)
        return min(wanted, self.cap)
