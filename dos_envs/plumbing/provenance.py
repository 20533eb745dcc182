"""Where and how a run's figures were made, written into its output folder as data, so that a table's
provenance (host, commit, what else was running) is read from the run rather than from prose beside it.

One JSON line per invocation in `<out>/runs.jsonl` (a resumed run appends its own line): the host and its
CPU, the software versions, the git commit the code came from (if it runs from a checkout), the command
line, the wall time, and the load average at the start and the end, which says how busy the machine was
beside the run (a load above the cores the run used means something else competed for them).
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

RUNS_FILE = "runs.jsonl"
_VERSIONS_OF = ("dos-reasonnet", "numpy", "torch", "gymnasium", "highway-env", "ray")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _VERSIONS_OF:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def _git_commit(source: Path) -> dict[str, Any] | None:
    """The commit `source` is checked out at and whether tracked files differ from it; None outside a
    checkout (an installed wheel) or without git."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(source), *args], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine() -> dict[str, Any]:
    """The host, its CPU and the software the run uses."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {"host": platform.node(), "cpu": _cpu_model(), "cpus": os.cpu_count(), "cpus_usable": usable,
            "platform": platform.platform(), "versions": _versions()}


@contextmanager
def recorded_run(out_dir: Path, **facts: Any) -> Iterator[dict[str, Any]]:
    """Append this invocation's provenance to `out_dir/runs.jsonl` when the block ends (also on an error or
    Ctrl-C, with `"completed": false`). `facts` (e.g. the agent, the code digest) go into the line as given;
    the block may add more to the yielded dict (e.g. how many episodes it ran)."""
    started, wall = time.time(), time.perf_counter()
    record: dict[str, Any] = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)),
        "argv": sys.argv, **facts, **machine(), "git": _git_commit(Path(__file__).resolve().parent),
        "load_average_start": _load(),
    }
    completed = False
    try:
        yield record
        completed = True
    finally:
        record.update(completed=completed, wall_s=round(time.perf_counter() - wall, 1), load_average_end=_load())
        with open(Path(out_dir) / RUNS_FILE, "a") as f:
            f.write(json.dumps(record, default=str) + "\n")
