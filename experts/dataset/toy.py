"""A small stand-in environment and expert honouring the collector's contract, for tests and benchmarks.

The collector only needs: `reset(seed=, options=)`, `step(action)`, `info["privileged"]` read by name (a
dict here, the DOS envs' `PrivilegedView`) with "scene", "visible", "light_state", "stop_sign", "command",
"target_point", and `env.unwrapped.roadmap`. `ToyStreetEnv` gives
exactly that on a straight street (ego, two cars, a crossing pedestrian, a traffic light) with seeded,
deterministic dynamics, so the dataset pipeline can be tested without the DOS simulator.
"""
from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from dos_envs.agent import Agent
from dos_envs.simulation.scene import ActorKind, Actors, Ground, LightState, RoadMap, Scene

DT = 0.1


class ToyStreetEnv(gym.Env):
    """Ego on a straight road along +x; config: episode_steps, step_delay (s, to slow it down), case offset."""

    def __init__(self, scenario: str = "toy", config: dict[str, Any] | None = None):
        self.config = {"episode_steps": 60, "step_delay": 0.0, **(config or {})}
        self.scenario = scenario
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict({"speed": gym.spaces.Box(0.0, 50.0, (1,), dtype=np.float32)})
        self.roadmap = RoadMap.blank(-50.0, 250.0, -20.0, 20.0, resolution=0.5)
        self.roadmap.paint_polygon(np.array([[-50, -3.5], [250, -3.5], [250, 3.5], [-50, 3.5]]), Ground.ROAD)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        case = (options or {}).get("case")
        rng = np.random.default_rng(1000 + case) if case is not None else self.np_random
        self.steps = 0
        self.ego = np.array([0.0, rng.uniform(-0.5, 0.5), 0.0, rng.uniform(4.0, 8.0)])  # x, y, heading, speed
        self.cars = np.array([[rng.uniform(15, 30), 0.0, rng.uniform(5, 8)],
                              [rng.uniform(-25, -10), 0.0, rng.uniform(5, 8)]])  # x, y, speed
        self.ped = np.array([rng.uniform(30, 50), 6.0, -rng.uniform(0.8, 1.5)])  # x, y, vy
        return self._obs(), self._info()

    def step(self, action):
        acc, steer = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        x, y, h, v = self.ego
        v = max(v + 3.0 * acc * DT, 0.0)
        h = h + v / 2.7 * np.tan(0.5 * steer) * DT
        self.ego = np.array([x + v * np.cos(h) * DT, y + v * np.sin(h) * DT, h, v])
        self.cars[:, 0] += self.cars[:, 2] * DT
        self.ped[1] += self.ped[2] * DT
        self.steps += 1
        if self.config["step_delay"]:
            time.sleep(self.config["step_delay"])
        truncated = self.steps >= self.config["episode_steps"]
        return self._obs(), 0.0, False, truncated, self._info()

    def _obs(self):
        return {"speed": np.array([self.ego[3]], dtype=np.float32)}

    def _info(self):
        x, y, h, v = self.ego
        cars = [dict(id=i + 1, kind=ActorKind.CAR, position=c[:2], velocity=(c[2], 0.0), length=4.6, width=1.9,
                     height=1.5) for i, c in enumerate(self.cars)]
        ped = dict(id=9, kind=ActorKind.PEDESTRIAN, position=self.ped[:2], heading=-np.pi / 2,
                   velocity=(0.0, self.ped[2]), length=0.5, width=0.5, height=1.8, hazard=True)
        phase = LightState.GREEN if (self.steps // 40) % 2 == 0 else LightState.RED
        light = dict(id=20, kind=ActorKind.TRAFFIC_LIGHT, position=(60.0, -5.0), length=0.4, width=0.4, height=5.0,
                     light_state=phase)
        scene = Scene(self.steps * DT, np.array([x, y]), float(h), v * np.array([np.cos(h), np.sin(h)]),
                      actors=Actors.from_rows([*cars, ped, light]))
        target = scene.to_ego_frame(np.array([x + 30.0, 0.0]))
        visible = np.ones(len(scene.actors), dtype=bool)
        visible[2] = self.ped[1] < 3.5  # the pedestrian is hidden while it is behind the (imaginary) parked cars
        return {"privileged": {"scene": scene, "visible": visible, "light_state": int(phase), "stop_sign": False,
                               "command": 3 if x < 60 else 0, "target_point": target}}


class ToyExpert(Agent):
    """Keeps 7 m/s and the lane centre y = 0 (so injected noise is followed by a recovery); it reads the
    privileged scene, so it declares it (a non-privileged agent would get no view from this env)."""

    privileged = True

    def act(self, obs, info) -> np.ndarray:
        scene: Scene = info["privileged"]["scene"]
        lateral = scene.ego_position[1] + 4.0 * np.sin(scene.ego_heading)
        return np.clip(np.array([0.5 * (7.0 - scene.ego_speed), -0.3 * lateral]), -1, 1).astype(np.float32)


def make_toy_env(scenario: str, config: dict[str, Any]) -> ToyStreetEnv:
    return ToyStreetEnv(scenario, config)
