"""Turning an `--agent` name into an `Agent`: the registry of named agents, `module:Class` paths and
stable-baselines3 model files (`sb3:model.zip`, `sb3:PPO:model.zip`).

The runner resolves the agent class in the main process (to fail fast on bad names or keyword arguments, and
to read the class attributes `privileged` and `env_config`) and builds the instance in each worker process.
"""
from __future__ import annotations

import importlib
import inspect
import json
import zipfile
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from dos_envs.agent import Agent
from dos_envs.plumbing.files import file_sha256

# dos-rl's shipped model, package data of rl_agent (pyproject's package-data), found in an installed wheel too
SHIPPED_PPO = files("rl_agent") / "weights" / "ppo_kinematics.zip"

# name -> "module:Class", or ("module:Class", default keyword arguments); modules are imported only when
# their agent is asked for. The probes are `visible` plus one trick each (experts.probes).
AGENTS: dict[str, str | tuple[str, dict[str, Any]]] = {
    "expert": "experts.expert:PrivilegedExpert",
    "constant-speed": "experts.baselines:ConstantSpeedAgent",
    "visible": "experts.baselines:VisibleRulesAgent",
    "tracking": "experts.baselines:TrackingAgent",
    "social": "experts.baselines:SocialAgent",
    "tracking+social": "experts.baselines:TrackingSocialAgent",
    "reasonnet": "reasonnet_agent.agent:ReasonNetAgent",
    "reasonnet-memory-wipe": "reasonnet_agent.agent:MemoryWipedReasonNetAgent",
    "probe-cap-4": ("experts.probes:CappedSpeedProbe", {"cap": 4.0}),
    "probe-cap-6": ("experts.probes:CappedSpeedProbe", {"cap": 6.0}),
    "probe-cap-8": ("experts.probes:CappedSpeedProbe", {"cap": 8.0}),
    "probe-slow-near-occluders": "experts.probes:SlowNearOccludersProbe",
    "probe-hard-launch": "experts.probes:HardLaunchProbe",
    "probe-wait-at-lines": "experts.probes:WaitAtLinesProbe",
    "probe-wait-after-green": "experts.probes:WaitAfterGreenProbe",
    "probe-blind-launch": "experts.probes:BlindLaunchProbe",
    "probe-slow-at-vans": ("experts.probes:SlowNearOccludersProbe", {"slow": 3.5, "line": 0.0, "standing": True}),
    "probe-slow-beside-trucks": ("experts.probes:SlowNearOccludersProbe",
                                 {"slow": 6.0, "line": 0.0, "min_length": 8.0, "standing": False}),
    "probe-creep-past-trucks": "experts.probes:CreepPastStandingTrucksProbe",
    "probe-limiter-speed": "experts.probes:FastCruiseProbe",
    "probe-lawful-top-speed": ("experts.probes:FastCruiseProbe", {"limit_factor": 1.08}),
    "ppo-kinematics": ("dos_envs.benchmark.agents:SB3Agent", {"path": str(SHIPPED_PPO), "algorithm": "PPO"}),
}

SB3_PREFIX = "sb3:"

# A key only one algorithm saves in its zip's `data`, checked in this order (PPO also saves A2C's keys;
# DDPG saves TD3's keys and loads and predicts as a TD3).
SB3_ALGORITHM_MARKERS: tuple[tuple[str, str], ...] = (
    ("clip_range", "PPO"),
    ("target_entropy", "SAC"),
    ("policy_delay", "TD3"),
    ("exploration_fraction", "DQN"),
    ("gae_lambda", "A2C"),
)


class AgentError(ValueError):
    """An `--agent` name or its keyword arguments that cannot make an agent."""


@dataclass(frozen=True)
class AgentRecipe:
    """What a worker needs to build the agent: its class and the keyword arguments to call it with."""

    cls: type[Agent]
    kwargs: dict[str, Any]

    def build(self) -> Agent:
        return self.cls(**self.kwargs)

    @property
    def env_config(self) -> dict[str, Any]:
        """The agent's env config: `env_config_for(**kwargs)` where the class defines it (it depends on the
        arguments, e.g. a checkpoint's sensors), else the class attribute `env_config`."""
        hook = getattr(self.cls, "env_config_for", None)
        return hook(**self.kwargs) if hook is not None else self.cls.env_config

    @property
    def artifacts(self) -> dict[str, str]:
        """The SHA-256 of each file the agent loads (`artifacts_for(**kwargs)` where the class defines it, e.g. a
        checkpoint), by its path as given."""
        hook = getattr(self.cls, "artifacts_for", None)
        paths = hook(**self.kwargs) if hook is not None else []
        digests = {}
        for path in map(str, paths):
            try:
                digests[path] = file_sha256(path)
            except OSError as err:
                raise AgentError(f"cannot read {self.cls.__name__}'s file {path!r}: {err}") from err
        return digests


