"""DOS for reinforcement learning: observation types, the reward, vector envs, `dos-rl` and its agent."""
from __future__ import annotations

import dataclasses
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from dos_envs import ENV_IDS
from dos_envs.agent import agent_info
from dos_envs.benchmark.agents import resolve_agent
from dos_envs.labels import OBJECT_KINDS
from dos_envs.observations import ACTOR_FEATURES, OBSERVATION_TYPES
from dos_envs.scoring.rewards import TERMS
from experts.expert import PrivilegedExpert

COMPACT = ("kinematics", "bev")


def config(obs_type: str, **extra) -> dict:
    return {"observation": {"type": obs_type}, "sensors": {"enabled": False}, **extra}


def assert_same_obs(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


@pytest.mark.parametrize("obs_type", OBSERVATION_TYPES)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_observation_type_passes_gymnasium_and_sb3_checks(env_id, obs_type):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make(env_id, config=config(obs_type)).unwrapped)
        sb3_check_env(gym.make(env_id, config=config(obs_type)).unwrapped, warn=True)
    # SB3 only advises flattening the kinematics' (K, F) rows (as it does for highway-env's); its
    # MultiInputPolicy flattens them itself
    advice = "Your observation actors has an unconventional shape"
    assert [str(w.message) for w in caught if not str(w.message).startswith(advice)] == []


def test_unknown_observation_type_is_refused_naming_the_types():
    with pytest.raises(ValueError, match=r"'observation.type' must be one of 'sensors', 'kinematics', 'bev'"):
        gym.make("dos/ParkedCars-v0", config={"observation": {"type": "lidar"}})


def test_compact_types_render_no_image():
    env = gym.make("dos/ParkedCars-v0", config={"observation": {"type": "kinematics"}}).unwrapped  # sensors on
    rendered = []
    env.sensors.observe_with_visibility = lambda *a: rendered.append(1)
    env.reset(options={"case": 0})
    env.step(np.zeros(2))
    assert rendered == [] and set(env.observation_space.spaces) == {"ego", "actors"}


def without(truth, ids, sensors):
    """The twin of `truth` with actors `ids` removed, its visibility cast again on the twin scene."""
    keep = ~np.isin(truth.scene.actors.id, ids)
    scene = dataclasses.replace(truth.scene, actors=truth.scene.actors.subset(keep))
    return dataclasses.replace(truth, scene=scene, visibility=lambda: sensors.visible(scene))


@pytest.mark.parametrize("obs_type", COMPACT)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_hidden_actor_leaves_no_trace_in_compact_observations(env_id, obs_type):
    """Removing an actor the sensors do not see gives the same observation; removing a seen one does not."""
    env = gym.make(env_id, config=config(obs_type)).unwrapped
    expert = PrivilegedExpert()
    expert.reset()
    obs, info = env.reset(options={"case": 5})
    hidden_tested = seen_tested = 0
    for _ in range(400):
        truth = info["privileged"]
        actors = truth.scene.actors
        x, y = truth.scene.to_ego_frame(actors.position).T
        near = (x > -18.0) & (x < 28.0) & (np.abs(y) < 23.0)  # well inside the BEV grid and the actor range
        objects = np.isin(actors.kind, OBJECT_KINDS) & near
        for flags, must_match in ((objects & ~truth.visible, True), (objects & truth.visible, False)):
            if flags.any():
                twin = env.observer.observe(without(truth, actors.id[flags][:1], env.sensors), env.roadmap, {})
                same = all(np.array_equal(obs[k], twin[k]) for k in obs)
                assert same == must_match, (env.episode.world.time, actors.id[flags][:1])
                hidden_tested += must_match
                seen_tested += not must_match
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        if terminated or truncated:
            break
    assert hidden_tested > 0 and seen_tested > 0, "nothing was hidden (or seen) near the ego: the test proved nothing"


def test_kinematics_rows_are_the_nearest_seen_actors_nearest_first():
    env = gym.make("dos/ParkedCars-v0", config=config("kinematics", observation={"type": "kinematics", "actors": 3})).unwrapped
    obs, info = env.reset(options={"case": 5})
    rows = obs["actors"]
    assert rows.shape == (3, ACTOR_FEATURES)
    present = rows[:, 0] > 0
    distance = np.hypot(rows[present, 4], rows[present, 5])
    assert present.any() and np.all(np.diff(distance) >= 0)


@pytest.mark.parametrize("agent", ["expert", "constant-speed"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_terms_sum_to_the_reward_and_infractions_cost(env_id, agent):
    env = gym.make(env_id, config=config("sensors"))
    policy = resolve_agent(agent).build()
    policy.reset()
    obs, info = env.reset(options={"case": 5})
    infractions = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs, agent_info(info, policy.privileged)))
        terms = info["reward_terms"]
        assert set(terms) == set(TERMS) and all(isinstance(v, float) for v in terms.values())
        assert sum(terms.values()) == pytest.approx(reward, abs=1e-9)
        new = [name for name in ("collision_pedestrian", "collision_vehicle", "red_light") if terms[name] < 0]
        infractions += len(new)
        if terminated or truncated:
            break
    counted = sum(info["metrics"][k] for k in ("collisions_pedestrian", "collisions_vehicle", "red_light"))
    assert infractions == counted  # every counted infraction was paid for on its step, and only those
    assert (counted == 0) == (agent == "expert")


