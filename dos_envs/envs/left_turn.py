"""#3 LeftTurn: an unprotected left turn while an oncoming truck hides the car beside it.

Intermittent occlusion: from far away the oncoming car in the outer through lane is seen beside the truck
in the inner through lane; as the ego nears the junction the truck's shadow sweeps over the car, which
stays hidden until it is almost in the box. Truck and car start together on a trigger timed so that the
truck reaches the conflict point with the ego: an ego that waits for it and then turns meets the car. Some cases
replace the ego's signal with a stop sign (the oncoming road keeps priority).
"""
from __future__ import annotations

import numpy as np

from dos_envs.common.layout import intersection
from dos_envs.common.path import Path
from dos_envs.common.scene import ActorKind, LightState
from dos_envs.common.world import CAR_SIZE, TRUCK_SIZE, TrafficSignal, Trigger, World
from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic


class LeftTurnEnv(DOSEnv):
    scenario = "left_turn"
    scenario_index = 3

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "outbound_lanes": int(rng.integers(2, 4)) if case is None else 2 + case % 2,
            "arm_length": float(rng.uniform(80.0, 100.0)),
            "free_speed": float(rng.uniform(9.0, 11.5)),
            "stop_sign": bool(rng.random() < 0.2) if case is None else case % 5 == 3,
            "oncoming_speed": float(rng.uniform(9.0, 12.0)),
            "truck_start": float(rng.uniform(55.0, 75.0)),  # [m] up the opposite arm from its stop line
            "car_offset": float(rng.uniform(8.0, 13.0)),  # [m] car centre behind the truck centre (travel sense)
            # [s] added to the truck's matched start; negative: the ego's slowing for the turn makes it late
            "trigger_slack": float(rng.uniform(-2.0, -1.0)),
            "oncoming_before": int(rng.integers(0, 3)),
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(inbound_lanes=3, outbound_lanes=p["outbound_lanes"], lane_width=lw,
                              arm_length=p["arm_length"])
        route = layout.path(("s_far", "s_in", 0), ("s_in", "w_out", 0), ("w_out", "w_far", 0))
        green, yellow = 60.0, 3.0
        plans = {} if p["stop_sign"] else {
            a: [(LightState.GREEN, green), (LightState.YELLOW, yellow), (LightState.RED, 30.0)] for a in ("s", "n")
        } | {a: [(LightState.RED, green + yellow + 1.0), (LightState.GREEN, 29.0)] for a in ("e", "w")}
        stops = {"s"} if p["stop_sign"] else set()
        dt = 1.0 / self.config["simulation_frequency"]
        world = World(layout, route, ego_s=5.0, ego_speed=p["free_speed"], dt=dt, signal=TrafficSignal(plans),
                      stop_sign_approaches=stops)
        world.ego_stop_points = world.stop_points_on(route)
        world.add_signal_poles()
        world.add_stop_signs()
        rng = np.random.default_rng(p["traffic_seed"])

        def oncoming(lane: int) -> Path:
            connector = lane - 1  # the straight connectors of a dedicated-left layout start at lane 1
            return layout.path(("n_far", "n_in", lane), ("n_in", "s_out", connector),
                               ("s_out", "s_far", min(lane, p["outbound_lanes"] - 1)))

        inner, outer = oncoming(1), oncoming(2)
        n_line = layout.lane("n_far", "n_in", 1).length
        truck_s = n_line - p["truck_start"]
        car_s = truck_s - p["car_offset"]
        # timed on the truck: an ego that waits for it to pass then meets the car hidden behind it
        conflict = _crossing(route, inner)
        travel = (conflict[1] - truck_s) / p["oncoming_speed"]
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + p["trigger_slack"], distance=4.0)
        for path, s, kind, size in ((inner, truck_s, ActorKind.TRUCK, TRUCK_SIZE), (outer, car_s, ActorKind.CAR, CAR_SIZE)):
            world.add_moving(kind=kind, path=path, s=s, speed=0.0, size=size, target_speed=p["oncoming_speed"],
                             hazard=kind == ActorKind.CAR, yields=False, obeys_lights=False,
                             launch_speed=p["oncoming_speed"], start=trigger)
        # oncoming traffic that clears the box before the ego gets there
        add_lane_traffic(world, inner, p["oncoming_before"], p["oncoming_speed"], rng, first_s=truck_s + 15.0,
                         truck_share=0.0)
        junction_s = layout.lane("s_far", "s_in", 0).length
        return Episode(world, free_speed=p["free_speed"], turn="left", junction_s=junction_s)


def _crossing(a: Path, b: Path) -> tuple[float, float]:
    """Arc lengths on paths a and b where they come closest (their crossing point)."""
    s_b, lat_b = b.project(a.points)
    k = int(np.argmin(np.abs(lat_b)))
    return float(a.s[k]), float(s_b[k])
