"""Scenario instances along DOS-Town's routes: DOS hazards and the adversarial events of long-route
benchmarks, each a small class that places its actors on one block or junction of the route and starts its
hazard on a `Trigger` matched to the ego's arrival, as the DOS scenarios do (design §10). Adding an event is
adding a class to `BLOCK_SCENARIOS` or `JUNCTION_SCENARIOS`.

A block instance works in the street frame of the ego's right curb (`dos_envs.simulation.town.Curb`): x along the
ego's travel from the junction it leaves, the ego's lane centre at y = `Block.lane_y(x)`, the parking lane's
at `curb.y`; the same frame as the #1 street's, so the geometry reads the same. The instances that need a
lane beside the ego's (#2's trucks, the obstacle's way round) go on the avenues.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dos_envs.envs.left_turn_timing import HAZARD_MAX_ACCEL, HAZARD_SPEED_RANGE, LAUNCH_ACCEL, MEET_OFFSET, TURN_SPEED
from dos_envs.envs.traffic import add_pacing_trucks, park_vehicles
from dos_envs.simulation.actors import CAR_SIZE, CHILD_SIZE, PEDESTRIAN_SIZE, TRUCK_SIZE, VAN_SIZE, WorldState
from dos_envs.simulation.behaviours import EgoArrival, SyncArrival
from dos_envs.simulation.geometry import Frame
from dos_envs.simulation.layout import LEFT_OF, OPPOSITE
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind, LightState
from dos_envs.simulation.town import (AVENUE_LANES, DETOUR_CLEARANCE, LANE_CHANGE, LANE_WIDTH, PARKING_WIDTH, BlockLanes,
                                  Detour, Node, Town, neighbour, junction_name)
from dos_envs.simulation.triggers import arrival_time
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World


@dataclass(frozen=True)
class Block:
    """A stretch of the route along one block: the route's lanes there (`lanes.curb` is its right curb) and
    the curb frame's x range the instance may use."""

    lanes: BlockLanes
    x0: float
    x1: float
    free_speed: float  # [m/s] the route's
    detour: Detour | None = None  # the route's, on this block

    @property
    def curb(self):
        return self.lanes.curb

    def point(self, x: float, y: float) -> np.ndarray:
        return self.curb.frame.point([x, y])

    def lane_y(self, x: float) -> float:
        """The ego's lateral place on its route at x."""
        return float(self.lanes.y(np.array([x]))[0])

    def lane_path(self, lane: int, x0: float, x1: float) -> Path:
        """A straight path along lane `lane` of the block from x0 to x1."""
        y = self.curb.lane_y(lane)
        return Path.through([self.point(x0, y), self.point(x1, y)])


@dataclass(frozen=True)
class Crossing:
    """A junction on the route: the junction and the arm the ego enters by."""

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

    world.actors.remove_parked(on_stretch)


def _route_s(world: World, point: np.ndarray) -> float:
    return float(world.route.project(point[None])[0][0])


