"""Running one episode inside a worker process and recording what came of it."""
from __future__ import annotations

import contextlib
import random
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from dos_envs.agent import Agent
from dos_envs.benchmark.agents import AgentRecipe
from dos_envs.benchmark.records import AgentIdentity, Episode, RecordStore, atomic_path, episode_record
from dos_envs.rollout import MAX_EPISODE_STEPS, Step, rollout

DEFAULT_POLICY_HZ = 10


class EpisodeTimeout(RuntimeError):
    """The episode ran past its wall-clock limit (`RunSpec.episode_timeout`, `--episode-timeout`)."""


def timeout_message(limit_s: float) -> str:
    return f"the episode exceeded its wall-clock limit of {limit_s:g} s (--episode-timeout)"


class EpisodeRunner:
    """Runs episodes for one worker: one agent for all of them, and one env kept while consecutive episodes
    share its scenario (and render mode). Every outcome, exceptions included, ends up as a record on disk."""

    def __init__(self, recipe: AgentRecipe, identity: AgentIdentity, store: RecordStore,
                 time_limit: float | None = None) -> None:
        self.recipe = recipe
        self.time_limit = time_limit
        self.identity = identity
        self.store = store
        self.agent: Agent | None = None
        self.env: gym.Env | None = None
        self.env_key: tuple[str, bool] | None = None

    def run(self, episode: Episode) -> dict[str, Any]:
        """Run `episode`, write its record and return it."""
        start = time.perf_counter()
        steps = 0
        try:
            with _alarm(self.time_limit):
                metrics, steps = self._drive(episode)
            error = None
        except Exception:
            metrics, error = None, traceback.format_exc()
            self._close_env()  # an env that raised may be left in any state: the next episode gets a fresh one
        record = episode_record(
            self.identity, episode, metrics=metrics, steps=steps, wall_time_s=time.perf_counter() - start, error=error
        )
        try:
            self.store.write(record, episode)
        except TypeError:  # metrics that are not JSON-serialisable break the env contract: record that instead
            record = {**record, "metrics": None, "error": traceback.format_exc()}
            self.store.write(record, episode)
        return record

    def close(self) -> None:
        self._close_env()

    def _drive(self, episode: Episode) -> tuple[dict[str, Any], int]:
        if self.agent is None:
            self.agent = self.recipe.build()
        env = self._env_for(episode)
        _seed_global_rngs(episode.seed)
        frames: list[np.ndarray] = []

        def film(step: Step) -> None:
            frames.append(env.render())

        # MAX_EPISODE_STEPS guards against an env that never ends its episode: it becomes an error record
        # instead of stalling the worker forever.
        result = rollout(env, self.agent, case=episode.case, seed=episode.seed, twin=episode.twin,
                         on_step=film if episode.video else None)
        if not result.ended:
            raise RuntimeError(f"the episode did not end within {MAX_EPISODE_STEPS} steps")
        info = result.info
        if "metrics" not in info:
            raise RuntimeError("the env ended the episode without info['metrics']")
        if episode.video:
            frames.append(env.render())  # the final state, after the last step
            config = getattr(env.unwrapped, "config", {})
            save_gif(frames, self.store.video_path(episode), fps=config.get("policy_frequency", DEFAULT_POLICY_HZ))
        return info["metrics"], result.steps

    def _env_for(self, episode: Episode) -> gym.Env:
        key = (episode.env_id, episode.video)
        if self.env_key != key:
            self._close_env()
            render_mode = "rgb_array" if episode.video else None
            self.env = gym.make(episode.env_id, config=self.identity.env_config, render_mode=render_mode)
            self.env_key = key
        assert self.env is not None
        return self.env

    def _close_env(self) -> None:
        if self.env is not None:
            # An env that just raised may raise again on close; the episode's error is already recorded.
            with contextlib.suppress(Exception):
                self.env.close()
        self.env, self.env_key = None, None


@contextlib.contextmanager
def _alarm(limit_s: float | None) -> Iterator[None]:
    """Raise EpisodeTimeout in the block once `limit_s` wall-clock seconds have passed (SIGALRM: it interrupts
    Python code and sleeps, so a hung agent's episode becomes an error record with the traceback of where it
    hung, and the worker goes on). Only the main thread can take signals; elsewhere, and for code that never
    returns to the interpreter, the local pool's parent kills the worker a little after the limit."""
    if limit_s is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum, frame):  # noqa: ARG001
        raise EpisodeTimeout(timeout_message(limit_s))

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _seed_global_rngs(seed: int) -> None:
    """Seed the global RNGs: the Agent interface passes no seed, so this is how a stochastic agent's draws
    follow the repeat's seed. Torch is seeded only if the agent already imported it (importing it is slow)."""
    random.seed(seed)
    np.random.seed(seed)
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)


def save_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """Save RGB uint8 frames as a looping GIF at `fps` frames per second."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    with atomic_path(path) as tmp:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
        )
