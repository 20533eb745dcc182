"""SHA-256 of whole expert episodes, to show that a refactoring changed no trajectory, event or reward.

    python diagnostics/trace_hashes.py                        # cases 5 and 14 of every scenario, both members; town route 3
    python diagnostics/trace_hashes.py --cases 5 6 7 --town-routes 0 3

Each episode is driven the way `dos-bench` drives it: the `expert` agent's recipe and env config, the global
RNGs seeded with the repeat's seed, and `dos_envs.rollout.rollout`. A wrapper between the env and the rollout
hashes everything the env hands out: the reset's and every step's observation, reward, termination flags and
info, with the privileged view's scene (ego and every actor, hidden ones included) and measurements, the
infraction events, the reward terms and the final metrics. Floats are hashed by their bits, so one
last-bit difference anywhere changes the episode's hash. Run it before and after a change: the printed
lines must be identical. It prints one line per episode and the hash of all of them.
"""
from __future__ import annotations

import dataclasses
import hashlib
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import dos_envs  # noqa: E402
from dos_envs.benchmark.agents import resolve_agent  # noqa: E402
from dos_envs.benchmark.episode import _seed_global_rngs  # noqa: E402
from dos_envs.plumbing.cli import option, parse_args  # noqa: E402
from dos_envs.rollout import rollout  # noqa: E402


def feed(h: "hashlib._Hash", value: Any) -> None:
    """Add `value` to `h` unambiguously: each item tagged by its type, arrays by dtype, shape and bytes,
    floats by their bits. The route (a `Path`) is hashed by its points; callables (the view's lazy ray cast)
    are skipped, since they are not state."""
    if isinstance(value, np.ndarray):
        h.update(f"a{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (float, np.floating)):
        h.update(b"f" + float(value).hex().encode())
    elif isinstance(value, (bool, int, str, type(None), np.integer, np.bool_)):
        h.update(f"{type(value).__name__}:{value!r};".encode())
    elif isinstance(value, dict):
        h.update(f"d{len(value)}".encode())
        for key in sorted(value, key=str):
            feed(h, str(key))
            feed(h, value[key])
    elif isinstance(value, (list, tuple)):
        h.update(f"l{len(value)}".encode())
        for item in value:
            feed(h, item)
    elif dataclasses.is_dataclass(value):
        h.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            if not callable(getattr(value, f.name)):
                feed(h, f.name)
                feed(h, getattr(value, f.name))
    elif hasattr(value, "points"):  # dos_envs.simulation.path.Path
        feed(h, np.asarray(value.points))
    else:
        raise TypeError(f"cannot hash a {type(value).__name__}")


class TraceHash(gym.Wrapper):
    """Hashes everything the env returns from `reset` and `step`, in order."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.hash = hashlib.sha256()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        feed(self.hash, ("reset", obs, info))
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        feed(self.hash, ("step", np.asarray(action), *out))
        return out


@dataclasses.dataclass
class Args:
    """SHA-256 of whole expert episodes, to show that a refactoring changed no trajectory, event or reward."""

    cases: list[int] = option(help="fixed cases of each DOS scenario", default_factory=lambda: [5, 14])
    town_routes: list[int] = option(help="DOS-Town routes", default_factory=lambda: [3])
    agent: str = option("expert", "the registered agent that drives")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv, description=__doc__)
    recipe = resolve_agent(args.agent)
    agent = recipe.build()
    episodes = [(s, case, member) for s in dos_envs.SCENARIOS for case in args.cases for member in ("hazard", "twin")]
    episodes += [(dos_envs.TOWN, route, "route") for route in args.town_routes]
    total = hashlib.sha256()
    for scenario, case, member in episodes:
        env = TraceHash(gym.make(dos_envs.env_id(scenario), config=recipe.env_config))
        _seed_global_rngs(0)  # the benchmark's repeat 0
        result = rollout(env, agent, case=case, twin=member == "twin")
        digest = env.hash.hexdigest()
        total.update(digest.encode())
        print(f"{scenario:16} {case:2} {member:6} {result.steps:5} steps  {digest}", flush=True)
        env.close()
    print(f"all {len(episodes)} episodes: {total.hexdigest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
