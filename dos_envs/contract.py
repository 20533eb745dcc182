"""What the environment, its agents and the models trained on it agree on, defined once.

Import these names rather than re-declaring them: the case split, the navigation commands (their index is
the observation's `command`), the ego's size (the simulated car, the expert's planning box and the model's
consistency-loss footprint), the camera names (observation keys) and the light-state classes.
This module imports nothing heavy, so the model side can use it without loading the simulator.
"""
from __future__ import annotations

NUM_CASES = 25
TRAIN_CASES = tuple(range(0, 5))
EVAL_CASES = tuple(range(5, NUM_CASES))

COMMANDS: tuple[str, ...] = ("follow", "left", "right", "straight")  # observation "command" = index here
NUM_LIGHT_STATES = 4  # dos_envs.common.scene.LightState: none / red / yellow / green

EGO_SIZE: tuple[float, float, float] = (4.6, 1.9, 1.5)  # length, width, height (m); a sedan
EGO_LENGTH, EGO_WIDTH = EGO_SIZE[0], EGO_SIZE[1]

CAMERA_NAMES: tuple[str, ...] = ("front", "left", "right", "rear", "focus")
LIDAR_NAME = "lidar"
MEASUREMENT_KEYS: tuple[str, ...] = ("speed", "command", "target_point")