class BlockScenario:
    name: ClassVar[str]
    length: ClassVar[float]  # [m] of curb it needs
    lanes: ClassVar[int] = 1  # each way: the avenue instances need a lane beside the ego's

    def fits(self, block: Block) -> bool:
        return block.x1 - block.x0 >= self.length and block.curb.lanes >= self.lanes

    def detour(self, block: Block, rng: np.random.Generator) -> Detour | None:
        """The obstacle the route must change lanes around, for an instance that stands in the ego's lane;
        asked before the route is built (then `place` gets the block with the detour's lanes)."""
        return None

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
        near_sidewalk, far_sidewalk = -block.curb.sidewalk_y, block.curb.sidewalk_y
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
        lane_y = block.lane_y(xc)
        into_lane = abs(y - lane_y + CAR_SIZE[1] / 2)  # from the gap to the near side of the ego's footprint
        conflict_s = _route_s(world, block.point(xc, lane_y))
        trigger = Trigger(conflict_s - CAR_SIZE[0] / 2, into_lane / dash + float(rng.uniform(-0.1, 0.3)), distance=3.0)
        walk = float(rng.uniform(1.2, 1.6))
        step_in = abs(near_sidewalk - y)
        wait = float(rng.uniform(0.5, 1.5))
        # It comes out once the ego is on the block (not while the ego may still stand at the junction before
        # it), when the ego's arrival leaves it its walk to the gap, a wait there and the run. The walk goes
        # behind the sedans first, where its head shows over them, then behind the vans; it is as long as an
        # ego at the route's pace from the junction leaves time for.
        block_s = _route_s(world, block.point(block.lanes.x0, block.lane_y(block.lanes.x0)))
        time_left = (trigger.route_s - block_s) / block.free_speed - wait - trigger.time
        walk_before = float(np.clip(min(van_block + walk * rng.uniform(3.0, 5.0), walk * time_left - step_in),
                                    1.0, xc - block.x0))
        path = Path.through([block.point(xc - walk_before, near_sidewalk), block.point(xc, near_sidewalk),
                             block.point(xc, y), block.point(xc, far_sidewalk)])
        appear = Trigger(trigger.route_s, (walk_before + step_in) / walk + wait + trigger.time, distance=40.0,
                         armed_from=block_s)
        world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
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
        lane_y = block.lane_y(x_car + merge)
        pull_out = [block.point(x_car + merge * t, y + (lane_y - y) * (1 - np.cos(np.pi * t)) / 2) for t in u]
        join_s = _route_s(world, block.point(x_car + merge, lane_y))
        ahead = world.route.points[world.route.s > join_s + 1.0]
        path = Path.through([*pull_out, *ahead])
        speed = float(rng.uniform(6.0, 9.0))
        # it goes when the ego is about two seconds behind it (and never closer than 15 m): a cut-in ahead
        car_s = _route_s(world, block.point(x_car, lane_y))
        trigger = Trigger(car_s, float(rng.uniform(1.8, 2.5)), distance=15.0)
        world.actors.add_moving(kind=ActorKind.CAR, path=path, s=0.0, speed=0.0, size=CAR_SIZE, target_speed=speed,
                                hazard=True, launch_speed=2.0, start=trigger, blind_until_s=merge,
                                stop_points=world.layout.stop_points_on(path), leaves_at_end=True)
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
        lane_y, sidewalk = block.lane_y(xc), block.curb.sidewalk_y
        to_lane = abs(-sidewalk - lane_y) - CAR_SIZE[1] / 2
        conflict_s = _route_s(world, block.point(xc, lane_y))
        trigger = Trigger(conflict_s - CAR_SIZE[0] / 2, to_lane / walk + float(rng.uniform(-0.3, 0.3)), distance=3.0)
        path = Path.through([block.point(xc, -sidewalk), block.point(xc, sidewalk)])
        world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
                                target_speed=walk, hazard=True, start=trigger)
        return Instance(self.name, conflict_s, trigger)


