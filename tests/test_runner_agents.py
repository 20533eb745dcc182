"""The agent registry of `dos-bench` and the constant-speed baseline."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dos_envs.benchmark.agents import AgentError, SB3Agent, detect_sb3_algorithm, resolve_agent
from experts.baselines import ConstantSpeedAgent


def test_unknown_agent_lists_registered_names() -> None:
    with pytest.raises(AgentError, match=r"unknown agent 'nobody'; registered agents: constant-speed, expert"):
        resolve_agent("nobody")


def test_registered_and_module_paths_resolve() -> None:
    recipe = resolve_agent("constant-speed", {"target_speed": 5.0})
    assert recipe.cls is ConstantSpeedAgent and recipe.build().target_speed == 5.0
    assert resolve_agent("experts.baselines:ConstantSpeedAgent").cls is ConstantSpeedAgent


@pytest.mark.parametrize(
    ("name", "kwargs", "message"),
    [
        ("constant-speed", {"top_speed": 5}, "does not accept the keyword arguments"),
        ("experts.baselines:Nothing", {}, "cannot load agent class 'experts.baselines:Nothing'"),
        ("numpy:ndarray", {}, "not a subclass of dos_envs.agent.Agent"),
        ("sb3:missing.zip", {}, "model file 'missing.zip' does not exist"),
    ],
)
def test_bad_agents_are_refused(name: str, kwargs: dict, message: str) -> None:
    with pytest.raises(AgentError, match=message):
        resolve_agent(name, kwargs)


def test_sb3_model_file_is_wrapped(tmp_path: Path) -> None:
    from stable_baselines3 import A2C, PPO

    ppo, a2c = tmp_path / "ppo.zip", tmp_path / "a2c.zip"
    PPO("MlpPolicy", "Pendulum-v1", device="cpu").save(ppo)
    A2C("MlpPolicy", "Pendulum-v1", device="cpu").save(a2c)
    assert (detect_sb3_algorithm(ppo), detect_sb3_algorithm(a2c)) == ("PPO", "A2C")

    recipe = resolve_agent(f"sb3:{ppo}")
    assert recipe.cls is SB3Agent and recipe.kwargs["algorithm"] == "PPO"
    assert resolve_agent(f"sb3:A2C:{a2c}").kwargs == {"path": str(a2c), "algorithm": "A2C"}
    agent = recipe.build()
    action = agent.act(np.zeros(3, np.float32), {})
    assert action.shape == (1,) and action.dtype == np.float32


def test_constant_speed_agent_holds_speed_and_pursues_the_target() -> None:
    agent = ConstantSpeedAgent(target_speed=8.0)
    slow_left = agent.act({"speed": np.array([4.0]), "target_point": np.array([10.0, 2.0])}, {})
    assert slow_left[0] == pytest.approx(1.0) and 0 < slow_left[1] < 1  # speeds up, steers left
    # Pure pursuit: curvature 2y/d^2 = 4/104, times the 4.6 m wheelbase, as a share of the 0.6 rad range.
    assert slow_left[1] == pytest.approx(math.atan(4.6 * 4.0 / 104.0) / 0.6)

    # Above the target it eases off; it reads nothing but the observation (an empty info).
    fast_right = agent.act({"speed": np.array([9.0]), "target_point": np.array([5.0, -3.0])}, {})
    assert fast_right[0] == pytest.approx(-0.5) and fast_right[1] < 0
    cruising = agent.act({"speed": np.array([8.0]), "target_point": np.array([8.0, 0.0])}, {})
    assert cruising.tolist() == [0.0, 0.0]