def resolve_agent(name: str, kwargs: dict[str, Any] | None = None) -> AgentRecipe:
    """The recipe for the agent `name` (registered name, `module:Class` or `sb3:[ALGO:]path.zip`).

    Raises `AgentError` naming the registered agents when `name` is unknown, and when `kwargs` do not fit
    the agent's constructor.
    """
    kwargs = dict(kwargs or {})
    if name.startswith(SB3_PREFIX):
        algorithm, path = _parse_sb3_name(name.removeprefix(SB3_PREFIX))
        cls: type[Agent] = SB3Agent
        kwargs = {"path": path, "algorithm": algorithm, **kwargs}
    elif name in AGENTS:
        path, defaults = (AGENTS[name], {}) if isinstance(AGENTS[name], str) else AGENTS[name]
        cls = _import_class(path)
        kwargs = {**defaults, **kwargs}
    elif ":" in name:
        cls = _import_class(name)
    else:
        raise AgentError(
            f"unknown agent {name!r}; registered agents: {', '.join(sorted(AGENTS))}, "
            f"or a 'module:Class' path, or '{SB3_PREFIX}[ALGO:]model.zip'"
        )
    if not (isinstance(cls, type) and issubclass(cls, Agent)):
        raise AgentError(f"agent {name!r} resolves to {cls!r}, which is not a subclass of dos_envs.agent.Agent")
    try:
        inspect.signature(cls).bind(**kwargs)
    except TypeError as err:
        raise AgentError(f"agent {name!r} does not accept the keyword arguments {kwargs}: {err}") from None
    return AgentRecipe(cls, kwargs)


def _import_class(path: str) -> type:
    module_name, _, class_name = path.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise AgentError(f"cannot load agent class {path!r}: {type(err).__name__}: {err}") from err


def _parse_sb3_name(rest: str) -> tuple[str, str]:
    """`ALGO:path.zip` or `path.zip` -> (algorithm, path); the algorithm is read from the zip when not given."""
    algorithm, sep, path = rest.partition(":")
    algorithm_named = bool(sep) and algorithm.isidentifier()
    if not algorithm_named:
        path = rest
    if not Path(path).is_file():
        raise AgentError(f"stable-baselines3 model file {path!r} does not exist")
    if not algorithm_named:
        return detect_sb3_algorithm(path), path
    import stable_baselines3

    if not hasattr(stable_baselines3, algorithm):
        raise AgentError(f"stable-baselines3 has no algorithm {algorithm!r} (e.g. PPO, A2C, SAC, TD3, DQN)")
    return algorithm, path


def detect_sb3_algorithm(path: str | Path) -> str:
    """The stable-baselines3 algorithm class name that saved the model zip at `path`."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        raise AgentError(f"cannot read a stable-baselines3 model from {str(path)!r}: {err}") from err
    for key, algorithm in SB3_ALGORITHM_MARKERS:
        if key in data:
            return algorithm
    raise AgentError(
        f"cannot tell which algorithm saved {str(path)!r}; name it: {SB3_PREFIX}ALGO:{path} "
        f"(one of {', '.join(a for _, a in SB3_ALGORITHM_MARKERS)})"
    )


class SB3Agent(Agent):
    """A stable-baselines3 model acting deterministically on the observation. The env config it observes
    with (its observation type and sensors) comes from the `model.json` that `dos-rl` writes beside
    `model.zip`; a model without one observes the default env.

    Load only model files you trust: stable-baselines3 keeps a model's spaces, schedules and policy class
    cloudpickled in the zip's `data` and unpickles them in `load`, which can run code (it reads the weights,
    `policy.pth`, with weights_only=True). The shipped `ppo-kinematics` model is this project's own."""

    def __init__(self, path: str, algorithm: str, device: str = "cpu") -> None:
        import stable_baselines3  # imported here: torch is slow to import and only this agent needs it

        self.model = getattr(stable_baselines3, algorithm).load(path, device=device)
        space = self.model.observation_space
        # The env may observe more sensors than the model was trained on; a Dict policy rejects extra keys.
        self.obs_keys: tuple[str, ...] | None = tuple(space.spaces) if hasattr(space, "spaces") else None

    @classmethod
    def artifacts_for(cls, path: str, **_: Any) -> list[str]:
        return [path]

    @classmethod
    def env_config_for(cls, path: str, **_: Any) -> dict[str, Any]:
        """The env config recorded beside the model (`<model>.json`, key "env_config"), else {}."""
        sidecar = Path(path).with_suffix(".json")
        if not sidecar.is_file():
            return {}
        try:
            return dict(json.loads(sidecar.read_text())["env_config"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise AgentError(f"cannot read the env config of {path!r} from {str(sidecar)!r}: {err}") from err

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        model_obs = {key: obs[key] for key in self.obs_keys} if self.obs_keys is not None else obs
        action, _ = self.model.predict(model_obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)
