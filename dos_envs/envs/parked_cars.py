"""#1 ParkedCars: a pedestrian seen on the sidewalk beside a parked van runs out through the gap behind it.

Intermittent occlusion: the pedestrian waits on the sidewalk at a gap between two parked vans, past an open
stretch of curb where no car is parked. An approaching ego sees it over that open stretch until the van before
the gap comes between them, about 20-25 m out (inside the 30 m ahead that the BEV labels cover,
`dos_envs.labels.X_RANGE`), and sees it again only a fraction of a second before it is in the ego's lane. It
runs out on a trigger: when the ego's time to reach the crossing matches the pedestrian's run into the lane,
so an agent that keeps its speed meets it.

The sighting is placed inside the grid on purpose. With a block of two or three vans before the gap (the first
version), the pedestrian was seen only from 72-75 m, a grid's length beyond any ego-centred BEV memory, and then
hidden for 7 s: no model with such a memory could have remembered it (`docs/experiments.md`).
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
            "open_curb": float(rng.uniform(10.0, 16.0)),  # [m] no car parked before the van, so the sidewalk shows
            "ready_margin": float(rng.uniform(0.2, 0.6)),  # [s] at the gap this long before any ego could trigger it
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
        # the sidewalk's centre line, 0.2 m nearer the curb: the van hides a pedestrian waiting there from about
        # 20-25 m out, so it is seen inside a 30 m grid and then hidden >= 1 s before it is in the ego's path
        walk_y = lane_right - p["parking_width"] - SIDEWALK_WIDTH / 2 + 0.2
        xc, gap = p["crossing_x"], p["crossing_gap"]
        rng = np.random.default_rng(p["parked_seed"])
        # Sedans along the curb, an open stretch of curb, then one van before the crossing gap: the van hides
        # the sidewalk at the gap from an ego nearer than about 20-25 m, the open curb shows it from farther.
        van_start = xc - gap / 2 - (VAN_SIZE[0] + 1.0)
        park_vehicles(world, rng, park_y, 0.0, van_start - p["open_curb"], CAR_SIZE)
        park_vehicles(world, rng, park_y, van_start, xc - gap / 2, VAN_SIZE, tight=True)
        park_vehicles(world, rng, park_y, xc + gap / 2, xc + gap / 2 + VAN_SIZE[0] + 0.5, VAN_SIZE, tight=True)
        park_vehicles(world, rng, park_y, xc + gap / 2 + VAN_SIZE[0] + 1.5, xc + 80.0, CAR_SIZE)

        # from the sidewalk to the near side of the ego's footprint when it drives the lane centre
        into_lane = abs(walk_y + p["lane_width"] / 2 + CAR_SIZE[1] / 2)
        ego_conflict_s = float(route.project(np.array([[xc, -p["lane_width"] / 2]]))[0][0])
        trigger = Trigger(ego_conflict_s - CAR_SIZE[0] / 2, into_lane / p["dash_speed"] + p["trigger_slack"], distance=3.0)
        # walk the sidewalk to the gap, wait there, run out through the gap. It is at the gap `ready_margin`
        # before even an ego at the limiter's top speed could fire the trigger (so no ego outruns it).
        top = self.config["max_speed"]
        at_gap = (trigger.route_s - top * trigger.time - ego_s) / top - p["ready_margin"]
        walk_before = max(p["walk_speed"] * at_gap, 1.0)
        far_side = p["lane_width"] + SIDEWALK_WIDTH / 2
        ped_path = Path.through([[xc - walk_before, walk_y], [xc, walk_y], [xc, far_side]])
        world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=ped_path, s=0.0, speed=0.0, size=PEDESTRIAN_SIZE,
                                target_speed=p["walk_speed"], hazard=True, wait_s=walk_before,
                                launch_speed=p["dash_speed"], start=trigger)
        # Oncoming traffic starts 5 m past the crossing, so it has met the ego before the pedestrian runs: a driver
        # braking for the pedestrian while the van still hides it from the ego would give it away (the twin,
        # which has no pedestrian, would differ while it is hidden; tests/test_twins.py).
        oncoming = layout.path(("e", "w", 0))
        add_lane_traffic(world, oncoming, p["oncoming"], p["oncoming_speed"], rng, first_s=oncoming.length - xc + 5.0)
        return Episode(world, free_speed=p["free_speed"])
