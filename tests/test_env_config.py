"""The env config schema and the env's refusals: bad values fail at construction naming key, value and range;
bad reset options, numpy cases and stepping after the end of an episode."""
from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

from dos_envs import scenario_name
from dos_envs.contract import MEASUREMENT_KEYS
from dos_envs.envs.base import ENV_SCHEMA, resolve_env_config
from dos_envs.plumbing.schema import Flag, Number, Section

OFF = {"sensors": {"enabled": False}}


def make(config: dict | None = None) -> gym.Env:
    return gym.make("dos_envs:dos/ParkedCars-v0", config=config)


@pytest.mark.parametrize("config, key, allowed", [
    ({"max_acceleration": math.nan}, "max_acceleration", "(0.0, 50.0]"),
    ({"timeout_factor": math.nan}, "timeout_factor", "(0.0, 100.0]"),
    ({"timeout_factor": -1}, "timeout_factor", "(0.0, 100.0]"),
    ({"blocked_time": 0}, "blocked_time", "(0.0, 3600.0]"),
    ({"max_route_deviation": -1}, "max_route_deviation", "(0.0, 1000.0]"),
    ({"max_speed": -5}, "max_speed", "(0.0, 50.0]"),
    ({"max_speed": math.inf}, "max_speed", "(0.0, 50.0]"),
    ({"max_speed": 10**400}, "max_speed", "(0.0, 50.0]"),
    ({"render": {"size": -5}}, "render.size", "[16, 4096]"),
    ({"render": {"size": 0}}, "render.size", "[16, 4096]"),
    ({"simulation_frequency": 20.0}, "simulation_frequency", "an integer in [1, 1000]"),
    ({"policy_frequency": "10"}, "policy_frequency", "an integer in [1, 1000]"),
    ({"max_steering": "abc"}, "max_steering", "(0.0, 1.5]"),
    ({"collision_terminates": "no"}, "collision_terminates", "boolean"),
    ({"collision_terminates": 1}, "collision_terminates", "boolean"),
    ({"sensors": {"enabled": "false"}}, "sensors.enabled", "boolean"),
    ({"sensors": {"lidar": {"enabled": "false"}}}, "sensors.lidar.enabled", "boolean"),
    ({"sensors": "abc"}, "sensors", "a dict"),
    ({"sensors": {"front": {"width": 2.5}}}, "sensors.front.width", "an integer"),
    ({"sensors": {"front": {"mount": [1.0, True, 1.0]}}}, "sensors.front.mount.y", "[-10.0, 10.0]"),
])
def test_bad_value_is_refused_naming_key_value_and_range(config, key, allowed):
    with pytest.raises(ValueError) as error:
        make({**OFF, **config} if "sensors" not in config else config)
    message = str(error.value)
    value = config
    for part in key.split("."):
        value = value[part] if isinstance(value, dict) else value
    assert f"'{key}'" in message and allowed in message, message
    assert repr(value if not isinstance(value, list) else value[1]) in message, message


def test_config_that_is_not_a_dict_is_refused():
    with pytest.raises(ValueError, match="config must be a dict, got 'abc'"):
        make("abc")


def test_sensors_enabled_true_is_the_default_rig():
    on = make({"sensors": {"enabled": True}})
    assert set(on.observation_space.spaces) == set(make().observation_space.spaces)
    assert "front" in on.observation_space.spaces


def test_sensors_master_switch_off_keeps_a_sensor_enabled_explicitly():
    env = make({"sensors": {"enabled": False, "lidar": {"enabled": True}}})
    assert set(env.observation_space.spaces) == {"lidar", "lidar_mask", *MEASUREMENT_KEYS}


def test_resolved_config_is_plain_python_and_json_serialisable():
    config = resolve_env_config({"max_speed": np.float32(12.0), "policy_frequency": np.int64(5),
                                 "collision_terminates": np.bool_(True), **OFF})
    assert type(config["max_speed"]) is float and type(config["policy_frequency"]) is int
    assert config["collision_terminates"] is True
    json.dumps(config)


def test_defaults_pass_their_own_schema():
    assert resolve_env_config(None) == resolve_env_config(ENV_SCHEMA.defaults())


def test_schema_primitives():
    section = Section({"n": Number(1.0, 0.0, 2.0, open_high=True), "b": Flag(False)})
    assert section.resolve({"n": 0}) == {"n": 0.0, "b": False}
    with pytest.raises(ValueError, match=r"'n' must be a number in \[0.0, 2.0\), got 2"):
        section.resolve({"n": 2})
    with pytest.raises(ValueError, match="unknown config key 'x'; valid keys: n, b"):
        section.resolve({"x": 1})


# -- reset and step ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("options", ["case", 5, ["case", 5]])
def test_reset_options_that_are_not_a_dict_are_refused(options):
    with pytest.raises(ValueError, match="reset options must be a dict"):
        make(OFF).reset(options=options)


def test_numpy_case_is_stored_as_int():
    env = make(OFF)
    env.reset(options={"case": np.int64(5)})
    metrics = env.unwrapped.metrics()
    assert type(metrics["case"]) is int
    json.dumps(metrics)


def test_step_after_the_episode_ended_raises_until_reset():
    env = make({**OFF, "max_route_deviation": 0.5, "off_route_distance": 0.25})
    env.reset(options={"case": 5})
    for _ in range(200):
        *_, terminated, truncated, info = env.step(np.array([1.0, 1.0], np.float32))  # full lock: off the route
        if terminated or truncated:
            break
    assert terminated and info["metrics"]["termination"] == "off_route"
    with pytest.raises(RuntimeError, match=r"episode has ended \(off_route\); call reset\(\)"):
        env.step(np.zeros(2, np.float32))
    env.reset(options={"case": 5})
    env.step(np.zeros(2, np.float32))  # a new episode steps again


# -- scenario names as the CLIs take them ------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["parked_cars", "ParkedCars", "dos/ParkedCars-v0", "dos_envs:dos/ParkedCars-v0",
                                  "parkedcars"])
def test_scenario_name_accepts_env_ids_and_their_names(name):
    assert scenario_name(name) == "parked_cars"


def test_dashboard_refuses_an_unknown_scenario_naming_the_valid_ones(capsys):
    from dos_envs.tools.dashboard import main

    with pytest.raises(SystemExit):
        main(["--scenario", "Parked"])
    assert "unknown scenario 'Parked'; valid: parked_cars (dos/ParkedCars-v0)" in capsys.readouterr().err
