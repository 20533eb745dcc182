"""Running episodes in parallel: worker processes on this machine (backend "local", the default), or Ray
tasks on a local Ray instance or a cluster (backend "ray").

Local: a small hand-rolled pool instead of `multiprocessing.Pool` / `ProcessPoolExecutor`, for two reasons: each
worker gets one episode at a time, so a worker that dies (segfault, `os._exit`, out of memory) is charged to
exactly the episode it was running, and the run goes on with a fresh worker; and each worker is handed
episodes of the scenario its env already belongs to, so envs are reused instead of rebuilt.

Ray: each episode is one Ray task (through `dos_envs.plumbing.parallel.imap_unordered`) that builds the agent
and env, runs and records the episode with the same `EpisodeRunner` as a local worker, and closes them. A task
whose worker dies (`ray.exceptions.WorkerCrashedError`, out of memory, ...) is not retried: it is recorded as
an error of its episode, as a dead local worker is. Records are written where the task runs, so on a
multi-node cluster the output folder must be on a filesystem every node shares (with the same path).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess

from dos_envs.benchmark.agents import AgentRecipe
from dos_envs.benchmark.episode import EpisodeRunner, timeout_message
from dos_envs.benchmark.records import AgentIdentity, Episode, RecordStore, episode_record
from dos_envs.plumbing.parallel import BACKENDS, imap_unordered
from dos_envs.plumbing.process import die_with_parent

# spawn: a fresh interpreter per worker, safe with torch and threads, and the same on every OS.
START_METHOD = "spawn"
STARTED = "started"  # what a worker answers first when it receives an episode


def kill_grace_s(limit_s: float) -> float:
    """How long after an episode's wall-clock limit the parent kills a worker that has not answered (the
    worker's own alarm should have ended the episode at the limit; this catches hangs it cannot interrupt)."""
    return min(30.0, 1.0 + 0.1 * limit_s)


def _worker_main(conn: Connection, recipe: AgentRecipe, identity: AgentIdentity, store: RecordStore,
                 time_limit: float | None, parent_pid: int) -> None:
    """Worker loop: receive an Episode, run and record it, answer whether it errored; None means stop."""
    die_with_parent(parent_pid)
    runner = EpisodeRunner(recipe, identity, store, time_limit)
    try:
        while (episode := conn.recv()) is not None:
            conn.send(STARTED)  # the parent's clock for the episode starts now, not at the dispatch
            record = runner.run(episode)
            conn.send(record["error"] is not None)
    finally:
        runner.close()


class _Queue:
    """Pending episodes by scenario. A worker gets more of its env's scenario while any is left (its env is
    reused), else the scenario with most left (so workers spread over scenarios and finish together)."""

    def __init__(self, episodes: list[Episode]) -> None:
        self.by_scenario: dict[str, deque[Episode]] = {}
        for episode in episodes:
            self.by_scenario.setdefault(episode.scenario, deque()).append(episode)

    def __bool__(self) -> bool:
        return bool(self.by_scenario)

    def pop(self, preferred_scenario: str | None) -> Episode | None:
        if preferred_scenario in self.by_scenario:
            scenario = preferred_scenario
        else:
            scenario = max(self.by_scenario, key=lambda name: len(self.by_scenario[name]), default=None)
        if scenario is None:
            return None
        episode = self.by_scenario[scenario].popleft()
        if not self.by_scenario[scenario]:
            del self.by_scenario[scenario]
        return episode


@dataclass
class _Worker:
    process: BaseProcess
    conn: Connection
    episode: Episode | None = None  # the episode it is running, None once told to stop
    deadline: float = float("inf")  # time.monotonic() past which its episode is killed (set once it started)


