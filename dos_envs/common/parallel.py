"""Run independent jobs (episodes) on a local process pool or on Ray, yielding results as they finish.

One place for the scale-out: the collector uses it, and the benchmark runner's episode pool can too
(`imap_unordered(run_episode, episodes, backend="ray", workers=W)`). `fn` and the items must be picklable
(a module-level function). Results come back in completion order; callers that need a fixed order sort.

Ray is an optional extra (`pip install dos-reasonnet[ray]`): `backend="ray"` connects to `ray_address`
(None: the running cluster named by RAY_ADDRESS, else a new local instance with `workers` CPUs).
"""
from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")
BACKENDS = ("local", "ray")


def imap_unordered(fn: Callable[[T], R], items: Iterable[T], backend: str = "local", workers: int = 1,
                   ray_address: str | None = None) -> Iterator[R]:
    """Apply `fn` to every item with `workers` parallel workers on `backend`; yield results as they finish."""
    items = list(items)
    if backend == "local":
        yield from _local(fn, items, workers)
    elif backend == "ray":
        yield from _ray(fn, items, workers, ray_address)
    else:
        raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")


def _local(fn: Callable[[T], R], items: list[T], workers: int) -> Iterator[R]:
    if workers <= 1:  # in-process: simplest to debug, no start-up cost
        yield from map(fn, items)
        return
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        pending = {ex.submit(fn, item) for item in items}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()


def _ray(fn: Callable[[T], R], items: list[T], workers: int, ray_address: str | None) -> Iterator[R]:
    try:
        import ray
    except ImportError as e:
        raise ImportError("backend 'ray' needs Ray: pip install 'dos-reasonnet[ray]'") from e
    if not ray.is_initialized():
        ray.init(address=ray_address, num_cpus=None if ray_address else workers, include_dashboard=False,
                 log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": _package_path()}})
    remote = ray.remote(num_cpus=1)(fn)
    pending = [remote.remote(item) for item in items]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield from ray.get(done)


def _package_path() -> str:
    """PYTHONPATH for Ray workers: this checkout's root (so an uninstalled checkout works), then the caller's."""
    root = str(Path(__file__).resolve().parents[2])
    return os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