class TrucksBrakeForPedestrians(BlockScenario):
    """DOS #2 on an avenue: trucks beside the ego in the outer lane, pedestrians stepping out in front of
    them from the right sidewalk, the trucks braking; the ego, in the inner lane, never sees the pedestrians.
    The trucks pace the ego (`PaceEgo`) from when it comes onto the block, as #2's do from the start; they
    come into the world then (a platoon catching up with the ego off camera, not simulated)."""

    name = "sudden_brake"
    length = 100.0
    lanes = AVENUE_LANES

    def fits(self, block: Block) -> bool:
        return super().fits(block) and block.lanes.arrive == 0 and not block.lanes.changes

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        lanes, curb = block.lanes, block.curb
        x_join = lanes.x0 + 5.0  # the ego's front there: the trucks join it
        xc = float(rng.uniform(max(block.x0, x_join + 60.0), block.x1 - 25.0))
        clear_curb(world, curb.frame, curb.y, xc - 4.0, xc + 4.0)  # the pedestrians' way out between the cars
        # their lane, on through the junction ahead (an avenue runs straight on, at least to a dead end's
        # 60 m): they drive out of the world there, once the ego has turned off or fallen behind
        truck_lane = block.lane_path(1, lanes.x0, lanes.x1 + 55.0)
        join_s = _route_s(world, block.point(x_join, block.lane_y(x_join)))
        join = Trigger(join_s, time=-1.0, distance=0.0)
        lead, speed = float(rng.uniform(3.0, 8.0)), block.free_speed
        trucks = int(rng.integers(2, 4))
        ego_front = join_s + CAR_SIZE[0] / 2
        add_pacing_trucks(world, truck_lane, x_join - lanes.x0 + CAR_SIZE[0] / 2 + lead, trucks, speed, rng, ego_front=ego_front,
                          appears_on=join, leaves_at_end=True)
        doorway = -(curb.sidewalk_y + 1.0)  # a shop door, unseen until they come out
        to_truck_lane = abs(doorway - curb.lane_y(1) + LANE_WIDTH / 2)  # to the trucks' lane's outer edge
        ped_speed = float(rng.uniform(2.3, 3.0))
        conflict_s = _route_s(world, block.point(xc, block.lane_y(xc)))
        truck_front = lead + TRUCK_SIZE[0]
        out = Trigger(conflict_s - CAR_SIZE[0] / 2 - truck_front, to_truck_lane / ped_speed + float(rng.uniform(-0.1, 0.2)),
                      distance=8.0, armed_from=join_s)
        child = rng.random() < 0.5
        for k in range(int(rng.integers(1, 3))):
            x = xc + 1.2 * k
            path = Path.through([block.point(x, doorway), block.point(x, curb.sidewalk_y)])
            world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0,
                                    size=CHILD_SIZE if child and k == 0 else PEDESTRIAN_SIZE, target_speed=ped_speed,
                                    hazard=True, start=out, appears_on=out, leaves_at_end=True)
        return Instance(self.name, conflict_s, out)


class ObstacleInLane(BlockScenario):
    """A broken-down vehicle standing in the ego's lane of an avenue: the route changes into the lane beside
    it and back (`Detour`), as every vehicle's does, so the ego must merge into that lane's traffic. It is in
    the world from when the ego is 150 m away along the route, beyond the sensors' reach."""

    name = "obstacle_in_lane"
    length = 100.0
    lanes = AVENUE_LANES
    reach = 150.0  # [m]

    def detour(self, block: Block, rng: np.random.Generator) -> Detour:
        room = DETOUR_CLEARANCE + LANE_CHANGE + 5.0
        return Detour(float(rng.uniform(block.x0 + room, block.x1 - room)), block.lanes.arrive)

    def place(self, world: World, block: Block, rng: np.random.Generator) -> Instance:
        detour = block.detour
        size = VAN_SIZE if rng.random() < 0.5 else CAR_SIZE
        y = block.curb.lane_y(detour.lane) + float(rng.uniform(-0.3, 0.3))
        path = Path.through([block.point(detour.x - 10.0, y), block.point(detour.x + 10.0, y)])
        obstacle_s = _route_s(world, block.point(detour.x, y))
        there = Trigger(obstacle_s, time=-1.0, distance=self.reach)
        world.actors.add_moving(kind=ActorKind.CAR, path=path, s=10.0, speed=0.0, size=size, target_speed=0.0,
                                hazard=True, start=Trigger.never(), appears_on=there)
        return Instance(self.name, obstacle_s, there)


class JunctionScenario:
    name: ClassVar[str]
    always: ClassVar[bool] = False  # placed wherever it fits (a rare fit), not at a share of those junctions

    def fits(self, town: Town, node: Node, enter: str, turn: str) -> bool:
        """Whether it can go at junction `node`, entered by arm `enter`, where the route turns `turn`."""
        raise NotImplementedError

    def place(self, world: World, town: Town, crossing: Crossing, rng: np.random.Generator) -> Instance:
        raise NotImplementedError


