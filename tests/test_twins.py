"""Counterfactual twins (design §3, "Twins"): the same scene without its hazard, indistinguishable from the
original wherever the hazard is hidden, so a policy without memory or inference acts the same in both."""
from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import dos_envs
from dos_envs.agent import agent_info
from experts.baselines import VisibleRulesAgent


def _hazards(env: gym.Env) -> list:
    return [a for a in env.unwrapped.episode.world.actors.moving if a.hazard]


@pytest.mark.parametrize("scenario", list(dos_envs.SCENARIOS))
@pytest.mark.parametrize("seed", [None, 4321])  # a fixed case and a procedural variant
def test_twin_is_the_scene_without_its_hazard(scenario, seed):
    env = gym.make(dos_envs.env_id(scenario), config={"sensors": {"enabled": False}})
    options = {"case": 7} if seed is None else {}
    env.reset(seed=seed, options=options)
    world = env.unwrapped.episode.world
    hazards = {a.id for a in _hazards(env)}
    others = [(a.id, a.kind, tuple(a.position)) for a in world.actors.moving if not a.hazard]
    static = [(a.id, tuple(a.position)) for a in world.actors.static]
    env.reset(seed=seed, options={**options, "twin": True})
    twin = env.unwrapped.episode.world
    assert hazards and not _hazards(env)
    assert [(a.id, a.kind, tuple(a.position)) for a in twin.actors.moving] == others  # nobody renumbered or moved
    assert [(a.id, tuple(a.position)) for a in twin.actors.static] == static


def test_twin_option_is_checked():
    env = gym.make("dos/ParkedCars-v0", config={"sensors": {"enabled": False}})
    with pytest.raises(ValueError, match="'twin' must be True or False"):
        env.reset(options={"case": 5, "twin": "yes"})


def _perception_arrays(info: dict) -> dict[str, np.ndarray]:
    """Everything a non-privileged agent is handed, as arrays to compare bit for bit."""
    view = agent_info(info, privileged=False)["perception"]
    out = {f"actors.{f.name}": np.asarray(getattr(view.scene.actors, f.name))
           for f in dataclasses.fields(view.scene.actors)}
    for name in ("ego_speed", "route_s", "target_point", "command", "junction_distance", "stop_line_distance",
                 "light_state", "stop_sign", "free_speed"):
        out[name] = np.asarray(getattr(view, name))
    out["ego_position"] = view.scene.ego_position
    return out


def _assert_same(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what}: {key}")


# (scenario, case): #1 and #3 hide a hazard that was seen; #2 and #4 show it only through the trucks' braking
@pytest.mark.parametrize("scenario,case", [("parked_cars", 6), ("left_turn", 9), ("sudden_brake", 5),
                                           ("red_light_runner", 8)])
def test_twin_gives_identical_observations_while_the_hazard_is_hidden(scenario, case):
    """Drive the original with `visible` and replay its actions in the twin, with the default sensor rig. At
    every step where the hazard is hidden, up to its last emergence into view (#1, #3), or before it comes
    into the world (#2, #4: the trucks brake once it is there), the sensor observation and the perception
    view are bit-identical."""
    original = gym.make(dos_envs.env_id(scenario))
    twin = gym.make(dos_envs.env_id(scenario))
    agent = VisibleRulesAgent()
    agent.reset()
    obs, info = original.reset(options={"case": case})
    obs_t, info_t = twin.reset(options={"case": case, "twin": True})
    compared, seen_then_hidden, was_seen = 0, 0, False
    for _ in range(400):
        truth = info["privileged"]
        hazard = truth.scene.actors.hazard
        present = bool(hazard.any())
        visible = bool(truth.visible[hazard].any())
        hidden = not visible if scenario in ("parked_cars", "left_turn") else not present
        if visible and was_seen is True and scenario in ("parked_cars", "left_turn") and seen_then_hidden:
            break  # it is in view again: from here the two members may differ
        if present and scenario in ("sudden_brake", "red_light_runner"):
            break  # the trucks brake for it: from here on the clue differs, also once it has left the world
        was_seen = was_seen or visible
        if hidden:
            _assert_same(obs, obs_t, f"step {compared} sensors")
            _assert_same(_perception_arrays(info), _perception_arrays(info_t), f"step {compared} perception")
            compared += 1
            seen_then_hidden += was_seen
        action = agent.act(obs, agent_info(info, privileged=False))
        obs, _, terminated, truncated, info = original.step(action)
        obs_t, _, _, _, info_t = twin.step(action)
        if terminated or truncated:
            break
    assert compared >= 10
    if scenario in ("parked_cars", "left_turn"):
        assert seen_then_hidden >= 10  # the hidden stretch after it was seen was compared
