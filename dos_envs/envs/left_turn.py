"""#3 LeftTurn: an unprotected left turn while a truck waiting in the box to turn left opposite hides
oncoming traffic.

Intermittent occlusion. The ego waits at its stop line in the left-turn lane, for its green or, in the
stop-sign cases, for a pedestrian on the crosswalk in front of it. Opposite, a truck has pulled into the box
to turn left and waits there for a gap that never comes, close to the through lane beside it, so that even
an ego creeping into its turn sees past it only when it is almost in that lane. Past the truck's rear, the
far part of the opposite through lane is in view, and an oncoming car is seen there while the ego waits;
closer in, the truck's shadow covers the lane, and the car stays in it until the ego, turning as soon as it
may go, has its nose almost in the car's lane. A purely reactive agent sees an empty road and turns into the
car; one that remembers the car waits for it. The truck's length is set per case from the geometry, so that seen from the
ego's waiting place its shadow ends where the car must already be hidden when the ego may go.

The car meets the ego however it drives (`SyncArrival`): in the shadow it paces itself, between 5 and
20 m/s, to reach the conflict when the ego's predicted arrival says the ego will (`PredictArrival`), so any
lawful launch up to full throttle meets it, while an agent that remembers it and waits until it has passed is
safe. A faster dash through the turn is speeding (`dos_envs.scoring.criteria.SpeedLimit`); a crawl or a wait at the
line that lets the car pass costs the counterfactual twin its minimum speed (design §3, "Twins"). In the
stop-sign cases the ego arrives moving and must stop at the line (a rolling stop is an infraction).
"""
from __future__ import annotations

import numpy as np

from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.left_turn_timing import (FULL_THROTTLE, FULL_THROTTLE_SPEED, HAZARD_MAX_ACCEL, HAZARD_SPEED_RANGE,
                                           LAUNCH_ACCEL, MEET_OFFSET, TURN_SPEED)
from dos_envs.envs.traffic import add_lane_traffic
from dos_envs.sensors.config import DEFAULT_SENSOR_CONFIG
from dos_envs.simulation.actors import CAR_SIZE, PEDESTRIAN_SIZE, TRUCK_SIZE, WorldState
from dos_envs.simulation.behaviours import EgoArrival, SyncArrival
from dos_envs.simulation.layout import intersection
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.signals import TrafficSignal
from dos_envs.simulation.triggers import arrival_time
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World

APPROACH = 30.0  # [m] in the stop-sign cases the ego starts this far before its line, moving
APPROACH_SPEED = 8.0  # [m/s]


class PredictArrival:
    """When will the ego's centre reach route s `conflict_s`? An ego before its stop line that must still stop
    there (a light not yet green, a stop sign it has not stood at, the pedestrian in front of it) first waits
    until `go_at`, then launches from rest; one standing at its line more than a second after it may go
    hesitates; one on its way is extrapolated from its speed and acceleration."""

    def __init__(self, conflict_s: float, line_s: float, go_at: float, stop_sign: bool):
        self.conflict_s, self.line_s, self.go_at, self.stop_sign = conflict_s, line_s, go_at, stop_sign
        self.stood = False

    def launch_time(self) -> float:
        """From rest with the front at the line to the conflict, launching as predicted."""
        return arrival_time(self.conflict_s - (self.line_s - CAR_SIZE[0] / 2 - 0.5), 0.0, LAUNCH_ACCEL, TURN_SPEED)

    def __call__(self, world: WorldState) -> EgoArrival:
        ego = world.ego
        front = world.ego_s + ego.LENGTH / 2
        v = ego.speed
        to_line = self.line_s - front
        if self.stop_sign and v < 0.5 and -1.0 < to_line < 8.0:
            self.stood = True
        must_stop = (self.stop_sign and not self.stood) or world.time < self.go_at
        if must_stop and to_line > -0.5:
            reach_line = 2.0 * to_line / v if v > 0.5 else 0.0  # braking evenly to the line
            return EgoArrival(max(self.go_at - world.time, reach_line) + self.launch_time())
        accel = max(world.ego_accel, 0.0) if v > 0.5 else LAUNCH_ACCEL
        top = FULL_THROTTLE_SPEED if accel > FULL_THROTTLE else TURN_SPEED
        eta = arrival_time(self.conflict_s - world.ego_s, v, accel, max(top, v))
        return EgoArrival(eta, hesitating=v < 0.5 and world.time > self.go_at + 1.0)


