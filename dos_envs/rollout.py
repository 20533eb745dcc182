"""`rollout(env, agent)`: the one loop that drives an agent through an episode.

The benchmark runner, the dataset collector, the occlusion analysis and the dashboard all drive episodes
through it, so they share its step cap and, above all, its privilege rule: the agent is handed
`agent_info(info, agent.privileged)` (see `dos_envs.agent`), never the env's own info. Tools that need the
ground truth (labels, visibility, the hazard's path) get the env's full info through `on_step`, which is
theirs and never the agent's.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from dos_envs.agent import Agent, agent_info

# A guard against an env that never ends its episode (its own route timeout should end it long before).
MAX_EPISODE_STEPS = 20_000


@dataclass(frozen=True)
class Step:
    """One step as `on_step` sees it, before the action is executed: the observation, the env's FULL info
    (ground truth included), the agent's action and the action executed (they differ under `control`)."""

    index: int  # 0 for the reset's observation
    obs: dict[str, np.ndarray]
    info: dict[str, Any]
    action: np.ndarray
    executed: np.ndarray


@dataclass(frozen=True)
class Rollout:
    """How a rollout ended. `info` is the env's last full info (with `metrics` once the episode ended)."""

    info: dict[str, Any]
    steps: int  # env steps taken
    terminated: bool
    truncated: bool
    stopped: bool  # `on_step` asked to stop before the episode ended

    @property
    def ended(self) -> bool:
        """The env ended the episode (neither the step cap nor `on_step` cut it short)."""
        return self.terminated or self.truncated


def rollout(env: gym.Env, agent: Agent, *, case: int | None = None, seed: int | None = None, twin: bool = False,
            max_steps: int = MAX_EPISODE_STEPS, control: Callable[[np.ndarray], np.ndarray] | None = None,
            on_step: Callable[[Step], bool | None] | None = None) -> Rollout:
    """Reset `agent` and `env` (fixed case `case`, or the procedural variant of `seed`; its hazard-free twin
    when `twin`) and drive until the
    episode ends, `max_steps` steps have been taken, or `on_step` returns True.

    `control` maps the agent's action to the one executed (the collector's recovery noise). `on_step` is
    called once per step after the agent acted and before the env steps; returning True stops the rollout
    there, without executing that action (the occlusion analysis stops 1 s after the hazard's entry)."""
    privileged = bool(getattr(agent, "privileged", False))
    agent.reset()
    option = getattr(env.unwrapped, "case_option", "case")  # DOS-Town's fixed cases are its routes
    options = ({} if case is None else {option: case}) | ({"twin": True} if twin else {})
    obs, info = env.reset(seed=seed, options=options or None)
    terminated = truncated = False
    steps = 0
    while steps < max_steps:
        action = np.asarray(agent.act(obs, agent_info(info, privileged)), dtype=np.float32)
        executed = action if control is None else control(action)
        if on_step is not None and on_step(Step(steps, obs, info, action, executed)):
            return Rollout(info, steps, False, False, stopped=True)
        obs, _, terminated, truncated, info = env.step(executed)
        steps += 1
        if terminated or truncated:
            break
    return Rollout(info, steps, bool(terminated), bool(truncated), stopped=False)
