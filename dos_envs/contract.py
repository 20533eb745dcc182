"""What the environment, its agents and the models trained on it agree on, defined once.

Import these names rather than re-declaring them: the case split, the navigation commands (their index is
the observation's `command`), the ego's size (the simulated car, the expert's planning box and the model's
consistency-loss footprint), the camera names (observation keys) and the light-state classes. The two
views of the world an agent is handed, `PrivilegedView` and `PerceptionView`, are `dos_envs.views`'s.
This module imports nothing of the package (numpy only inside `controls_to_action`): the model side uses it
without loading the simulator, and every layer, the simulation included, may import it (tests/test_imports.py).
"""
from __future__ import annotations

NUM_CASES = 25
TRAIN_CASES = tuple(range(0, 5))
EVAL_CASES = tuple(range(5, NUM_CASES))

COMMANDS: tuple[str, ...] = ("follow", "left", "right", "straight")  # observation "command" = index here
NUM_LIGHT_STATES = 4  # dos_envs.simulation.scene.LightState: none / red / yellow / green

EGO_SIZE: tuple[float, float, float] = (4.6, 1.9, 1.5)  # length, width, height (m); a sedan
EGO_LENGTH, EGO_WIDTH = EGO_SIZE[0], EGO_SIZE[1]

# The traffic-sign labels' reach: the next stop line's light state within LIGHT_LABEL_RANGE of the ego's front,
# its stop sign within STOP_SIGN_LABEL_RANGE (m); so a model's "stop sign ahead" means a line at most that far
LIGHT_LABEL_RANGE, STOP_SIGN_LABEL_RANGE = 60.0, 30.0

CAMERA_NAMES: tuple[str, ...] = ("front", "left", "right", "rear", "focus")
LIDAR_NAME = "lidar"
# `ego_pose` is (x, y, heading) in the episode's world frame (m, m, rad), as a GNSS receiver and a compass give
# (CARLA's leaderboard agents have both): the ego's own motion, which a memory of earlier frames needs to place them
MEASUREMENT_KEYS: tuple[str, ...] = ("speed", "command", "target_point", "ego_pose")

# How a careful driver drives, shared by the expert that plans with it and the minimum-speed rule that judges
# by it (dos_envs.scoring.criteria): planned braking, comfortable cornering, and how close to the route's centre line
# a pedestrian stands in or at the roadway.
COMFORT_DECEL = 3.0  # [m/s^2]
# [m/s^2] toward a stop line it must stop at (a red light, a stop sign), a careful driver eases off early,
# from v^2 / (2 * LINE_EASE_DECEL) + 10 m, rather than braking late at COMFORT_DECEL
LINE_EASE_DECEL = 1.0
LATERAL_ACCEL = 2.5  # [m/s^2]
# [m/s^2] a curve taken with more lateral acceleration than this is driven faster than the road allows (the
# basic speed law: no faster than is safe); the speed-limit rule judges the turns by it
SAFE_LATERAL_ACCEL = 4.0
PEDESTRIAN_LATERAL = 4.5  # [m]

# Action scaling: action[0] = +1 is MAX_ACCELERATION, -1 is MAX_DECELERATION (m/s^2); action[1] = ±1 is
# ±MAX_STEERING (rad, front wheel, positive to the left). These are the env config's defaults (keys
# max_acceleration, max_deceleration, max_steering); the two functions below are the one mapping.
MAX_ACCELERATION, MAX_DECELERATION, MAX_STEERING = 4.0, 8.0, 0.6


def action_to_controls(action, max_acceleration: float = MAX_ACCELERATION, max_deceleration: float = MAX_DECELERATION,
                       max_steering: float = MAX_STEERING) -> tuple[float, float]:
    """An action in [-1, 1]^2 (clipped) -> (acceleration m/s^2, front-wheel angle rad)."""
    a = min(max(float(action[0]), -1.0), 1.0)
    s = min(max(float(action[1]), -1.0), 1.0)
    return a * (max_acceleration if a >= 0 else max_deceleration), s * max_steering


def controls_to_action(accel: float, steer: float, max_acceleration: float = MAX_ACCELERATION,
                       max_deceleration: float = MAX_DECELERATION, max_steering: float = MAX_STEERING):
    """(acceleration m/s^2, front-wheel angle rad) -> the action in [-1, 1]^2 that asks for them (saturated)."""
    import numpy as np

    a = accel / (max_acceleration if accel >= 0 else max_deceleration)
    return np.clip(np.array([a, steer / max_steering], dtype=np.float32), -1.0, 1.0)

