"""#1 ParkedCars: a pedestrian seen on the sidewalk steps into a gap between parked vans and runs out.

Intermittent occlusion: the pedestrian's head shows over the parked sedans while it walks the sidewalk;
once it stands in the gap between the vans it is hidden, and it is visible again only a fraction of a
second before it is in the ego's lane. It runs out on a trigger: when the ego's time to reach the
crossing matches the pedestrian's run into the lane, so an agent that keeps its speed meets it.
"""
from __future__ import annotations

import numpy as np

from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.traffic import add_lane_traffic, park_vehicles
from dos_envs.simulation.actors import CAR_SIZE, PEDESTRIAN_SIZE, VAN_SIZE
from dos_envs.simulation.layout import SIDEWALK_WIDTH, street
from dos_envs.simulation.path import Path
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.triggers import Trigger
from dos_envs.simulation.world import World


class ParkedCarsEnv(DOSEnv):
    scenario = "parked_cars"
    scenario_index = 1

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        return {
            "lane_width": float(rng.uniform(3.2, 3.8)),
            "parking_width": float(rng.uniform(2.2, 2.6)),
            "free_speed": float(rng.uniform(8.5, 11.0)),
            "crossing_x": float(rng.uniform(95.0, 115.0)),
            "crossing_gap": float(rng.uniform(1.2, 2.0)),
            "vans_before": int(rng.integers(2, 4)) if case is None else 2 + case % 2,
            "ready_margin": float(rng.uniform(0.2, 0.6)),  # [s] in the gap this long before any ego could trigger it
            "walk_speed": float(rng.uniform(1.2, 1.6)),
            "dash_speed": float(rng.uniform(2.5, 3.5)),  # [m/s] out of the gap: a run, not a walk
            "trigger_slack": float(rng.uniform(-0.1, 0.3)),  # [s] added to the matched trigger time
            "oncoming": int(rng.integers(1, 5)),
            "oncoming_speed": float(rng.uniform(7.0, 10.0)),
            "parked_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        layout = street(length=p["crossing_x"] + 80.0, lane_width=p["lane_width"], parking_width=p["parking_width"])
        route = layout.path(("w", "e", 0))
        route = Path(route.points[route.points[:, 0] <= p["crossing_x"] + 45.0])
        ego_s = 5.0
        world = World(layout, route, ego_s=ego_s, ego_speed=p["free_speed"], dt=1.0 / self.config["simulation_frequency"])
        lane_right = -p["lane_width"]
        park_y = lane_right - p["parking_width"] / 2
        walk_y = lane_right - p["parking_width"] - SIDEWALK_WIDTH / 2
        xc, gap = p["crossing_x"], p["crossing_gap"]
        rng = np.random.default_rng(p["parked_seed"])
        # Sedans along the curb let an adult's head show over them; a block of vans before the crossing gap
        # hides the sidewalk behind it once the ego is within about twice the block's length.
        van_block = p["vans_before"] * (VAN_SIZE[0] + 1.0)
        park_vehicles(world, rng, park_y, 0.0, xc - gap / 2 - van_block, CAR_SIZE)
        park_vehicles(world, rng, park_y, xc - gap / 2 - van_block, xc - gap / 2, VAN_SIZE, tight=True)
        park_vehicles(world, rng, park_y, xc + gap / 2, xc + gap / 2 + VAN_SIZE[0] + 0.5, VAN_SIZE, tight=True)
        park_vehicles(world, rng, park_y, xc + gap / 2 + VAN_SIZE[0] + 1.5, xc + 80.0, CAR_SIZE)

        # from the gap to the near side of the ego's footprint when it drives the lane centre
        into_lane = abs(park_y + p["lane_width"] / 2 + CAR_SIZE[1] / 2)
        ego_conflict_s = float(route.project(np.array([[xc, -p["lane_width"] / 2]]))[0][0])
        trigger = Trigger(ego_conflict_s - CAR_SIZE[0] / 2, into_lane / p["dash_speed"] + p["trigger_slack"], distance=3.0)
        # walk the sidewalk (seen over the sedans), step into the gap between the vans (hidden), wait, run out.
        # It is in the gap `ready_margin` before even an ego at the limiter's top speed could fire the trigger
        # (so no ego outruns it), and walks in view until then, while an ego at free speed comes within about
        # 50 m: near enough for its cameras to resolve the head over the sedans.
        top = self.config["max_speed"]
        in_gap_at = (trigger.route_s - top * trigger.time - ego_s) / top - p["ready_margin"]
        step_in = abs(walk_y - park_y)  # from the sidewalk into the gap
        walk_before = max(p["walk_speed"] * in_gap_at - step_in, 1.0)
        far_side = p["lane_width"] + SIDEWALK_WIDTH / 2
        ped_path = Path.through([[xc - walk_before, walk_y], [xc, walk_y], [xc, park_y], [xc, far_side]])
        world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=ped_path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
                                target_speed=p["walk_speed"], hazard=True, wait_s=walk_before + step_in,
                                launch_speed=p["dash_speed"], start=trigger)
        add_lane_traffic(world, layout.path(("e", "w", 0)), p["oncoming"], p["oncoming_speed"], rng, first_s=10.0)
        return Episode(world, free_speed=p["free_speed"])
