"""Placement helpers the scenarios share: curbside parking and background traffic along a path."""
from __future__ import annotations

import numpy as np

from dos_envs.simulation.actors import CAR_SIZE, TRUCK_SIZE
from dos_envs.simulation.behaviours import PaceEgo
from dos_envs.simulation.geometry import Frame
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World


def park_vehicles(world: World, rng: np.random.Generator, y: float, x_start: float, x_end: float,
                  size: tuple[float, float, float], tight: bool = False, frame: Frame = Frame()) -> None:
    """Fill the curb y between x_start and x_end of a street along +x (placed in the world by `frame`) with
    parked vehicles facing +x.

    Gaps are 0.6-1.2 m when `tight` (a solid wall, e.g. the vans that hide a crossing), else 0.8-6 m.
    """
    x = x_start + 0.3
    while x + size[0] <= x_end:
        world.actors.add_static(kind=ActorKind.CAR, position=frame.point([x + size[0] / 2, y + rng.uniform(-0.1, 0.1)]),
                                heading=frame.angle + float(rng.uniform(-0.02, 0.02)), size=size, parked=True)
        x += size[0] + (rng.uniform(0.6, 1.0) if tight else rng.uniform(0.8, 6.0))


def add_lane_traffic(world: World, path: Path, count: int, speed: float, rng: np.random.Generator,
                     first_s: float = 0.0, truck_share: float = 0.2, gap_range=(12.0, 30.0),
                     waiting: bool = False) -> None:
    """`count` background vehicles along `path`, starting at `first_s`, with real-length gaps between them,
    cruising at about `speed` (or, when `waiting`, at rest and then going up to it: a queue at a light)."""
    s = first_s
    for _ in range(count):
        truck = rng.random() < truck_share
        size = TRUCK_SIZE if truck else CAR_SIZE
        s += size[0] / 2
        if s > path.length - 5:
            return
        v = speed * rng.uniform(0.9, 1.05)
        world.actors.add_moving(kind=ActorKind.TRUCK if truck else ActorKind.CAR, path=path, s=s,
                                speed=0.0 if waiting else v, size=size, target_speed=v,
                                stop_points=world.layout.stop_points_on(path))
        s += size[0] / 2 + rng.uniform(*gap_range)


def add_pacing_trucks(world: World, lane: Path, first_s: float, count: int, speed: float,
                      rng: np.random.Generator, ego_front: float | None = None, appears_on: Trigger | None = None,
                      leaves_at_end: bool = False) -> None:
    """A close platoon of trucks in the lane beside the ego, at the ego's speed, the first one's rear at
    `first_s`. They stay between the ego and the hazard and brake for it through the ordinary yielding rule.
    Each truck paces the ego (`PaceEgo`), holding its place in the formation whatever the ego's speed, so
    neither slowing down nor speeding up takes the ego out of their shadow; the spacing starts at IDM's
    equilibrium gap for `speed` with a 2 m minimum gap, and IDM keeps them apart if the ego's pace changes.
    The trucks themselves drive with a 0.5 m minimum gap: they stop right at the hazard, as a queue does at a
    crosswalk, so the hazard stays in their shadow until the ego is close (with 2 m, a truck's front stopped
    about 4 m short of #2's pedestrians, and the sight line past it showed them 10-11 m out).
    `ego_front` is the ego front's route s the formation is set from (default: now); trucks that come into
    the world on `appears_on` set it from where the ego will be then; `leaves_at_end` as `MovingActor`'s.
    """
    headway, formation_min_gap, min_gap = 0.5, 2.0, 0.5
    gap = 1.5 * (formation_min_gap + headway * speed)
    s = first_s + TRUCK_SIZE[0] / 2
    shift = float(world.route.project(lane.position(s)[None])[0][0]) - s  # lane s -> route s
    ego_front = world.ego_s + world.ego.LENGTH / 2 if ego_front is None else ego_front
    for _ in range(count):
        offset = s + shift - TRUCK_SIZE[0] / 2 - ego_front
        world.actors.add_moving(kind=ActorKind.TRUCK, path=lane, s=s, speed=speed, size=TRUCK_SIZE, target_speed=speed,
                                max_decel=7.0, headway=headway, min_gap=min_gap,
                                stop_points=world.layout.stop_points_on(lane),
                                behaviour=PaceEgo(offset, shift, min_speed=0.5 * speed), appears_on=appears_on,
                                leaves_at_end=leaves_at_end)
        s += TRUCK_SIZE[0] + gap + rng.uniform(0.0, 1.0)