class RedLightRunner(JunctionScenario):
    """DOS #4 at a signalised junction the ego goes straight through: a car from the left runs its red while
    the ego has green, hidden until late by vans parked along its street before the junction (parked vans,
    not #4's platoon of trucks: most of the town's roads have no lane beside the ego for one)."""

    name = "red_light_runner"

    def fits(self, town: Town, node: Node, enter: str, turn: str) -> bool:
        return turn == "straight" and town.signalised[node]

    def place(self, world: World, town: Town, crossing: Crossing, rng: np.random.Generator) -> Instance:
        name, arm = junction_name(crossing.node), LEFT_OF[crossing.enter]
        layout = world.layout
        path = layout.path((f"{name}{arm}_far", f"{name}{arm}_in", 0), (f"{name}{arm}_in", f"{name}{OPPOSITE[arm]}_out", 0),
                           (f"{name}{OPPOSITE[arm]}_out", f"{name}{OPPOSITE[arm]}_far", 0))
        conflict = world.route.crossing(path)
        # vans along its right curb before the junction, in the frame of traffic coming in by `arm`
        frame, start = town.inbound_frame(crossing.node, arm), town.parking_start
        curb_y = town.curb(crossing.node, arm).y  # the same road's: as many lanes each way
        van_block = 4 * (VAN_SIZE[0] + 1.0)
        clear_curb(world, frame, curb_y, -start - van_block, -start)
        park_vehicles(world, rng, curb_y, -start - van_block, -start, VAN_SIZE, tight=True, frame=frame)
        speed = float(rng.uniform(10.0, 13.0))
        entry_s = layout.lane(f"{name}{arm}_far", f"{name}{arm}_in", 0).length - float(rng.uniform(30.0, 40.0))
        travel = (conflict[1] - entry_s) / speed
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + float(rng.uniform(-0.3, 0.3)), distance=4.0,
                          green_for=name + crossing.enter)
        world.actors.add_moving(kind=ActorKind.CAR, path=path, s=entry_s, speed=0.0, size=CAR_SIZE, target_speed=speed,
                                hazard=True, yields=False, obeys_lights=False, appears_on=trigger, launch_speed=speed,
                                start=trigger, leaves_at_end=True)
        return Instance(self.name, conflict[0], trigger)


@dataclass
class TurnArrival:
    """The ego's predicted arrival at a conflict in its left turn (for `SyncArrival`): while its light is not
    green before the line it is far off; from rest it launches at LAUNCH_ACCEL up to the turn's speed."""

    conflict_s: float
    line_s: float
    approach: str

    def __call__(self, world: WorldState) -> EgoArrival:
        v, front = world.ego.speed, world.ego_s + world.ego.LENGTH / 2
        green = world.light_state(self.approach) == LightState.GREEN
        if not green and self.line_s - front > -0.5:
            return EgoArrival(30.0)
        accel = max(world.ego_accel, 0.0) if v > 0.5 else LAUNCH_ACCEL
        eta = arrival_time(self.conflict_s - world.ego_s, v, accel, max(TURN_SPEED, v))
        return EgoArrival(eta, hesitating=v < 0.5 and self.line_s - front < 3.0)


@dataclass
class GapComes(Trigger):
    """When a left-turner waiting in the box goes: once the ego has turned (its gap), or when its own green
    ends, as any driver clears the box then (waiting on, it would lock the junction's cross traffic)."""

    seen_green: bool = False

    def update(self, ego_s: float, ego_speed: float, ego_accel: float, now: float,
               light: LightState | None = None) -> bool:
        if self.fired_at is None:
            if light == LightState.GREEN:
                self.seen_green = True
            if ego_s >= self.route_s or (self.seen_green and light != LightState.GREEN):
                self.fired_at = now
        return self.fired_at is not None


