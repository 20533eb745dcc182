"""Running episodes in parallel worker processes.

A small hand-rolled pool instead of `multiprocessing.Pool` / `ProcessPoolExecutor`, for two reasons: each
worker gets one episode at a time, so a worker that dies (segfault, `os._exit`, out of memory) is charged to
exactly the episode it was running, and the run goes on with a fresh worker; and each worker is handed
episodes of the scenario its env already belongs to, so envs are reused instead of rebuilt.
"""
from __future__ import annotations

import multiprocessing as mp
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess

from dos_envs.benchmark.agents import AgentRecipe
from dos_envs.benchmark.episode import EpisodeRunner
from dos_envs.benchmark.records import AgentIdentity, Episode, RecordStore, episode_record

# spawn: a fresh interpreter per worker, safe with torch and threads, and the same on every OS.
START_METHOD = "spawn"


def _worker_main(conn: Connection, recipe: AgentRecipe, identity: AgentIdentity, store: RecordStore) -> None:
    """Worker loop: receive an Episode, run and record it, answer whether it errored; None means stop."""
    runner = EpisodeRunner(recipe, identity, store)
    try:
        while (episode := conn.recv()) is not None:
            record = runner.run(episode)
            conn.send(record["error"] is not None)
    finally:
        runner.close()


@dataclass
class _Worker:
    process: BaseProcess
    conn: Connection
    episode: Episode | None = None  # the episode it is running, None while idle
    scenario: str | None = None  # the scenario of its env


def run_episodes(
    episodes: list[Episode],
    recipe: AgentRecipe,
    identity: AgentIdentity,
    store: RecordStore,
    workers: int,
    on_done: Callable[[Episode, bool], None],
) -> None:
    """Run every episode in up to `workers` processes; call `on_done(episode, errored)` as each is recorded."""
    pending: dict[str, deque[Episode]] = {}
    for episode in episodes:
        pending.setdefault(episode.scenario, deque()).append(episode)
    context = mp.get_context(START_METHOD)

    def start_worker() -> _Worker:
        parent_conn, child_conn = context.Pipe()
        process = context.Process(
            target=_worker_main, args=(child_conn, recipe, identity, store), name="dos-bench-worker", daemon=True
        )
        process.start()
        child_conn.close()  # so that the parent's end reads EOF when the worker dies
        return _Worker(process, parent_conn)

    def next_episode(worker: _Worker) -> Episode | None:
        """Prefer the worker's current scenario (its env is reused), else the scenario with most left."""
        scenario = worker.scenario if pending.get(worker.scenario or "") else None
        if scenario is None:
            scenario = max(pending, key=lambda name: len(pending[name]), default=None)
        if scenario is None:
            return None
        episode = pending[scenario].popleft()
        if not pending[scenario]:
            del pending[scenario]
        return episode

    def dispatch(worker: _Worker) -> bool:
        """Give the worker its next episode; False (and the worker told to stop) when none is left."""
        worker.episode = next_episode(worker)
        worker.conn.send(worker.episode)
        if worker.episode is None:
            return False
        worker.scenario = worker.episode.scenario
        return True

    started: list[_Worker] = []
    busy: list[_Worker] = []

    def launch() -> None:
        worker = start_worker()
        started.append(worker)
        if dispatch(worker):
            busy.append(worker)

    try:
        for _ in range(min(workers, len(episodes))):
            launch()
        while busy:
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for worker in [w for w in busy if w.conn in ready or w.process.sentinel in ready]:
                busy.remove(worker)
                episode = worker.episode
                assert episode is not None
                try:
                    errored, alive = worker.conn.recv(), True
                except (EOFError, ConnectionError):
                    _record_worker_death(worker, episode, identity, store)
                    errored, alive = True, False
                on_done(episode, errored)
                if alive and dispatch(worker):
                    busy.append(worker)
                elif not alive and pending:
                    launch()
    finally:
        for worker in busy:  # only when interrupted: the others were told to stop
            worker.process.terminate()
        for worker in started:
            worker.process.join()


def _record_worker_death(worker: _Worker, episode: Episode, identity: AgentIdentity, store: RecordStore) -> None:
    worker.process.join()
    error = f"the worker process died (exit code {worker.process.exitcode}) while running {episode.name}"
    store.write(episode_record(identity, episode, metrics=None, steps=0, wall_time_s=0.0, error=error), episode)
