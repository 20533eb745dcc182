"""Scenario instances along DOS-Town's routes: DOS hazards and the adversarial events of long-route
benchmarks, each a small class that places its actors on one block or junction of the route and starts its
hazard on a `Trigger` matched to the ego's arrival, as the DOS scenarios do (design §10). Adding an event is
adding a class to `BLOCK_SCENARIOS` or `JUNCTION_SCENARIOS`.

A block instance works in the street frame of the ego's right curb (`dos_envs.common.town.Curb`): x along the
ego's travel from the junction it leaves, the ego's lane centre at y = -LANE_WIDTH / 2, the parking lane's at
`curb.y`; the same frame as the #1 street's, so the geometry reads the same.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dos_envs.common.geometry import Frame
from dos_envs.common.layout import LEFT_OF, OPPOSITE
from dos_envs.common.path import Path
from dos_envs.common.scene import ActorKind
from dos_envs.common.town import CURB_Y, LANE_WIDTH, PARKING_WIDTH, SIDEWALK_Y, Curb, Node, Town, junction_name
from dos_envs.common.world import CAR_SIZE, PEDESTRIAN_SIZE, VAN_SIZE, Trigger, World
from dos_envs.envs.traffic import park_vehicles

LANE_Y = -LANE_WIDTH / 2  # the ego's lane centre in a block's curb frame
FAR_SIDEWALK_Y, NEAR_SIDEWALK_Y = SIDEWALK_Y, -SIDEWALK_Y


@dataclass(frozen=True)
class Block:
    """A stretch of the route along one block: its right curb and the curb frame's x range it may use."""

    curb: Curb
    x0: float
    x1: float
    free_speed: float  # [m/s] the route's

    def point(self, x: float, y: float) -> np.ndarray:
        return self.curb.frame.point([x, y])


@dataclass(frozen=True)
class Crossing:
    """A signalised junction the route goes straight through: the junction and the arm the ego enters by."""

    node: Node
    enter: str


@dataclass
class Instance:
    """One placed event: its name, where it is on the route and the trigger that starts it."""

    name: str
    route_s: float
    trigger: Trigger


def clear_curb(world: World, frame: Frame, y: float, x0: float, x1: float) -> None:
    """Remove the parked vehicles between x0 and x1 of the curb at y (an instance parks its own there)."""
    def on_stretch(actor) -> bool:
        x, lat = frame.local(actor.position)
        return x0 <= x <= x1 and abs(lat - y) < PARKING_WIDTH

    world.remove_parked(on_stretch)


def _route_s(world: World, point: np.ndarray) -> float:
    return float(world.route.project(point[None])[0][0])


class BlockScenario:
    name: ClassVar[str]
    length: ClassVar[float]  # [m] of curb it needs

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        raise NotImplementedError


