"""Process hygiene shared by `dos-bench` and `dos-collect`: an exclusive lock on an output folder, workers that
die with their parent, and SIGTERM handled like Ctrl-C.

Folder lock: `lock_folder(folder)` holds `fcntl.flock` on `<folder>/.lock` for as long as the block runs.
The kernel releases the lock when the holder's file is closed, which includes the holder dying in any way
(SIGKILL, out of memory), so a crashed run never leaves a stale lock behind and no pid file needs cleaning.
A second run on the same folder fails at once with `FolderBusy`, naming the holder's pid and command as
the holder wrote them into the lock file. The lock file is opened close-on-exec, so worker processes do
not inherit it: the lock ends with the run's main process, even if some worker were to outlive it.
(On NFS, Linux implements `flock` with byte-range locks, so it also holds between cluster nodes.)

Workers: `die_with_parent(parent_pid)`, called first thing in a worker process, asks the kernel to SIGKILL
the worker when its parent dies (Linux `prctl(PR_SET_PDEATHSIG)`), and falls back to a thread that polls
the parent pid once a second elsewhere. Without it, a SIGKILLed `dos-collect` left pool workers that
finished their shards and then sat idle forever, and a SIGTERMed `dos-bench` left its workers running.
A Ray task's worker is tied to its node's raylet the same way; the raylet of a local Ray instance already
dies with the driver that started it (Ray's fate sharing), and the tasks' workers now go with it at once
instead of some seconds later. (Ray's own per-node agents, which run no episode, take a minute or two
to notice by themselves.)
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import fcntl
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

LOCK_NAME = ".lock"
_PR_SET_PDEATHSIG = 1


class FolderError(RuntimeError):
    """An output folder that cannot be used; the message is one line naming the folder and why."""


class FolderBusy(FolderError):
    """Another live process holds the folder's lock."""


@contextlib.contextmanager
def exclusive_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """Create `folder` if needed, check that files can be written in it, and hold its lock for the block.

    Raises `FolderError` before the block runs when `folder` is a file, cannot be created or written
    (read-only filesystem, permissions, a file in its path), or `FolderBusy` when another run holds it."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise FolderError(f"output folder {folder} is a file, not a folder")
    with contextlib.ExitStack() as stack:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=folder):  # can files really be written here?
                pass
            stack.enter_context(lock_folder(folder))
        except OSError as err:
            raise FolderError(f"cannot write to output folder {folder}: {err.strerror or err}") from None
        yield folder


@contextlib.contextmanager
def lock_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold an exclusive lock on `folder` (which must exist) for the block; raise `FolderBusy` if another
    process holds it. Yields the lock file's path."""
    path = Path(folder) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "unknown"
            raise FolderBusy(f"{folder} is in use by another run ({holder}) until it ends") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}: {' '.join(sys.argv)}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


_watched_parents: set[int] = set()


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process exit when the process `parent_pid` that started it dies (idempotent)."""
    if parent_pid in _watched_parents:
        return
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the request was in place
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()
    _watched_parents.add(parent_pid)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt in the main thread, so `finally` clauses stop the
    workers and the command ends as after Ctrl-C (its records resumable) instead of dying on the spot."""

    def interrupt(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_command(prog: str, out: object, refusals: tuple[type[Exception], ...], work: Callable[[], T]) -> tuple[T | None, int]:
    """A command's `work()` with SIGTERM handled like Ctrl-C: (its result, 0); or (None, 2) after printing a
    refusal (one of `refusals`) in one line; or (None, 130) after an interrupt, with the hint to resume in
    `out`."""
    try:
        with sigterm_as_interrupt():
            return work(), 0
    except refusals as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return None, 2
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted; rerun the same command to resume in {out}", file=sys.stderr)
        return None, 130
