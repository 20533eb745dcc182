"""#2 SuddenBrake: pedestrians step out in front of trucks in the next lane; the trucks brake; the ego,
beside and behind them, never sees the pedestrians.

Constant occlusion with an interaction clue: the only evidence of the hazard is the trucks' hard braking
(people as sensors). The ego drives the left of two lanes; the pedestrians cross from the right sidewalk.
The street's pace (41-49 km/h) and the pedestrians' hurry (2.3-3 m/s) leave an ego that reacts only to what
it sees too little time once they come out past the nearest truck's front: it has to read the trucks.
"""
from __future__ import annotations

import numpy as np

from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic, add_pacing_trucks, park_vehicles
from dos_envs.simulation.actors import CAR_SIZE, CHILD_SIZE, PEDESTRIAN_SIZE, TRUCK_SIZE
from dos_envs.simulation.layout import SIDEWALK_WIDTH, street
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World


class SuddenBrakeEnv(DOSEnv):
    scenario = "sudden_brake"
    scenario_index = 2

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "free_speed": float(rng.uniform(11.5, 13.5)),
            "crossing_x": float(rng.uniform(110.0, 140.0)),
            "trucks": int(rng.integers(2, 4)) if case is None else 2 + case % 2,
            "truck_lead": float(rng.uniform(3.0, 8.0)),  # [m] first truck's rear ahead of the ego's front
            "pedestrians": int(rng.integers(1, 3)),
            "child": bool(rng.random() < 0.5),
            "ped_speed": float(rng.uniform(2.3, 3.0)),  # they hurry out
            "trigger_slack": float(rng.uniform(-0.1, 0.2)),  # [s] the pedestrians a little early: ahead of the ego, not at its side
            "parked_right": bool(rng.random() < 0.5) if case is None else case % 3 == 0,
            "oncoming": int(rng.integers(0, 5)),
            "oncoming_speed": float(rng.uniform(8.0, 11.0)),
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = street(length=p["crossing_x"] + 90.0, forward_lanes=2, lane_width=lw, parking_right=p["parked_right"])
        route = layout.path(("w", "e", 0))  # lane 0 = the left lane (next to the centre line)
        route = Path(route.points[route.points[:, 0] <= p["crossing_x"] + 45.0])
        dt = 1.0 / self.config["simulation_frequency"]
        ego_s = 5.0
        world = World(layout, route, ego_s=ego_s, ego_speed=p["free_speed"], dt=dt)
        rng = np.random.default_rng(p["traffic_seed"])
        right_lane = layout.path(("w", "e", 1))
        add_pacing_trucks(world, right_lane, ego_s + CAR_SIZE[0] / 2 + p["truck_lead"], p["trucks"], p["free_speed"], rng)
        curb = -2 * lw - (2.4 if p["parked_right"] else 0.0)
        if p["parked_right"]:
            park_vehicles(world, rng, -2 * lw - 1.2, 0.0, p["crossing_x"] - 3.0, CAR_SIZE)
            park_vehicles(world, rng, -2 * lw - 1.2, p["crossing_x"] + 3.0, p["crossing_x"] + 90.0, CAR_SIZE)
        xc = p["crossing_x"]
        ego_conflict_s = float(route.project(np.array([[xc, -lw / 2]]))[0][0])
        doorway = curb - SIDEWALK_WIDTH  # they come out of a shop door, unseen until then
        # They step into the trucks' lane just as the nearest truck's front reaches their crossing, so that
        # truck brakes right in front of them and hides them until they are almost in the ego's lane. The
        # trucks pace the ego, so the truck's front is `truck_lead + length` ahead of the ego's front: the
        # trigger is the ego's predicted arrival that far before its conflict point.
        to_truck_lane = abs(doorway + 2 * lw)  # the sidewalk (and the parking lane)
        truck_front = p["truck_lead"] + TRUCK_SIZE[0]
        for k in range(p["pedestrians"]):
            size = CHILD_SIZE if (p["child"] and k == 0) else PEDESTRIAN_SIZE
            x = xc + 1.2 * k
            path = Path.through([[x, doorway], [x, lw + SIDEWALK_WIDTH / 2]])
            out = Trigger(ego_conflict_s - CAR_SIZE[0] / 2 - truck_front,
                          to_truck_lane / p["ped_speed"] + p["trigger_slack"], distance=8.0)
            world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=0.0, size=size,
                                    target_speed=p["ped_speed"], hazard=True, start=out, appears_on=out)
        add_lane_traffic(world, layout.path(("e", "w", 0)), p["oncoming"], p["oncoming_speed"], rng, first_s=10.0)
        return Episode(world, free_speed=p["free_speed"])