class PedestrianBetweenVans(BlockScenario):
    """DOS #1 on a block: a pedestrian comes out of a doorway as the ego approaches, walks the sidewalk in view
    (its head over the parked sedans), then behind the vans parked at the ego's curb, steps into the gap
    between them, hidden, and runs out when the ego's time to the crossing matches its run into the lane."""

    name = "parked_cars"
    length = 60.0

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        frame, y = block.curb.frame, block.curb.y
        vans_before = int(rng.integers(2, 4))
        gap = float(rng.uniform(1.2, 2.0))
        van_block = vans_before * (VAN_SIZE[0] + 1.0)
        xc = float(rng.uniform(0.6 * block.x0 + 0.4 * block.x1, block.x1 - VAN_SIZE[0] - 10.0))  # far along
        clear_curb(world, frame, y, block.x0, block.x1)
        park_vehicles(world, rng, y, block.x0, xc - gap / 2 - van_block, CAR_SIZE, frame=frame)
        park_vehicles(world, rng, y, xc - gap / 2 - van_block, xc - gap / 2, VAN_SIZE, tight=True, frame=frame)
        park_vehicles(world, rng, y, xc + gap / 2, xc + gap / 2 + VAN_SIZE[0] + 0.5, VAN_SIZE, tight=True, frame=frame)
        park_vehicles(world, rng, y, xc + gap / 2 + VAN_SIZE[0] + 1.5, block.x1, CAR_SIZE, frame=frame)
        dash = float(rng.uniform(2.5, 3.5))
        into_lane = abs(y - LANE_Y + CAR_SIZE[1] / 2)  # from the gap to the near side of the ego's footprint
        conflict_s = _route_s(world, block.point(xc, LANE_Y))
        trigger = Trigger(conflict_s - CAR_SIZE[0] / 2, into_lane / dash + float(rng.uniform(-0.1, 0.3)), distance=3.0)
        walk = float(rng.uniform(1.2, 1.6))
        step_in = abs(NEAR_SIDEWALK_Y - y)
        wait = float(rng.uniform(0.5, 1.5))
        # It comes out once the ego is on the block (not while the ego may still stand at the junction before
        # it), when the ego's arrival leaves it its walk to the gap, a wait there and the run. The walk goes
        # behind the sedans first, where its head shows over them, then behind the vans; it is as long as an
        # ego at the route's pace from the junction leaves time for.
        block_s = _route_s(world, block.point(0.0, LANE_Y))
        time_left = (trigger.route_s - block_s) / block.free_speed - wait - trigger.time
        walk_before = float(np.clip(min(van_block + walk * rng.uniform(3.0, 5.0), walk * time_left - step_in),
                                    1.0, xc - block.x0))
        path = Path.through([block.point(xc - walk_before, NEAR_SIDEWALK_Y), block.point(xc, NEAR_SIDEWALK_Y),
                             block.point(xc, y), block.point(xc, FAR_SIDEWALK_Y)])
        appear = Trigger(trigger.route_s, (walk_before + step_in) / walk + wait + trigger.time, distance=40.0,
                         armed_from=block_s)
        world.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
                         target_speed=walk, hazard=True, wait_s=walk_before + step_in, launch_speed=dash,
                         start=trigger, appears_on=appear)
        return Instance(self.name, conflict_s, trigger)


class CutIn(BlockScenario):
    """A car parked at the ego's curb pulls out into the ego's lane a few seconds ahead of it (the cut-in of
    long-route benchmarks), without waiting for the ego, and drives on along the route."""

    name = "cut_in"
    length = 50.0

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        frame, y = block.curb.frame, block.curb.y
        x_car = float(rng.uniform(block.x0 + 10.0, block.x1 - 40.0))
        clear_curb(world, frame, y, block.x0, block.x1)
        park_vehicles(world, rng, y, block.x0, x_car - CAR_SIZE[0] / 2 - 1.0, CAR_SIZE, frame=frame)
        park_vehicles(world, rng, y, x_car + CAR_SIZE[0] / 2 + 1.0, block.x1, CAR_SIZE, frame=frame)
        merge = 14.0  # [m] from the parking space to the lane centre
        u = np.linspace(0.0, 1.0, 15)
        pull_out = [block.point(x_car + merge * t, y + (LANE_Y - y) * (1 - np.cos(np.pi * t)) / 2) for t in u]
        join_s = _route_s(world, block.point(x_car + merge, LANE_Y))
        ahead = world.route.points[world.route.s > join_s + 1.0]
        path = Path.through([*pull_out, *ahead])
        speed = float(rng.uniform(6.0, 9.0))
        # it goes when the ego is about two seconds behind it (and never closer than 15 m): a cut-in ahead
        car_s = _route_s(world, block.point(x_car, LANE_Y))
        trigger = Trigger(car_s, float(rng.uniform(1.8, 2.5)), distance=15.0)
        world.add_moving(kind=ActorKind.CAR, path=path, s=0.0, speed=0.0, size=CAR_SIZE, target_speed=speed,
                         hazard=True, launch_speed=2.0, start=trigger, blind_until_s=merge,
                         stop_points=world.stop_points_on(path), leaves_at_end=True)
        return Instance(self.name, car_s, trigger)


