"""The one interface every agent the benchmark runs implements (design §8), and what it is handed.

Per 10 Hz step an agent gets the observation (the enabled sensors plus the measurements `speed`, `command`,
`target_point`, `ego_pose`) and an `info` dict made by `agent_info` from the env's own info:

- every agent: the public bookkeeping `time`, `route_completion`, `infractions` and, at the episode's end,
  `metrics` (`PUBLIC_INFO_KEYS`);
- a privileged agent (`privileged = True`): the env's whole info, with `info["privileged"]`, the
  `PrivilegedView` (ground truth: every actor, hidden ones included, the scenario's flags, the true light
  state);
- any other agent: `info["perception"]`, the `PerceptionView` (the actors its sensors see now, the light
  state while the light is visible, the ego and navigation measurements) and no "privileged" key.

The keys are an allow-list: whatever else the env puts in its info (now or later) reaches privileged agents
only, so a new ground-truth entry cannot leak to the others by default. `dos_envs.rollout.rollout` is the
one loop that applies it; the tools that need ground truth read the env's full info through its callback.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dos_envs.views import PerceptionView, PrivilegedView

PRIVILEGED_KEY = "privileged"
PERCEPTION_KEY = "perception"
PUBLIC_INFO_KEYS: tuple[str, ...] = ("time", "route_completion", "infractions", "metrics")


class Agent:
    """Base class for DOS agents.

    `privileged = True` declares that the agent reads `info["privileged"]` (ground truth the sensors may not
    show); the runner then hands it that view, and reports the flag in its tables. Without it the agent is
    handed `info["perception"]` instead (see the module docstring). `env_config` is merged into the
    environment config the runner builds for this agent (e.g. `{"sensors": {"enabled": False}}` for agents
    that need no images; the perception view's visibility flags then come from the default sensor rig).
    """

    privileged: bool = False
    env_config: dict[str, Any] = {}

    def reset(self) -> None:
        """Called before each episode."""

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        """Return the action `(acceleration/brake, steering)` in [-1, 1]^2 for this 10 Hz step."""
        raise NotImplementedError

    def dashboard_panels(self, focus: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """What the agent made of its last step, for `dos-dashboard`: title -> (H, W) or (H, W, 3) image, forward
        up and the ego's left on the left. `focus` is an ego-frame point (x, y) of interest (the hazard's).
        None by default."""
        return {}

    def view(self, info: dict[str, Any]) -> PrivilegedView | PerceptionView:
        """The view this agent is entitled to: `info["privileged"]` if it declares `privileged`, else
        `info["perception"]` (a `PrivilegedView` or `PerceptionView`, which share the measurement fields)."""
        return info[PRIVILEGED_KEY if self.privileged else PERCEPTION_KEY]


def agent_info(info: dict[str, Any], privileged: bool) -> dict[str, Any]:
    """What an agent declaring `privileged` gets of the env's `info`: all of it, or the public keys plus the
    perception view. That view is derived from the env's privileged view, so an env whose info has none (a
    test double) gives non-privileged agents the public keys only."""
    if privileged:
        return info
    public = {k: info[k] for k in PUBLIC_INFO_KEYS if k in info}
    truth = info.get(PRIVILEGED_KEY)
    return public if truth is None else {**public, PERCEPTION_KEY: PerceptionView.of(truth)}
