"""#3 LeftTurn: an unprotected left turn while a truck waiting in the box to turn left opposite hides
oncoming traffic.

Intermittent occlusion. The ego waits at its red light in the left-turn lane. Opposite, a truck has pulled
into the box to turn left and waits there for a gap that never comes. Past the truck's rear, the far part of
the opposite through lane is in view, and an oncoming car is seen there while the ego waits; closer in, the
truck's shadow covers the lane, and the car stays in it until the ego, turning on the green, has its nose
almost in the car's lane. A purely reactive agent sees an empty road at the green and turns into the car;
one that remembers the car waits for it. The truck's length is set per case from the geometry, so that
seen from the ego's waiting place its shadow ends where the car must already be hidden at the green. The
car is timed against the signal plan so that it meets an ego that turns as soon as it may.
"""
from __future__ import annotations

import numpy as np

from dos_envs.common.layout import intersection
from dos_envs.common.path import Path
from dos_envs.common.scene import ActorKind
from dos_envs.common.world import CAR_SIZE, TrafficSignal, Trigger, World
from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic
from dos_envs.sensors.config import DEFAULT_SENSOR_CONFIG

TRUCK_WIDTH, TRUCK_HEIGHT = 2.5, 3.6
# [s] from the green until the ego, turning at once, has its centre on the oncoming through lane
GREEN_TO_CONFLICT = 4.2


class LeftTurnEnv(DOSEnv):
    scenario = "left_turn"
    scenario_index = 3

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "arm_length": float(rng.uniform(100.0, 110.0)),  # the car comes from beyond camera range
            "free_speed": float(rng.uniform(9.0, 11.5)),
            "red_wait": float(rng.uniform(3.5, 5.0)),  # [s] the episode starts with the ego waiting at its red light
            "hazard_speed": float(rng.uniform(12.0, 14.0)),  # 43-50 km/h
            "meet_slack": float(rng.uniform(0.0, 0.5)),  # [s] the car's crossing time after the ego's
            "shadow_margin": float(rng.uniform(0.3, 0.8)),  # [s] the car is this deep in the shadow at the green
            "truck_front": float(rng.uniform(1.5, 2.5)),  # [m] its front's y in the box (centre 0), clear of the ego's turn
            "truck_dx": float(rng.uniform(0.0, 0.3)),  # [m] east of its lane centre
            "beside": int(rng.integers(0, 3)),  # vehicles beside the ego that go straight at the green
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(inbound_lanes=2, outbound_lanes=2, lane_width=lw, arm_length=p["arm_length"])
        route = layout.path(("s_far", "s_in", 0), ("s_in", "w_out", 0), ("w_out", "w_far", 0))
        stop_s = layout.lane("s_far", "s_in", 0).length
        ego_s = stop_s - CAR_SIZE[0] / 2 - 0.5  # waiting with its front at the stop line
        green_at = p["red_wait"]
        dt = 1.0 / self.config["simulation_frequency"]
        world = World(layout, route, ego_s=ego_s, ego_speed=0.0, dt=dt,
                      signal=TrafficSignal.north_south_first(green_at=green_at))
        world.add_signal_poles()
        rng = np.random.default_rng(p["traffic_seed"])
        # the hazard: a car going straight on the opposite through lane, timed to cross the ego's turn
        through = layout.path(("n_far", "n_in", 1), ("n_in", "s_out", 0), ("s_out", "s_far", 1))
        conflict = _crossing(route, through)
        crossing_time = green_at + GREEN_TO_CONFLICT + p["meet_slack"]
        # it comes from the far end of its arm (beyond camera range), or is already on its way at the start
        appear_at = max(0.0, crossing_time - conflict[1] / p["hazard_speed"])
        hazard_s = conflict[1] - p["hazard_speed"] * (crossing_time - appear_at)
        world.add_moving(kind=ActorKind.CAR, path=through, s=hazard_s, speed=p["hazard_speed"], size=CAR_SIZE,
                         target_speed=p["hazard_speed"], hazard=True, yields=False, obeys_lights=False,
                         appears_on_start=True, launch_speed=p["hazard_speed"], start=Trigger.at_time(appear_at))
        # the occluder: a truck pulled into the box from the opposite left-turn lane, waiting for a gap. Its
        # rear sets where its shadow ends on the through lane (seen from the ego's camera at the stop line):
        # there the car must be `shadow_margin` seconds before the green, so the car is seen farther out.
        car_at_green = through.position(conflict[1] - p["hazard_speed"] * (GREEN_TO_CONFLICT + p["meet_slack"]))
        shadow_end_y = car_at_green[1] + CAR_SIZE[0] / 2 + p["hazard_speed"] * p["shadow_margin"]
        camera = route.position(ego_s + DEFAULT_SENSOR_CONFIG["front"]["mount"][0])
        front = np.array([-0.5 * lw + p["truck_dx"], p["truck_front"]])
        rear_x = front[0] + TRUCK_WIDTH / 2  # the rear corner nearer the ego
        car_edge_x = -1.5 * lw + CAR_SIZE[1] / 2  # the car's side nearer the ego
        rear_y = camera[1] + (shadow_end_y - camera[1]) * (camera[0] - rear_x) / (camera[0] - car_edge_x)
        truck_size = (float(rear_y - front[1]), TRUCK_WIDTH, TRUCK_HEIGHT)
        truck_path = Path.through([front + [0.0, 60.0], front - [0.0, 20.0]])
        world.add_moving(kind=ActorKind.TRUCK, path=truck_path, s=60.0 - truck_size[0] / 2, speed=0.0, size=truck_size,
                         target_speed=5.0, start=Trigger.never())
        # background: vehicles beside the ego that wait at the red with it, then go straight
        beside = layout.path(("s_far", "s_in", 1), ("s_in", "n_out", 0), ("n_out", "n_far", 1))
        queue = p["beside"] * (CAR_SIZE[0] + 3.0)
        add_lane_traffic(world, beside, p["beside"], p["free_speed"], rng, first_s=stop_s - 0.5 - queue, truck_share=0.0,
                         gap_range=(1.5, 3.0), waiting=True)
        return Episode(world, free_speed=p["free_speed"], turn="left", junction_s=stop_s)


def _crossing(a: Path, b: Path) -> tuple[float, float]:
    """Arc lengths on paths a and b where they come closest (their crossing point)."""
    s_b, lat_b = b.project(a.points)
    k = int(np.argmin(np.abs(lat_b)))
    return float(a.s[k]), float(s_b[k])
