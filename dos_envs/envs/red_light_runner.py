"""#4 RedLightRunner: a car from the left runs its red light; the trucks beside the ego brake for it;
the ego, next to the trucks, never sees it.

Constant occlusion with an interaction clue. The ego goes straight through on green in the right lane;
a platoon of trucks paces it in the left lane. The runner comes out of a side entrance on the left arm
(unseen until then) at speed, on a trigger matched to the ego's arrival, and paces itself while the trucks
hide it (`SyncArrival`, between RUNNER_SPEED_RANGE) to reach the ego's lane as the ego's front does, so that
an ego that eases off or speeds up within the speed limit after the trigger still meets it.
"""
from __future__ import annotations

import numpy as np

from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic, add_pacing_trucks
from dos_envs.simulation.actors import CAR_SIZE
from dos_envs.simulation.behaviours import CruiseArrival, SyncArrival
from dos_envs.simulation.layout import intersection
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.signals import TrafficSignal
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World


RUNNER_SPEED_RANGE = (6.0, 18.0)  # [m/s] what the runner may slow to or speed up to while it is hidden
RUNNER_MAX_ACCEL = 6.0  # [m/s^2]


class RedLightRunnerEnv(DOSEnv):
    scenario = "red_light_runner"
    scenario_index = 4

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.7)),
            "arm_length": float(rng.uniform(85.0, 100.0)),
            "free_speed": float(rng.uniform(9.5, 12.0)),
            "trucks": int(rng.integers(1, 3)) if case is None else 1 + case % 2,
            "truck_lead": float(rng.uniform(-4.5, -2.5)),  # [m] first truck's rear relative to the ego's front
            "runner_speed": float(rng.uniform(10.0, 14.0)),
            "runner_entry": float(rng.uniform(30.0, 45.0)),  # [m] up the left arm from its stop line
            "trigger_slack": float(rng.uniform(-0.3, 0.3)),
            "cross_waiting": int(rng.integers(0, 3)),
            "oncoming": int(rng.integers(0, 3)),
            "oncoming_speed": float(rng.uniform(9.0, 12.0)),
            "traffic_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        lw = p["lane_width"]
        layout = intersection(lanes=2, lane_width=lw, arm_length=p["arm_length"],
                              dedicated_left=False)
        route = layout.path(("s_far", "s_in", 1), ("s_in", "n_out", 1), ("n_out", "n_far", 1))
        dt = 1.0 / self.config["simulation_frequency"]
        ego_s = 5.0
        world = World(layout, route, ego_s=ego_s, ego_speed=p["free_speed"], dt=dt, signal=TrafficSignal.north_south_first())
        world.add_signal_poles()
        rng = np.random.default_rng(p["traffic_seed"])
        left_lane = layout.path(("s_far", "s_in", 0), ("s_in", "n_out", 0), ("n_out", "n_far", 0))
        add_pacing_trucks(world, left_lane, ego_s + CAR_SIZE[0] / 2 + p["truck_lead"], p["trucks"], p["free_speed"], rng)
        # the runner: inner lane of the west arm, eastbound, ignores its red light and yields to nobody
        runner_path = layout.path(("w_far", "w_in", 0), ("w_in", "e_out", 0), ("e_out", "e_far", 0))
        conflict = route.crossing(runner_path)
        entry_s = layout.lane("w_far", "w_in", 0).length - p["runner_entry"]
        travel = (conflict[1] - entry_s) / p["runner_speed"]
        trigger = Trigger(conflict[0] - CAR_SIZE[0] / 2, travel + p["trigger_slack"], distance=4.0)
        # it is synchronised with the ego's centre a little before the conflict: it meets the ego's front
        meet = CruiseArrival(conflict[0] - CAR_SIZE[0] / 4)
        world.actors.add_moving(kind=ActorKind.CAR, path=runner_path, s=entry_s, speed=0.0, size=CAR_SIZE,
                                target_speed=p["runner_speed"], hazard=True, yields=False, obeys_lights=False,
                                launch_speed=p["runner_speed"], start=trigger, appears_on=trigger,
                                max_accel=RUNNER_MAX_ACCEL,
                                behaviour=SyncArrival(conflict[1], meet, *RUNNER_SPEED_RANGE, commit_distance=12.0))
        # cross traffic waiting at its red light (east arm) and oncoming traffic on the opposite arm
        east = layout.path(("e_far", "e_in", 1), ("e_in", "w_out", 1))
        add_lane_traffic(world, east, p["cross_waiting"], 8.0, rng, first_s=east.length * 0.5, gap_range=(3.0, 6.0))
        opposite = layout.path(("n_far", "n_in", 1), ("n_in", "s_out", 1), ("s_out", "s_far", 1))
        add_lane_traffic(world, opposite, p["oncoming"], p["oncoming_speed"], rng, first_s=10.0, truck_share=0.0)
        junction_s = layout.lane("s_far", "s_in", 1).length
        return Episode(world, free_speed=p["free_speed"], junctions=((junction_s, "straight"),))
