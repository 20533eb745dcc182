"""The ego's contacts with the other actors, and what a collision does to the actor it hits (the collision
rule, `dos_envs.scoring.criteria.Collisions`, asks for both at every simulation step)."""
from __future__ import annotations

import numpy as np

from dos_envs.simulation.actors import CAR_SIZE, ActorRegistry, EgoVehicle
from dos_envs.simulation.geometry import box_overlaps
from dos_envs.simulation.scene import ActorKind


class Contacts:
    """Contacts between the ego and the actors of `actors`."""

    def __init__(self, actors: ActorRegistry, ego: EgoVehicle):
        self.actors, self.ego = actors, ego

    def with_ego(self) -> list[tuple[int, ActorKind, bool]]:
        """Actors whose box overlaps the ego's now: (id, kind, parked), moving ones first. Boxes can touch only
        where their bounding circles do, so the exact test runs on those alone (most steps: none)."""
        present = self.actors.present()
        static = self.actors.static_rows()
        ego_radius = np.hypot(*CAR_SIZE[:2]) / 2
        near_moving = np.flatnonzero(np.hypot(*(present.position - self.ego.position).T) <= present.radius + ego_radius)
        near_static = np.flatnonzero(np.hypot(*(static.actors.position - self.ego.position).T) <= static.radius + ego_radius)
        if not len(near_moving) and not len(near_static):
            return []
        moving = [present.actors[k] for k in near_moving]
        pos = np.concatenate([present.position[near_moving], static.actors.position[near_static]])
        heading = np.concatenate([np.array([a.heading for a in moving], float), static.actors.heading[near_static]])
        length = np.concatenate([np.array([a.size[0] for a in moving], float), static.actors.length[near_static]])
        width = np.concatenate([np.array([a.size[1] for a in moving], float), static.actors.width[near_static]])
        hit = box_overlaps(self.ego.position, float(self.ego.heading), CAR_SIZE[0], CAR_SIZE[1], pos, heading, length, width)
        found = [(a.id, a.kind, False) for a in moving]
        found += [(int(static.actors.id[k]), ActorKind(static.actors.kind[k]), bool(static.actors.parked[k]))
                  for k in near_static]
        return [f for f, h in zip(found, hit) if h]

    def crash(self, actor_id: int) -> None:
        """A hit vehicle stops where it is; a hit pedestrian is knocked out of the scene (so the route can
        go on, as in CARLA where the walker is thrown aside)."""
        for a in self.actors.moving:
            if a.id == actor_id:
                a.crashed = True
                if a.kind == ActorKind.PEDESTRIAN:
                    self.actors.moving.remove(a)
                return
