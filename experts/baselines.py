"""Reference baselines for the DOS benchmark: simple agents that bound what a learned agent must beat."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from dos_envs.agent import Agent


def _measurement(name: str, obs: dict[str, Any], info: dict[str, Any], privileged_name: str) -> np.ndarray:
    """`obs[name]` when the env observes it, else the ground truth `info["privileged"][privileged_name]`."""
    value = obs[name] if name in obs else info["privileged"][privileged_name]
    return np.asarray(value, dtype=np.float64).reshape(-1)


class ConstantSpeedAgent(Agent):
    """Follows the route at a constant target speed and never brakes for anything it sees.

    Longitudinal: a P-controller on the measured speed. Lateral: pure pursuit on the route's target point
    (ego frame, x forward, y left; positive steering turns left). The defaults match the DOS ego: highway-env's
    kinematic bicycle, whose curvature is about tan(steering) / car length (4.6 m), and the env's default
    `max_steering` of 0.6 rad at action ±1; they are constructor arguments for other vehicle models.
    """

    # Reads `info["privileged"]` only for the measurements its observation lacks (speed, target point).
    privileged = False
    # It looks at no camera or LiDAR, so the env need not render them (the measurements stay in the obs).
    env_config: dict[str, Any] = {"sensors": {"enabled": False}}

    def __init__(
        self,
        target_speed: float = 8.0,
        speed_gain: float = 0.5,
        wheelbase_m: float = 4.6,
        max_steer_rad: float = 0.6,
    ) -> None:
        self.target_speed = target_speed
        self.speed_gain = speed_gain  # action units per m/s of speed error
        self.wheelbase_m = wheelbase_m
        self.max_steer_rad = max_steer_rad

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        speed = float(_measurement("speed", obs, info, "ego_speed")[0])
        x, y = _measurement("target_point", obs, info, "target_point")[:2]
        throttle = self.speed_gain * (self.target_speed - speed)
        distance_sq = x * x + y * y
        # Pure pursuit: the arc through the ego position, tangent to the heading, that reaches the target point.
        curvature = 2.0 * y / distance_sq if distance_sq > 1e-6 else 0.0
        steer = math.atan(self.wheelbase_m * curvature) / self.max_steer_rad
        return np.clip(np.array([throttle, steer], dtype=np.float32), -1.0, 1.0)