class MidBlockCrossing(BlockScenario):
    """A pedestrian crosses the road from the ego's sidewalk mid-block, away from any crosswalk, timed to be
    in the ego's lane when an ego that keeps its speed arrives; the curb around it is free, so it is seen."""

    name = "crossing_pedestrian"
    length = 30.0

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        frame, y = block.curb.frame, block.curb.y
        xc = float(rng.uniform(block.x0 + 15.0, block.x1 - 15.0))
        clear_curb(world, frame, y, xc - 12.0, xc + 12.0)
        walk = float(rng.uniform(1.2, 1.6))
        to_lane = abs(NEAR_SIDEWALK_Y - LANE_Y) - CAR_SIZE[1] / 2
        conflict_s = _route_s(world, block.point(xc, LANE_Y))
        trigger = Trigger(conflict_s - CAR_SIZE[0] / 2, to_lane / walk + float(rng.uniform(-0.3, 0.3)), distance=3.0)
        path = Path.through([block.point(xc, NEAR_SIDEWALK_Y), block.point(xc, FAR_SIDEWALK_Y)])
        world.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
                         target_speed=walk, hazard=True, start=trigger)
        return Instance(self.name, conflict_s, trigger)


class JunctionScenario:
    name: ClassVar[str]

    def place(self, world: World, town: Town, crossing: Crossing, rng: np.random.Generator) -> Instance:
        raise NotImplementedError


class RedLightRunner(JunctionScenario):
    """DOS #4 at a signalised junction the ego goes straight through: a car from the left runs its red while
    the ego has green, hidden until late by vans parked along its street before the junction (the town's
    single-lane roads have no lane beside the ego for #4's platoon of trucks)."""

    name = "red_light_runner"

    def place(self, world: World, town: Town, crossing: Crossing, rng: np.random.Generator) -> Instance:
        name, arm = junction_name(crossing.node), LEFT_OF[crossing.enter]
        layout = world.layout
        path = layout.path((f"{name}{arm}_far", f"{name}{arm}_in", 0), (f"{name}{arm}_in", f"{name}{OPPOSITE[arm]}_out", 0),
                           (f"{name}{OPPOSITE[arm]}_out", f"{name}{OPPOSITE[arm]}_far", 0))
        conflict = world.route.crossing(path)
        # vans along its right curb before the junction, in the frame of traffic coming in by `arm`
        frame, start = town.inbound_frame(crossing.node, arm), town.parking_start
        van_block = 4 * (VAN_SIZE[0] + 1.0)
        clear_curb(world, frame, CURB_Y, -start - van_block, -start)
        park_vehicles(world, rng, CURB_Y, -start - van_block, -start, VAN_SIZE, tight=True, frame=frame)
        speed = float(rng.uniform(10.0, 13.0))
        entry_s = layout.lane(f"{name}{arm}_far", f"{name}{arm}_in", 0).length - float(rng.uniform(30.0, 40.0))
        travel = (conflict[1] - entry_s) / speed
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + float(rng.uniform(-0.3, 0.3)), distance=4.0,
                          green_for=name + crossing.enter)
        world.add_moving(kind=ActorKind.CAR, path=path, s=entry_s, speed=0.0, size=CAR_SIZE, target_speed=speed,
                         hazard=True, yields=False, obeys_lights=False, appears_on=trigger, launch_speed=speed,
                         start=trigger, leaves_at_end=True)
        return Instance(self.name, conflict[0], trigger)


BLOCK_SCENARIOS: tuple[BlockScenario, ...] = (PedestrianBetweenVans(), CutIn(), MidBlockCrossing())
JUNCTION_SCENARIOS: tuple[JunctionScenario, ...] = (RedLightRunner(),)