class LeftTurnEnv(DOSEnv):
    scenario = "left_turn"
    scenario_index = 3

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "arm_length": float(rng.uniform(100.0, 110.0)),  # the car comes from beyond camera range
            "free_speed": float(rng.uniform(9.0, 11.5)),
            "stop_sign": bool(rng.random() < 0.2) if case is None else case % 5 == 3,
            "hold_time": float(rng.uniform(3.5, 5.0)),  # [s] the ego waits at its line: for the green or a pedestrian
            "walk_speed": float(rng.uniform(1.2, 1.5)),
            "hazard_speed": float(rng.uniform(10.0, 12.0)),  # 36-43 km/h when the ego goes at once
            "shadow_margin": float(rng.uniform(0.3, 0.8)),  # [s] the car is this deep in the shadow when the ego may go
            # [m] its front's y in the box (centre 0), clear of the ego's turn
            "truck_front": float(rng.uniform(2.0, 3.0)),
            "truck_dx": float(rng.uniform(-0.6, -0.3)),  # [m] east of its lane centre: it hugs the through lane
            "beside": int(rng.integers(0, 3)),  # vehicles waiting beside the ego to go straight
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(lanes=2, lane_width=lw, arm_length=p["arm_length"])
        route = layout.path(("s_far", "s_in", 0), ("s_in", "w_out", 0), ("w_out", "w_far", 0))
        stop_s = layout.lane("s_far", "s_in", 0).length
        ego_s = stop_s - CAR_SIZE[0] / 2 - 0.5  # waiting with its front at the stop line
        go_at = p["hold_time"]
        dt = 1.0 / self.config["simulation_frequency"]
        if p["stop_sign"]:  # a two-way stop: the opposite road has priority; the ego arrives moving
            go_at += 2.0 * APPROACH / APPROACH_SPEED  # braking evenly to the line, then the hold
            world = World(layout, route, ego_s=ego_s - APPROACH, ego_speed=APPROACH_SPEED, dt=dt,
                          stop_sign_approaches={"s"})
            world.add_stop_signs()
            self._add_crossing_pedestrian(world, lw, go_at, p["walk_speed"])
        else:
            world = World(layout, route, ego_s=ego_s, ego_speed=0.0, dt=dt,
                          signal=TrafficSignal.north_south_first(green_at=go_at))
            world.add_signal_poles()
        rng = np.random.default_rng(p["traffic_seed"])
        # the hazard: a car going straight on the opposite through lane, timed to cross the ego's turn
        through = layout.path(("n_far", "n_in", 1), ("n_in", "s_out", 0), ("s_out", "s_far", 1))
        conflict = route.crossing(through)
        arrival = PredictArrival(conflict[0] + MEET_OFFSET, stop_s, go_at, p["stop_sign"])
        go_to_conflict = arrival.launch_time()  # for an ego that goes at once
        crossing_time = go_at + go_to_conflict
        # it comes from the far end of its arm (beyond camera range), or is already on its way at the start
        appear_at = max(0.0, crossing_time - conflict[1] / p["hazard_speed"])
        hazard_s = conflict[1] - p["hazard_speed"] * (crossing_time - appear_at)
        appear = Trigger.at_time(appear_at)
        world.actors.add_moving(kind=ActorKind.CAR, path=through, s=hazard_s, speed=0.0, size=CAR_SIZE,
                                target_speed=p["hazard_speed"], hazard=True, yields=False, obeys_lights=False,
                                launch_speed=p["hazard_speed"], start=appear, appears_on=appear, max_accel=HAZARD_MAX_ACCEL,
                                behaviour=SyncArrival(conflict[1], arrival, *HAZARD_SPEED_RANGE))
        # the occluder: a truck pulled into the box from the opposite left-turn lane, waiting for a gap. Its
        # rear sets where its shadow ends on the through lane (seen from the ego's camera at the stop line):
        # there the car must be `shadow_margin` seconds before the ego may go, so the car is seen farther out.
        car_at_go = through.position(conflict[1] - p["hazard_speed"] * go_to_conflict)
        shadow_end_y = car_at_go[1] + CAR_SIZE[0] / 2 + p["hazard_speed"] * p["shadow_margin"]
        camera = route.position(ego_s + DEFAULT_SENSOR_CONFIG["front"]["mount"][0])
        front = np.array([-0.5 * lw + p["truck_dx"], p["truck_front"]])
        rear_x = front[0] + TRUCK_SIZE[1] / 2  # the rear corner nearer the ego
        car_edge_x = -1.5 * lw + CAR_SIZE[1] / 2  # the car's side nearer the ego
        rear_y = camera[1] + (shadow_end_y - camera[1]) * (camera[0] - rear_x) / (camera[0] - car_edge_x)
        truck_size = (float(rear_y - front[1]), *TRUCK_SIZE[1:])  # its length from the geometry
        truck_path = Path.through([front + [0.0, 60.0], front - [0.0, 20.0]])
        world.actors.add_moving(kind=ActorKind.TRUCK, path=truck_path, s=60.0 - truck_size[0] / 2, speed=0.0,
                                size=truck_size, target_speed=5.0, start=Trigger.never())
        # background: vehicles beside the ego that wait with it, then go straight
        beside = layout.path(("s_far", "s_in", 1), ("s_in", "n_out", 0), ("n_out", "n_far", 1))
        queue = p["beside"] * (CAR_SIZE[0] + 3.0)
        add_lane_traffic(world, beside, p["beside"], p["free_speed"], rng, first_s=stop_s - 0.5 - queue, truck_share=0.0,
                         gap_range=(1.5, 3.0), waiting=True)
        return Episode(world, free_speed=p["free_speed"], junctions=((stop_s, "left"),))

    @staticmethod
    def _add_crossing_pedestrian(world: World, lw: float, clear_at: float, speed: float) -> None:
        """A pedestrian on the crosswalk in front of the ego, walking west to east across the ego's lane and
        past its right side at `clear_at`: the ego, stopped at its stop sign, waits for it."""
        line = world.layout.stop_lines["s"]
        y = line.position[1] + 2.0  # the crosswalk's middle (it starts 0.5 m past the stop line, 3 m deep)
        x_clear = 0.5 * lw + CAR_SIZE[1] / 2 + 0.8  # past the ego's right side, with a margin
        start = np.array([x_clear - speed * clear_at, y])
        path = Path.through([start, [line.position[0] + line.half_width + 1.5, y]])  # to the sidewalk
        world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=speed, size=PEDESTRIAN_SIZE,
                                target_speed=speed)