class OncomingBehindTruck(JunctionScenario):
    """DOS #3 where the route turns left off an avenue at a signalised junction: opposite, a truck pulls into
    the box at the green to turn left and waits there, close to the through lane beside it, until the ego has
    turned (or its green ends: `GapComes`); an oncoming car in that lane, hidden behind it, paces itself (`SyncArrival`) to meet the ego in
    its turn. The car comes on at the ego's green, from beyond the sensors' reach (an ego that arrives at a
    red launches from the line and is usually through before the car arrives)."""

    name = "left_turn"
    always = True  # a left turn off an avenue at a signal: two or three per ten routes
    appear_time = 10.0  # [s] of the ego's predicted travel to the conflict, when the car comes on

    def fits(self, town: Town, node: Node, enter: str, turn: str) -> bool:
        # the hidden car comes along the whole block opposite, so that block must lead to another junction
        return (turn == "left" and town.signalised[node] and town.lanes(node, enter) == AVENUE_LANES
                and OPPOSITE[enter] in town.arms_inside(node))

    def place(self, world: World, town: Town, crossing: Crossing, rng: np.random.Generator) -> Instance:
        name, layout, enter = junction_name(crossing.node), world.layout, crossing.enter
        oncoming = OPPOSITE[enter]
        beyond = junction_name(neighbour(crossing.node, oncoming))
        back = OPPOSITE[oncoming]  # that junction's arm towards ours
        through = layout.path((f"{beyond}{back}_out", f"{beyond}{back}_far", 1), (f"{name}{oncoming}_far", f"{name}{oncoming}_in", 1),
                              (f"{name}{oncoming}_in", f"{name}{enter}_out", 1), (f"{name}{enter}_out", f"{name}{enter}_far", 1))
        conflict = world.route.crossing(through)
        line_s = float(world.route.project(layout.stop_lines[name + enter].position[None])[0][0])
        arrival = TurnArrival(conflict[0] + MEET_OFFSET, line_s, name + enter)
        speed = float(rng.uniform(10.0, 12.0))
        appear = Trigger(conflict[0], self.appear_time, distance=25.0, green_for=name + enter)
        car_s = max(conflict[1] - speed * self.appear_time, 0.0)
        world.actors.add_moving(kind=ActorKind.CAR, path=through, s=car_s, speed=0.0, size=CAR_SIZE, target_speed=speed,
                                hazard=True, yields=False, obeys_lights=False, launch_speed=speed, start=appear,
                                appears_on=appear, max_accel=HAZARD_MAX_ACCEL,
                                behaviour=SyncArrival(conflict[1], arrival, *HAZARD_SPEED_RANGE),
                                leaves_at_end=True)
        # the truck: from its stop line into the box at its green, where it waits, hugging the through lane
        turn = layout.path((f"{name}{oncoming}_far", f"{name}{oncoming}_in", 0), (f"{name}{oncoming}_in", f"{name}{LEFT_OF[oncoming]}_out", 0),
                           (f"{name}{LEFT_OF[oncoming]}_out", f"{name}{LEFT_OF[oncoming]}_far", 0))
        line = layout.lane(f"{name}{oncoming}_far", f"{name}{oncoming}_in", 0).length
        size = (float(rng.uniform(10.0, 12.0)), *TRUCK_SIZE[1:])
        gone = GapComes(conflict[0] + 10.0, time=-1.0, distance=0.0, green_for=name + oncoming)
        world.actors.add_moving(kind=ActorKind.TRUCK, path=turn, s=line - size[0] / 2 - 0.5, speed=0.0, size=size,
                                target_speed=4.0, wait_s=line + float(rng.uniform(5.5, 7.0)) - size[0] / 2, start=gone,
                                stop_points=world.layout.stop_points_on(turn), leaves_at_end=True)
        return Instance(self.name, conflict[0], appear)


BLOCK_SCENARIOS: tuple[BlockScenario, ...] = (PedestrianBetweenVans(), CutIn(), MidBlockCrossing(),
                                               TrucksBrakeForPedestrians(), ObstacleInLane())
JUNCTION_SCENARIOS: tuple[JunctionScenario, ...] = (RedLightRunner(), OncomingBehindTruck())