def run_episodes(
    episodes: list[Episode],
    recipe: AgentRecipe,
    identity: AgentIdentity,
    store: RecordStore,
    workers: int,
    on_done: Callable[[Episode, bool], None],
    backend: str = "local",
    ray_address: str | None = None,
    time_limit: float | None = None,
) -> None:
    """Run every episode in up to `workers` processes (local) or as Ray tasks (ray: on `ray_address`, or on a
    new local instance with `workers` CPUs); call `on_done(episode, errored)` as each is recorded. An episode
    running past `time_limit` seconds (None: no limit) is recorded as an error naming the limit."""
    if backend == "ray":
        tasks = [(episode, recipe, identity, store, time_limit) for episode in episodes]
        _run_on_ray(tasks, workers, on_done, ray_address)
        return
    if backend != "local":
        raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")
    queue = _Queue(episodes)
    context = mp.get_context(START_METHOD)
    started: list[_Worker] = []
    busy: list[_Worker] = []

    def dispatch(worker: _Worker) -> None:
        """Send the worker its next episode, or None (stop) when none is left."""
        worker.episode = queue.pop(worker.episode.scenario if worker.episode else None)
        worker.conn.send(worker.episode)
        worker.deadline = float("inf")
        if worker.episode is not None:
            busy.append(worker)

    def launch() -> None:
        parent_conn, child_conn = context.Pipe()
        process = context.Process(
            target=_worker_main, args=(child_conn, recipe, identity, store, time_limit, os.getpid()),
            name="dos-bench-worker", daemon=True,
        )
        process.start()
        child_conn.close()  # so that the parent's end reads EOF when the worker dies
        started.append(worker := _Worker(process, parent_conn))
        dispatch(worker)

    try:
        for _ in range(min(workers, len(episodes))):
            launch()
        while busy:
            next_deadline = min(w.deadline for w in busy)
            timeout = None if next_deadline == float("inf") else max(0.0, next_deadline - time.monotonic())
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
            overdue = [w for w in busy if w.deadline <= time.monotonic() and not ready & {w.conn, w.process.sentinel}]
            for worker in overdue:  # hung past the limit where its own alarm could not stop it: kill it
                busy.remove(worker)
                worker.process.kill()
                worker.process.join()
                assert worker.episode is not None and time_limit is not None
                _record_error(identity, worker.episode, store,
                              f"{timeout_message(time_limit)}; its worker did not stop and was killed")
                on_done(worker.episode, True)
                if queue:
                    launch()
            for worker in [w for w in busy if w.conn in ready or w.process.sentinel in ready]:
                episode = worker.episode
                assert episode is not None
                try:
                    answer = worker.conn.recv()
                except (EOFError, ConnectionError):
                    busy.remove(worker)
                    _record_worker_death(worker, episode, identity, store)
                    on_done(episode, True)
                    if queue:
                        launch()
                    continue
                if answer == STARTED:
                    if time_limit is not None:
                        worker.deadline = time.monotonic() + time_limit + kill_grace_s(time_limit)
                    continue
                busy.remove(worker)
                on_done(episode, answer)
                dispatch(worker)
    finally:
        for worker in busy:  # only when interrupted: the others were told to stop
            worker.process.terminate()
        for worker in started:
            worker.process.join()


def _record_worker_death(worker: _Worker, episode: Episode, identity: AgentIdentity, store: RecordStore) -> None:
    worker.process.join()
    error = f"the worker process died (exit code {worker.process.exitcode}) while running {episode.name}"
    _record_error(identity, episode, store, error)


def _record_error(identity: AgentIdentity, episode: Episode, store: RecordStore, error: str) -> None:
    store.write(episode_record(identity, episode, metrics=None, steps=0, wall_time_s=0.0, error=error), episode)


_RayTask = tuple[Episode, AgentRecipe, AgentIdentity, RecordStore, "float | None"]


def _ray_episode(task: _RayTask) -> tuple[Episode, bool]:
    """One Ray task: run and record one episode with its own agent and env; answer whether it errored."""
    episode, recipe, identity, store, time_limit = task
    runner = EpisodeRunner(recipe, identity, store, time_limit)
    try:
        return episode, runner.run(episode)["error"] is not None
    finally:
        runner.close()


def _ray_task_failed(task: _RayTask, exc: Exception) -> tuple[Episode, bool]:
    """A task that did not come back (its worker died, or recording raised): an error of its episode."""
    episode, _, identity, store, _ = task
    kind = type(exc).__name__
    error = f"{kind}: {exc}".strip() + f"\nthe Ray task running {episode.name} failed ({kind})"
    _record_error(identity, episode, store, error)
    return episode, True


def _run_on_ray(
    tasks: list[_RayTask], workers: int, on_done: Callable[[Episode, bool], None], ray_address: str | None
) -> None:
    # max_retries=0: a crash is charged to its episode at once, as a dead local worker is (Ray would rerun it)
    for episode, errored in imap_unordered(
        _ray_episode, tasks, "ray", workers, ray_address, on_error=_ray_task_failed, max_retries=0
    ):
        on_done(episode, errored)
