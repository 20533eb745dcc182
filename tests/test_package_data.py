"""The model configs and the shipped models are package data, read through `importlib.resources` from the
packages that own them, so that an installed wheel has them (`.ci/run` installs one and drives with it from
outside the repository)."""
from importlib.resources import files
from pathlib import Path


def test_the_model_configs_and_shipped_models_are_read_from_their_packages():
    from dos_envs.benchmark.agents import SHIPPED_PPO
    from reasonnet_agent import config_names
    from reasonnet_agent.agent import DEFAULT_CHECKPOINT

    # test_model_shapes parametrizes over config_names(): an empty list would make its tests vanish, not fail
    assert config_names() == ["cpu", "paper", "small", "tiny"]
    checkpoint = Path(DEFAULT_CHECKPOINT)
    assert checkpoint == files("reasonnet_agent") / "weights" / "cpu.pt" and checkpoint.is_file()
    assert SHIPPED_PPO == files("rl_agent") / "weights" / "ppo_kinematics.zip" and SHIPPED_PPO.is_file()
    assert SHIPPED_PPO.with_suffix(".json").is_file()  # the env config the model observes with
