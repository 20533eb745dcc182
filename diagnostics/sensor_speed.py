"""Sensor speed on a synthetic urban scene (a 4-way intersection, ~30 actors): ms per observation.

Run: `python diagnostics/sensor_speed.py [--actors 30] [--repeats 50] [--real]`. Each sensor is timed in a suite of its
own (so its time includes casting its own rays); then the full paper rig (5 cameras + LiDAR + visibility) and
the visibility-only query. The ego drives through the intersection so the scene changes between frames.
`--real` also times the full rig on 80 recorded steps of ParkedCars, SuddenBrake and RedLightRunner (case 5).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from dos_envs.plumbing.cli import option, parse_args  # noqa: E402
from dos_envs.sensors import CAMERA_NAMES, SENSOR_NAMES, SensorSuite
from dos_envs.simulation.scene import Actors, ActorKind, Ground, LightState, RoadMap, Scene


def urban_roadmap() -> RoadMap:
    roadmap = RoadMap.blank(-120.0, 120.0, -120.0, 120.0)
    square = lambda x0, y0, x1, y1, ground: roadmap.paint_polygon(  # noqa: E731
        np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), ground
    )
    for sign in (-1, 1):
        square(-120, sign * 7, 120, sign * 10, Ground.SIDEWALK)
        square(sign * 7, -120, sign * 10, 120, Ground.SIDEWALK)
    square(-120, -7, 120, 7, Ground.ROAD)
    square(-7, -120, 7, 120, Ground.ROAD)
    square(-120, -0.15, -8, 0.15, Ground.LANE_MARK)
    square(8, -0.15, 120, 0.15, Ground.LANE_MARK)
    square(-0.15, -120, 0.15, -8, Ground.LANE_MARK)
    square(-0.15, 8, 0.15, 120, Ground.LANE_MARK)
    square(-8, -7, -7.5, 0, Ground.STOP_LINE)
    square(-12, -7, -9, 7, Ground.CROSSWALK)
    square(-120, -6.8, -14, -4.8, Ground.PARKING)
    return roadmap


def urban_actors(count: int, rng: np.random.Generator) -> Actors:
    rows: list[dict] = []
    for k, (x, y) in enumerate([(-9, -9), (9, 9), (-9, 9), (9, -9)]):  # lights at the corners
        rows.append(dict(kind=ActorKind.TRAFFIC_LIGHT, position=(x, y), length=0.4, width=0.4, height=5.0,
                         light_state=LightState.RED if k % 2 else LightState.GREEN))
    rows.append(dict(kind=ActorKind.STOP_SIGN, position=(-30, -8), length=0.3, width=0.3, height=2.2))
    kinds = [(ActorKind.CAR, 4.5, 1.8, 1.5), (ActorKind.TRUCK, 10.0, 2.6, 3.6), (ActorKind.PEDESTRIAN, 0.5, 0.5, 1.8)]
    while len(rows) < count:
        kind, length, width, height = kinds[rng.choice(3, p=[0.65, 0.15, 0.2])]
        if kind == ActorKind.PEDESTRIAN:
            along, side = rng.uniform(-60, 60), rng.choice([-8.5, 8.5])
        else:
            along, side = rng.uniform(-70, 70), rng.choice([-3.5, 3.5])
        vertical = rng.random() < 0.5
        position = (side, along) if vertical else (along, side)
        rows.append(dict(kind=kind, position=position, heading=np.pi / 2 if vertical else 0.0,
                         length=length, width=width, height=height))
    for i, row in enumerate(rows):
        row["id"] = i
    return Actors.from_rows(rows)


def time_ms(fn, scenes: list[Scene], repeats: int) -> str:
    """Median wall and CPU time of one call in ms; on a shared machine CPU time is the steadier of the two."""
    fn(scenes[0])  # warm-up
    wall, cpu = [], []
    for i in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn(scenes[i % len(scenes)])
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return f"{np.median(wall) * 1e3:8.2f}{np.median(cpu) * 1e3:8.2f}"


@dataclass
class Args:
    """Milliseconds per observation of each sensor, the full rig and the visibility query."""

    actors: int = option(30, "actors in the synthetic intersection")
    repeats: int = option(50, "timed observations per sensor (the median is printed)")
    real: bool = option(False, "also time scenes recorded from three environments")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)

    rng = np.random.default_rng(0)
    roadmap, actors = urban_roadmap(), urban_actors(args.actors, rng)
    scenes = [Scene(0.1 * i, np.array([-40.0 + 1.0 * i, -3.5]), 0.0, np.array([10.0, 0.0]), actors=actors)
              for i in range(20)]
    off = {name: {"enabled": False} for name in SENSOR_NAMES}

    print(f"{len(actors)} actors, median ms per observation over {args.repeats}; load {os.getloadavg()[0]:.1f}")
    print(f"  {'':<22s}{'wall':>8s}{'cpu':>8s}")
    for name in SENSOR_NAMES:
        single = SensorSuite({**off, name: {"enabled": True}})
        print(f"  {name:<22s}{time_ms(lambda s: single.observe(s, roadmap), scenes, args.repeats)}")
    full = SensorSuite()
    camera_only = SensorSuite({"lidar": {"enabled": False}})
    print(f"  {'all 5 cameras':<22s}{time_ms(lambda s: camera_only.observe(s, roadmap), scenes, args.repeats)}")
    full_ms = time_ms(lambda s: full.observe_with_visibility(s, roadmap), scenes, args.repeats)
    print(f"  {'full suite + visible':<22s}{full_ms}")
    print(f"  {'visible() only':<22s}{time_ms(full.visible, scenes, args.repeats)}")
    assert set(CAMERA_NAMES) <= set(full.observation_space.spaces)
    if args.real:
        real_scenes(args.repeats)


def real_scenes(repeats: int) -> None:
    """Full rig + visibility on the scenes an environment actually produces (ms per observation)."""
    import gymnasium as gym  # noqa: PLC0415

    import dos_envs  # noqa: F401, PLC0415 (registers the environments)

    print(f"  {'real scenes (80 steps)':<22s}{'wall':>8s}{'cpu':>8s}")
    for env_id in ("dos/ParkedCars-v0", "dos/SuddenBrake-v0", "dos/RedLightRunner-v0"):
        env = gym.make(env_id)
        env.reset(options={"case": 5})
        base, scenes = env.unwrapped, []
        for _ in range(80):
            *_, info = env.step([0.0, 0.0])
            scenes.append(info["privileged"].scene)
        suite = base.sensors
        timing = time_ms(lambda s: suite.observe_with_visibility(s, base.roadmap), scenes, max(repeats, len(scenes)))
        print(f"  {env_id.split('/')[1]:<22s}{timing}")
        env.close()


if __name__ == "__main__":
    main()
