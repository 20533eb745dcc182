"""DOS-Town: long routes through a town (the paper's Town05 Long analogue), on the DOS world and rules.

`dos/Town-v0`. `reset(options={"route": k})`, k in 0..9, drives the benchmark's route k through town 0;
without a route the seed draws a procedural route through one of the training towns (seeds 1..TRAINING_TOWNS).
Routes are 1-2 km with turns of every kind at signalised and all-way-stop junctions
(`dos_envs.simulation.town`), among background traffic on routes of its own that obeys the same rules as the
DOS scenarios' actors and leaves the town where its route ends, cars parked along a share of the curbs and
pedestrians on the sidewalks. Every block after the first where one fits holds a scenario instance, and
some junctions one of the junction kinds (`dos_envs.envs.town_scenarios`). The observation, the views, the labels and
the scoring are the DOS envs' own: route completion over the whole route, the per-km rates, the blocked
and timeout rules.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from dos_envs import TOWN, TOWN_NUMBER
from dos_envs.simulation.scene import ActorKind
from dos_envs.simulation.town import BLOCK, Drive, Town
from dos_envs.simulation.path import Path
from dos_envs.simulation.actors import CAR_SIZE, PEDESTRIAN_SIZE, TRUCK_SIZE, VAN_SIZE
from dos_envs.simulation.world import World
from dos_envs.envs.base import DOSEnv, Episode
from dos_envs.envs.town_scenarios import BLOCK_SCENARIOS, JUNCTION_SCENARIOS, Block, BlockScenario, Crossing, Instance
from dos_envs.envs.traffic import park_vehicles

NUM_ROUTES = 10
TRAINING_TOWNS = 20
ROUTE_LENGTH = (1000.0, 2000.0)  # [m]
START_S = 10.0  # [m] the ego starts this far out of its first junction's box


class TownEnv(DOSEnv):
    scenario = TOWN
    scenario_index = TOWN_NUMBER
    case_option = "route"
    num_cases = NUM_ROUTES
    junction_allowance_s = 30.0  # about a signal cycle (two greens of 10-16 s, yellows and all-reds)

    def sample_params(self, rng: np.random.Generator, case: int | None) -> dict:
        town_seed = 0 if case is not None else int(rng.integers(1, TRAINING_TOWNS + 1))
        town = Town.get(town_seed)
        lo, hi = ROUTE_LENGTH
        for _ in range(100):  # the walk counts whole blocks; the route ends part of the way along its last one
            drive = town.random_drive(rng, lo + BLOCK, hi)
            if lo <= town.path(drive)[0].length - START_S <= hi:
                break
        else:
            raise RuntimeError(f"no route of {lo:.0f}-{hi:.0f} m found in town {town_seed}")
        return {
            "town_seed": town_seed,
            "start": drive.start, "first_arm": drive.first_arm, "turns": drive.turns,
            "free_speed": float(rng.uniform(10.0, 12.0)),
            "vehicles": int(rng.integers(20, 30)),
            "truck_share": float(rng.uniform(0.05, 0.15)),
            "traffic_seed": int(rng.integers(2**31)),
            "parked_share": float(rng.uniform(0.25, 0.5)),  # of the town's parking lanes that are in use
            "parked_seed": int(rng.integers(2**31)),
            "junction_share": float(rng.uniform(0.3, 0.6)),  # of the junctions where a junction scenario fits
            "scenario_seed": int(rng.integers(2**31)),
            "walker_seed": int(rng.integers(2**31)),
        }

    def build(self, p: dict) -> Episode:
        town = Town.get(p["town_seed"])
        drive = Drive(tuple(p["start"]), p["first_arm"], tuple(p["turns"]))
        rng = np.random.default_rng(p["scenario_seed"])
        chosen = self._choose_scenarios(town, drive, p, rng)
        detours = {block.lanes.curb.block: block.detour for _, block in chosen if block.detour is not None}
        route, stops = town.path(drive, detours)
        world = World(town.layout, route, ego_s=START_S, ego_speed=0.8 * p["free_speed"],
                      dt=1.0 / self.config["simulation_frequency"], signal=town.signal,
                      stop_sign_approaches=town.stop_sign_approaches)
        world.add_signal_poles()
        world.add_stop_signs()
        self._park(world, town, p)
        instances = self._place_scenarios(world, town, drive, chosen, detours, p, rng)
        self._add_traffic(world, town, p, detours)
        self._add_walkers(world, town, drive, p)
        return Episode(world, free_speed=p["free_speed"], junctions=tuple((float(s), turn) for s, turn in stops),
                       scenarios=tuple(sorted(instances, key=lambda i: i.route_s)))

    @staticmethod
    def _park(world: World, town: Town, p: dict) -> None:
        """Cars, and now and then a van, along a share of the town's parking lanes."""
        rng = np.random.default_rng(p["parked_seed"])
        for curb in town.curbs:
            if rng.random() < p["parked_share"]:
                size = VAN_SIZE if rng.random() < 0.2 else CAR_SIZE
                park_vehicles(world, rng, curb.y, curb.x0, curb.x1, size, frame=curb.frame)

    @staticmethod
    def _choose_scenarios(town: Town, drive: Drive, p: dict, rng: np.random.Generator
                          ) -> list[tuple[BlockScenario, Block]]:
        """One block scenario on every block after the first, where one fits: the kinds that fit in turn,
        from a random one, the avenue kinds first on an avenue; with the detour it asks of the route."""
        route_lanes = town.block_lanes(drive)
        turn = int(rng.integers(len(BLOCK_SCENARIOS)))
        chosen = []
        for k, lanes in enumerate(route_lanes[1:]):
            x_end = lanes.x1 if k + 2 < len(route_lanes) else lanes.x0 + drive.end_fraction * (lanes.x1 - lanes.x0) - 10.0
            block = Block(lanes, lanes.curb.x0, min(lanes.curb.x1, x_end), p["free_speed"])
            fitting = [sc for sc in BLOCK_SCENARIOS if sc.fits(block)]
            wide = [sc for sc in fitting if sc.lanes > 1]
            options = wide or fitting
            if not options:
                continue
            scenario = options[(turn + k) % len(options)]
            detour = scenario.detour(block, rng)
            chosen.append((scenario, replace(block, detour=detour)))
        return chosen

    @staticmethod
    def _place_scenarios(world: World, town: Town, drive: Drive, chosen: list[tuple[BlockScenario, Block]],
                         detours: dict, p: dict, rng: np.random.Generator) -> list[Instance]:
        """A junction scenario (a red-light runner where the route goes straight, an oncoming car behind a truck
        where it turns left off an avenue) at a share of the signalised junctions where one fits (at every one
        for the kinds that are `always` placed), and the
        chosen block scenarios, on the route's lanes as built (detours included)."""
        instances = []
        for k, (node, enter, _leave) in enumerate(drive.junctions()):
            fitting = [sc for sc in JUNCTION_SCENARIOS if sc.fits(town, node, enter, drive.turns[k])]
            draw = rng.random()
            if fitting and (fitting[0].always or draw < p["junction_share"]):
                instances.append(fitting[0].place(world, town, Crossing(node, enter), rng))
        built = {lanes.curb.block: lanes for lanes in town.block_lanes(drive, detours)}
        for scenario, block in chosen:
            instances.append(scenario.place(world, replace(block, lanes=built[block.lanes.curb.block]), rng))
        return instances

    @staticmethod
    def _add_walkers(world: World, town: Town, drive: Drive, p: dict) -> None:
        """Pedestrians walking the sidewalks of the route's blocks, either way, who go indoors at the end of
        their walk (they leave the world); a sidewalk is farther from the route than a pedestrian who makes
        a driver slow down stands (PEDESTRIAN_LATERAL)."""
        rng = np.random.default_rng(p["walker_seed"])
        for block in drive.blocks():
            curb = town.curb(*block)
            for _ in range(int(rng.integers(0, 4))):
                y = curb.sidewalk_y if rng.random() < 0.5 else -curb.sidewalk_y
                x0, x1 = sorted(rng.uniform(curb.x0 - 10.0, curb.x1 + 10.0, size=2))
                if rng.random() < 0.5:
                    x0, x1 = x1, x0
                path = Path.through([curb.frame.point([x0, y]), curb.frame.point([x1, y])])
                speed = float(rng.uniform(1.0, 1.6))
                world.actors.add_moving(kind=ActorKind.PEDESTRIAN, path=path, s=0.0, speed=speed, size=PEDESTRIAN_SIZE,
                                        target_speed=speed, leaves_at_end=True)

    @staticmethod
    def _add_traffic(world: World, town: Town, p: dict, detours: dict) -> None:
        """Background vehicles, each on a drive of its own from a random place on a block, at least 15 m
        apart on a block and clear of the ego's start, round the route's obstacles as the ego goes."""
        rng = np.random.default_rng(p["traffic_seed"])
        ego_block = (tuple(p["start"]), p["first_arm"])
        taken: dict[tuple, list[float]] = {ego_block: [START_S]}
        for _ in range(p["vehicles"]):
            for _attempt in range(20):
                node = town.nodes[int(rng.integers(len(town.nodes)))]
                arms = town.arms_inside(node)
                arm = arms[int(rng.integers(len(arms)))]
                length = town.block_length(node, arm)
                s0 = float(rng.uniform(5.0, length - 10.0))
                gaps = taken.setdefault((node, arm), [])
                clear = 40.0 if (node, arm) == ego_block else 15.0
                if all(abs(s0 - other) > clear for other in gaps):
                    gaps.append(s0)
                    break
            else:
                continue
            drive = town.random_drive(rng, 1500.0, start=(node, arm), end_fraction=1.0)
            path, _ = town.path(drive, detours)
            truck = rng.random() < p["truck_share"]
            size = TRUCK_SIZE if truck else CAR_SIZE
            v = p["free_speed"] * float(rng.uniform(0.85, 1.05))
            world.actors.add_moving(kind=ActorKind.TRUCK if truck else ActorKind.CAR, path=path, s=s0, speed=v,
                                    size=size, target_speed=v, stop_points=world.layout.stop_points_on(path),
                                    leaves_at_end=True)
