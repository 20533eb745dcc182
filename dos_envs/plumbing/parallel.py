"""Run independent jobs (episodes) on a local process pool or on Ray, yielding results as they finish.

The one place for scale-out: the dataset collector (`dos-collect`) and the benchmark runner's Ray backend
(`dos-bench --backend ray`) both call `imap_unordered(fn, items, backend, workers, ray_address)`. `fn` and
the items must be picklable (`fn` a module-level function). Results come back in completion order; callers
that need a fixed order sort.

Ray is an optional extra (`pip install 'dos-reasonnet[ray]'`): `backend="ray"` uses the Ray instance this
process already started, else connects to `ray_address` (None: the running cluster named by $RAY_ADDRESS,
else a new local instance with `workers` CPUs). Each item is one Ray task asking for one CPU; on a cluster,
the cluster's CPUs bound the parallelism, not `workers`. Ray workers get this checkout's root on their
PYTHONPATH (so an uninstalled checkout works), followed by the caller's $PYTHONPATH.

Failures: without `on_error`, the first job that raises (or, on Ray, whose worker dies) raises here. With
`on_error(item, exception)`, its return value is yielded in place of that job's result and the rest go on; on
Ray that covers a dead worker (`ray.exceptions.WorkerCrashedError`, `OutOfMemoryError`, ...) as well as `fn`
raising (`RayTaskError`). `max_retries` is Ray's number of retries of a task whose worker died (None: Ray's
default); pass 0 to charge a crash to its job at once.

Local workers die with the calling process (`dos_envs.plumbing.process.die_with_parent`), however it ends;
Ray workers with their raylet.
"""
from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TypeVar

from dos_envs.plumbing.process import die_with_parent

T = TypeVar("T")
R = TypeVar("R")
BACKENDS = ("local", "ray")
OnError = Callable[[T, Exception], R]


def imap_unordered(fn: Callable[[T], R], items: Iterable[T], backend: str = "local", workers: int = 1,
                   ray_address: str | None = None, *, on_error: OnError | None = None,
                   max_retries: int | None = None) -> Iterator[R]:
    """Apply `fn` to every item with `workers` parallel workers on `backend`; yield results as they finish."""
    items = list(items)
    if backend == "local":
        yield from _local(fn, items, workers, on_error)
    elif backend == "ray":
        yield from _ray(fn, items, workers, ray_address, on_error, max_retries)
    else:
        raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")


def _local(fn: Callable[[T], R], items: list[T], workers: int, on_error: OnError | None) -> Iterator[R]:
    if workers <= 1:  # in-process: simplest to debug, no start-up cost
        for item in items:
            yield _call(fn, item, on_error)
        return
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        pending = {ex.submit(fn, item): item for item in items}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                item = pending.pop(future)
                yield _result(future.result, item, on_error)
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM), a job raised, or the consumer stopped early: stop now. A plain
        # shutdown would first run every job still queued, and the workers would outlive the caller meanwhile.
        for process in list((ex._processes or {}).values()):
            process.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown()


def _ray(fn: Callable[[T], R], items: list[T], workers: int, ray_address: str | None,
         on_error: OnError | None, max_retries: int | None) -> Iterator[R]:
    try:
        import ray
    except ImportError as e:
        raise ImportError("backend 'ray' needs Ray: pip install 'dos-reasonnet[ray]'") from e
    if not ray.is_initialized():
        connect = ray_address or os.environ.get("RAY_ADDRESS")  # an existing cluster has its own CPUs
        ray.init(address=ray_address, num_cpus=None if connect else workers, include_dashboard=False,
                 log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": _package_path()}})
    options = {"num_cpus": 1} if max_retries is None else {"num_cpus": 1, "max_retries": max_retries}
    remote = ray.remote(**options)(_ray_call)
    pending = {remote.remote(fn, item): item for item in items}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                item = pending.pop(ref)
                yield _result(lambda: ray.get(ref), item, on_error)
    finally:  # interrupted (or a job raised): do not leave the remaining tasks running on the cluster
        for ref in pending:
            ray.cancel(ref)


def _ray_call(fn: Callable[[T], R], item: T) -> R:
    """A Ray task: `fn(item)` in a worker that dies with its raylet (see `die_with_parent`)."""
    die_with_parent(os.getppid())
    return fn(item)


def _call(fn: Callable[[T], R], item: T, on_error: OnError | None) -> R:
    return _result(lambda: fn(item), item, on_error)


def _result(get: Callable[[], R], item: T, on_error: OnError | None) -> R:
    if on_error is None:
        return get()
    try:
        return get()
    except Exception as e:
        return on_error(item, e)


def _package_path() -> str:
    """PYTHONPATH for Ray workers: this checkout's root (so an uninstalled checkout works), then the caller's."""
    root = str(Path(__file__).resolve().parents[2])
    return os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
