"""#3 LeftTurn: an unprotected left turn while a truck waiting to turn opposite hides oncoming traffic.

Intermittent occlusion: the oncoming car is seen far up the road, disappears behind the truck waiting in
the opposite left-turn lane, and reappears only as it enters the box. It starts on a trigger timed so
that it reaches the conflict point together with an ego that turns without yielding. Some cases replace
the ego's signal with a stop sign (the oncoming road keeps priority).
"""
from __future__ import annotations

import numpy as np

from dos_envs.common.layout import intersection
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
            "arm_length": float(rng.uniform(80.0, 100.0)),
            "free_speed": float(rng.uniform(9.0, 11.5)),
            "stop_sign": bool(rng.random() < 0.2) if case is None else case % 5 == 3,
            "hazard_speed": float(rng.uniform(9.0, 13.0)),
            "hazard_start": float(rng.uniform(55.0, 75.0)),  # [m] up the opposite arm from its stop line
            "hazard_platoon": int(rng.integers(2, 4)),  # oncoming cars launched together
            "platoon_gap": float(rng.uniform(8.0, 14.0)),  # [m] bumper to bumper
            "trigger_slack": float(rng.uniform(0.6, 1.4)),  # [s] platoon head early; its followers cover later egos
            "truck_gap": float(rng.uniform(0.5, 2.0)),  # [m] waiting truck's front to the stop line
            "oncoming_before": int(rng.integers(0, 3)),
            "oncoming_speed": float(rng.uniform(9.0, 12.0)),
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(inbound_lanes=2, outbound_lanes=2, lane_width=lw, arm_length=p["arm_length"])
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
        # the occluder: a truck waiting in the opposite left-turn lane (its turn never comes in this episode)
        opp_left = layout.path(("n_far", "n_in", 0), ("n_in", "e_out", 0))
        truck_s = layout.lane("n_far", "n_in", 0).length - p["truck_gap"] - TRUCK_SIZE[0] / 2
        world.add_moving(kind=ActorKind.TRUCK, path=opp_left, s=truck_s, speed=0.0, size=TRUCK_SIZE, target_speed=8.0,
                         start=Trigger(-1e9, 0.0, distance=-1e9))
        # the hazard: a car going straight on the opposite through lane, launched on a matched trigger
        through = layout.path(("n_far", "n_in", 1), ("n_in", "s_out", 0), ("s_out", "s_far", 1))
        n_line = layout.lane("n_far", "n_in", 1).length
        conflict = _crossing(route, through)
        hazard_s = n_line - p["hazard_start"]
        travel = (conflict[1] - hazard_s) / p["hazard_speed"]
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + p["trigger_slack"], distance=4.0)
        for k in range(p["hazard_platoon"]):  # they share one trigger, so they start together
            world.add_moving(kind=ActorKind.CAR, path=through, s=hazard_s - k * (CAR_SIZE[0] + p["platoon_gap"]),
                             speed=0.0, size=CAR_SIZE, target_speed=p["hazard_speed"], hazard=True, yields=k > 0,
                             obeys_lights=False, launch_speed=p["hazard_speed"], start=trigger)
        # oncoming traffic that clears the box before the ego gets there
        add_lane_traffic(world, through, p["oncoming_before"], p["oncoming_speed"], rng, first_s=hazard_s + 15.0,
                         truck_share=0.0)
        junction_s = layout.lane("s_far", "s_in", 0).length
        return Episode(world, free_speed=p["free_speed"], turn="left", junction_s=junction_s)


def _crossing(a, b) -> tuple[float, float]:
    """Arc lengths on paths a and b where they come closest (their crossing point)."""
    s_b, lat_b = b.project(a.points)
    k = int(np.argmin(np.abs(lat_b)))
    return float(a.s[k]), float(s_b[k])
