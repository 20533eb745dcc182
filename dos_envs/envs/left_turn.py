"""#3 LeftTurn: an unprotected left turn while a box truck waiting in the box to turn left opposite hides
oncoming traffic.

Intermittent occlusion: the truck has pulled into the intersection from the opposite left-turn lane and
waits there, slightly angled. While the ego slows for the turn, the far part of the opposite through lane
shows past the truck's rear, so an oncoming car is seen there for a moment; then it is in the truck's
shadow, which from the ego's turning path covers the lane up to about 10 m before the box, until the ego's
camera passes the truck's side, which is about when the ego's nose enters that lane. A purely reactive
agent then sees the car too late to stop short of its lane; one that remembers it yields. The cars start
on a trigger timed so that they meet an ego that turns without yielding. Some cases replace the ego's
signal with a stop sign (the oncoming road keeps priority).
"""
from __future__ import annotations

import numpy as np

from dos_envs.common.layout import intersection
from dos_envs.common.path import Path
from dos_envs.common.scene import ActorKind
from dos_envs.common.world import CAR_SIZE, TrafficSignal, Trigger, World
from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic


class LeftTurnEnv(DOSEnv):
    scenario = "left_turn"
    scenario_index = 3

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "arm_length": float(rng.uniform(85.0, 100.0)),
            "free_speed": float(rng.uniform(9.0, 11.5)),
            "stop_sign": bool(rng.random() < 0.2) if case is None else case % 5 == 3,
            "hazard_speed": float(rng.uniform(13.0, 16.0)),  # an arterial road: 47-58 km/h
            "hazard_start": float(rng.uniform(70.0, 85.0)),  # [m] up the opposite arm from its stop line
            "hazard_platoon": int(rng.integers(1, 3)),  # oncoming cars launched together
            "platoon_gap": float(rng.uniform(8.0, 14.0)),  # [m] bumper to bumper
            "trigger_slack": float(rng.uniform(-1.3, -0.7)),  # [s] added to the matched start time
            "truck_length": float(rng.uniform(7.0, 8.5)),  # a box truck
            "truck_front": float(rng.uniform(1.5, 3.0)),  # [m] its front's y in the box (box centre at 0)
            "truck_angle": float(rng.uniform(0.0, 12.0)),  # [deg] already turned towards its exit
            "truck_dx": float(rng.uniform(0.0, 0.3)),
            "oncoming_before": int(rng.integers(0, 3)),
            "oncoming_speed": float(rng.uniform(10.0, 13.0)),
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(inbound_lanes=2, outbound_lanes=2, lane_width=lw, arm_length=p["arm_length"])
        route = layout.path(("s_far", "s_in", 0), ("s_in", "w_out", 0), ("w_out", "w_far", 0))
        signal = TrafficSignal({}) if p["stop_sign"] else TrafficSignal.north_south_first()
        stops = {"s"} if p["stop_sign"] else set()
        dt = 1.0 / self.config["simulation_frequency"]
        world = World(layout, route, ego_s=5.0, ego_speed=p["free_speed"], dt=dt, signal=signal,
                      stop_sign_approaches=stops)
        world.add_signal_poles()
        world.add_stop_signs()
        rng = np.random.default_rng(p["traffic_seed"])
        # the occluder: a box truck that has pulled into the box to turn left from the opposite arm and waits
        # there, slightly angled (its gap never comes in this episode). From the ego's turning path its body
        # hides the opposite through lane from about 10 m before the box up to where the ego's camera passes
        # its west side, which is about when the ego's nose enters that lane.
        heading = -np.pi / 2 + np.deg2rad(p["truck_angle"])
        u = np.array([np.cos(heading), np.sin(heading)])
        front = np.array([-0.5 * lw + p["truck_dx"], p["truck_front"]])
        truck_size = (p["truck_length"], 2.5, 3.6)
        truck_path = Path.through([front - 60.0 * u, front + 20.0 * u])
        world.add_moving(kind=ActorKind.TRUCK, path=truck_path, s=60.0 - truck_size[0] / 2, speed=0.0, size=truck_size,
                         target_speed=5.0, start=Trigger.never())
        # the hazard: oncoming cars going straight on the opposite through lane, launched on a matched trigger
        through = layout.path(("n_far", "n_in", 1), ("n_in", "s_out", 0), ("s_out", "s_far", 1))
        hazard_s = layout.lane("n_far", "n_in", 1).length - p["hazard_start"]
        conflict = _crossing(route, through)
        travel = (conflict[1] - hazard_s) / p["hazard_speed"]
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + p["trigger_slack"], distance=4.0)
        for k in range(p["hazard_platoon"]):  # they share one trigger, so they start together
            world.add_moving(kind=ActorKind.CAR, path=through, s=hazard_s - k * (CAR_SIZE[0] + p["platoon_gap"]),
                             speed=0.0, size=CAR_SIZE, target_speed=p["hazard_speed"], hazard=True, yields=k > 0,
                             obeys_lights=False, launch_speed=p["hazard_speed"], start=trigger)
        # oncoming traffic that clears the box before the ego gets there
        add_lane_traffic(world, through, p["oncoming_before"], p["oncoming_speed"], rng, first_s=hazard_s + 25.0,
                         truck_share=0.0)
        junction_s = layout.lane("s_far", "s_in", 0).length
        return Episode(world, free_speed=p["free_speed"], turn="left", junction_s=junction_s)


def _crossing(a: Path, b: Path) -> tuple[float, float]:
    """Arc lengths on paths a and b where they come closest (their crossing point)."""
    s_b, lat_b = b.project(a.points)
    k = int(np.argmin(np.abs(lat_b)))
    return float(a.s[k]), float(s_b[k])
