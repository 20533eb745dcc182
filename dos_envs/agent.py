"""The one interface every agent the benchmark runs implements (design §8)."""
from __future__ import annotations

from typing import Any

import numpy as np


class Agent:
    """Base class for DOS agents.

    `privileged = True` declares that the agent reads `info["privileged"]` (ground truth the sensors may not
    show); the runner reports it in its tables. `env_config` is merged into the environment config the
    runner builds for this agent (e.g. `{"sensors": {"enabled": False}}` for agents that need no images).
    """

    privileged: bool = False
    env_config: dict[str, Any] = {}

    def reset(self) -> None:
        """Called before each episode."""

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        """Return the action `(acceleration/brake, steering)` in [-1, 1]^2 for this 10 Hz step."""
        raise NotImplementedError
