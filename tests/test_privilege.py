"""Privilege is enforced by the runner: a non-privileged agent is handed nothing its sensors do not show.

An agent that records everything it is handed drives the sample case of each scenario through the real
path (`rollout`, and the benchmark's `EpisodeRunner` for a third-party `module:Class` agent); the env's own
ground truth at the same steps comes from rollout's `on_step` callback, which the agent never sees."""
from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import dos_envs
from dos_envs.agent import PERCEPTION_KEY, PRIVILEGED_KEY, PUBLIC_INFO_KEYS
from dos_envs.benchmark.agents import resolve_agent
from dos_envs.benchmark.episode import EpisodeRunner
from dos_envs.benchmark.records import AgentIdentity, Episode, RecordStore
from dos_envs.contract import MEASUREMENT_KEYS
from dos_envs.rollout import Step, rollout
from dos_envs.simulation.scene import Actors, ActorKind, LightState, Scene
from dos_envs.views import PerceptionView, PrivilegedView
from experts.baselines import VisibleRulesAgent

SAMPLE_CASE = 5


class Recorder(VisibleRulesAgent):
    """Drives by the `visible` rules (sensors off, as the baselines run) and keeps all it is handed."""

    def reset(self) -> None:
        super().reset()
        self.handed: list[tuple[dict[str, Any], dict[str, Any]]] = []

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        self.handed.append((obs, info))
        return super().act(obs, info)


class PrivilegedRecorder(Recorder):
    """The same, declaring `privileged = True`: it plans on the ground truth like the expert."""

    privileged = True


def actors_in(view: PerceptionView) -> list[Actors]:
    """Every actor table reachable from the view's fields; any other field must be a plain measurement."""
    found = []
    for f in dataclasses.fields(view):
        value = getattr(view, f.name)
        if isinstance(value, Scene):
            found.append(value.actors)
        else:
            assert not callable(value) and not isinstance(value, (PrivilegedView, Actors, dict)), f.name
    return found


def drive(env_id: str) -> tuple[list[tuple[dict, dict]], list[PrivilegedView]]:
    """(what the agent was handed, the env's privileged view) at every step of the sample case."""
    agent = Recorder()
    env = gym.make(env_id, config=agent.env_config)
    truth: list[PrivilegedView] = []

    def keep(step: Step) -> None:
        truth.append(step.info[PRIVILEGED_KEY])

    result = rollout(env, agent, case=SAMPLE_CASE, on_step=keep)
    env.close()
    assert result.ended and len(agent.handed) == len(truth) == result.steps
    return agent.handed, truth


@pytest.mark.parametrize("env_id", dos_envs.ENV_IDS)
def test_a_non_privileged_agent_never_sees_what_is_hidden(env_id):
    handed, truth = drive(env_id)
    hidden_steps = lights_read = 0
    for (obs, info), p in zip(handed, truth):
        assert set(obs) == set(MEASUREMENT_KEYS)  # sensors off: the measurements only
        assert np.allclose(obs["ego_pose"][:2], p.scene.ego_position, atol=1e-3)  # GNSS
        assert np.isclose(np.exp(1j * obs["ego_pose"][2]), np.exp(1j * p.scene.ego_heading), atol=1e-5)  # compass (wrapped)
        assert PRIVILEGED_KEY not in info and set(info) <= {*PUBLIC_INFO_KEYS, PERCEPTION_KEY}
        view = info[PERCEPTION_KEY]
        assert isinstance(view, PerceptionView)
        seen_now = set(p.scene.actors.id[p.visible].tolist())
        hidden_now = set(p.scene.actors.id[~p.visible].tolist())
        hidden_steps += bool(hidden_now)
        for actors in actors_in(view):
            assert set(actors.id.tolist()) <= seen_now and not set(actors.id.tolist()) & hidden_now
            assert not actors.hazard.any() and not actors.parked.any()
        light_visible = p.light_id is not None and p.light_id in seen_now
        if not light_visible:
            assert view.light_state == LightState.NONE
        else:
            assert view.light_state == p.light_state
            lights_read += view.light_state != LightState.NONE
        assert (view.ego_speed, view.route_s, view.stop_line_distance) == (p.ego_speed, p.route_s,
                                                                           p.stop_line_distance)
    assert hidden_steps > 0, "nothing was ever hidden: the test would prove nothing"
    if env_id in ("dos/LeftTurn-v0", "dos/RedLightRunner-v0"):  # signalised junctions: the light was read
        assert lights_read > 0


def run_third_party(tmp_path, class_name: str) -> list[tuple[dict, dict]]:
    """Resolve `test_privilege:<class_name>` as `--agent` would and run one episode with the benchmark's runner."""
    name = f"{__name__}:{class_name}"
    recipe = resolve_agent(name)
    identity = AgentIdentity.of(name, {}, recipe)
    runner = EpisodeRunner(recipe, identity, RecordStore(tmp_path))
    try:
        record = runner.run(Episode("parked_cars", "dos/ParkedCars-v0", SAMPLE_CASE, 0, 0))
    finally:
        runner.close()
    assert record["error"] is None, record["error"]
    return runner.agent.handed


def test_a_third_party_agent_gets_the_perception_view_unless_it_declares_privilege(tmp_path):
    plain = run_third_party(tmp_path / "plain", "Recorder")
    assert all(PRIVILEGED_KEY not in info and isinstance(info[PERCEPTION_KEY], PerceptionView)
               for _, info in plain)
    privileged = run_third_party(tmp_path / "privileged", "PrivilegedRecorder")
    assert all(PERCEPTION_KEY not in info and isinstance(info[PRIVILEGED_KEY], PrivilegedView)
               for _, info in privileged)
    # the privileged view holds the hidden actors and the scenario's flags, which the perception view lacks
    assert any((~info[PRIVILEGED_KEY].visible).any() for _, info in privileged)
    assert any(info[PRIVILEGED_KEY].scene.actors.hazard.any() for _, info in privileged)


def test_the_env_info_has_no_top_level_light_state():
    env = gym.make("dos/RedLightRunner-v0", config={"sensors": {"enabled": False}})
    _, info = env.reset(options={"case": SAMPLE_CASE})
    _, _, _, _, info_step = env.step(np.zeros(2, np.float32))
    env.close()
    for i in (info, info_step):
        assert "light_state" not in i and isinstance(i[PRIVILEGED_KEY], PrivilegedView)
        assert i[PRIVILEGED_KEY]["light_state"] == i[PRIVILEGED_KEY].light_state  # mapping-style access kept
    assert any(k == ActorKind.TRAFFIC_LIGHT for k in info[PRIVILEGED_KEY].scene.actors.kind)