def test_speed_term_pays_the_desired_pace_and_nothing_for_waiting_without_a_reason():
    from dos_envs.scoring.rewards import Reward

    assert Reward.speed_term(9.0, 9.0) == 1.0
    assert Reward.speed_term(0.0, 9.0) == 0.0 == Reward.speed_term(0.0, 4.0)  # however slow the wanted pace
    assert Reward.speed_term(0.0, 0.0) == 1.0  # standing at a red line is right
    assert Reward.speed_term(18.0, 4.0) == -1.0  # far too fast: clipped


def test_reward_weights_are_checked_and_zero_turns_a_term_off():
    with pytest.raises(ValueError, match="unknown config key 'reward.speeed'"):
        gym.make("dos/ParkedCars-v0", config=config("sensors", reward={"speeed": 1.0}))
    env = gym.make("dos/ParkedCars-v0", config=config("sensors", reward={name: 0.0 for name in TERMS}))
    env.reset(options={"case": 0})
    _, reward, *_ , info = env.step(np.array([1.0, 0.0]))
    assert reward == 0.0 and set(info["reward_terms"].values()) == {0.0}


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("obs_type", OBSERVATION_TYPES)
def test_vector_envs_start_as_single_envs_do(obs_type, mode):
    """Seeds (procedural variants) and cases reset every sub-env as they reset a single env."""
    vec = gym.make_vec("dos/SuddenBrake-v0", num_envs=2, vectorization_mode=mode, config=config(obs_type))
    single = gym.make("dos/SuddenBrake-v0", config=config(obs_type))
    try:
        for kwargs in ({"seed": [11, 12]}, {"options": {"case": 7}}):
            batch, _ = vec.reset(**kwargs)
            for i in range(2):
                one, _ = single.reset(seed=kwargs["seed"][i]) if "seed" in kwargs else single.reset(**kwargs)
                assert_same_obs({k: np.asarray(v)[i] for k, v in batch.items()}, one)
        batch, rewards, *_ = vec.step(np.zeros((2, 2), np.float32))
        assert rewards.shape == (2,)
    finally:
        vec.close()


@pytest.mark.parametrize("obs_type", OBSERVATION_TYPES)
def test_sb3_subproc_vec_env_runs_every_type(obs_type):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([lambda: gym.make("dos/LeftTurn-v0", config=config(obs_type))] * 2)
    try:
        vec.seed(3)
        obs = vec.reset()
        for _ in range(3):
            obs, rewards, dones, infos = vec.step(np.zeros((2, 2), np.float32))
        assert set(obs) == set(vec.observation_space.spaces) and "reward_terms" in infos[0]
        assert infos[0]["privileged"].visible.dtype == bool  # the view crossed the pipe with its flags
    finally:
        vec.close()


def test_dos_rl_trains_saves_resumes_and_its_model_drives_in_dos_bench(tmp_path):
    from rl_agent.train import main

    out = tmp_path / "run"
    common = ["--vec", "dummy", "--envs", "1", "--n-steps", "64", "--batch-size", "32", "--net", "16",
              "--checkpoint-every", "64", "--out", str(out), "--scenarios", "ParkedCars"]
    assert main(["--timesteps", "128", "--eval-workers", "0", *common]) == 0
    assert (out / "checkpoints" / "model_128_steps.zip").is_file() and (out / "learning_curve.csv").is_file()
    # resumes at 128, then keeps the best checkpoint on the train cases and benchmarks it
    assert main(["--timesteps", "192", "--eval-workers", "1", *common]) == 0
    record = json.loads((out / "model.json").read_text())
    assert record["trained_timesteps"] == 192 and record["env_config"]["observation"] == {"type": "kinematics"}
    assert "collision_terminates" not in record["env_config"]  # the benchmark's rules are not the training's
    assert set(record["train_cases_ds"]) == {"last", "model_192_steps", "model_128_steps", "model_64_steps"}
    assert record["chosen"] == max(record["train_cases_ds"], key=record["train_cases_ds"].get)
    assert list((out / "bench").iterdir())  # the chosen model's eval-split run
    recipe = resolve_agent(f"sb3:{out / 'model.zip'}")
    assert recipe.env_config == record["env_config"]
    drive(recipe, "dos/ParkedCars-v0")


def test_the_shipped_ppo_model_is_registered_and_declares_its_observation():
    recipe = resolve_agent("ppo-kinematics")
    assert recipe.env_config == {"observation": {"type": "kinematics"}, "sensors": {"enabled": False}}
    drive(recipe, "dos/LeftTurn-v0")


def drive(recipe, env_id: str, steps: int = 10) -> None:
    """A few steps of the recipe's agent from an empty info, in the env config it declares: valid actions."""
    env = gym.make(env_id, config=recipe.env_config)
    agent = recipe.build()
    obs, _ = env.reset(options={"case": 5})
    for _ in range(steps):
        action = agent.act(obs, {})
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
