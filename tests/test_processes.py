"""The CLIs as processes: no worker outlives a SIGTERMed or SIGKILLed `dos-bench` or `dos-collect`, and two
`dos-bench` runs of different agents on one `--out`, started a second apart, do not mix their records.

`dos-bench` runs on the fake env of `test_runner.py` (a driver script points the scenarios at it, as the
`events` fixture does in-process) with agents that hang, so that its workers are busy when the signal
comes; `dos-collect` on the toy env, slowed down for the same reason. Descendants are found through /proc
(Linux).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_dataset_collect import as_argv, toy_args
from test_runner import CRASH, CRASHING_AGENT

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="lists processes through /proc")

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
BENCH_DRIVER = (
    "import sys, dos_envs, test_runner\n"
    "dos_envs.SCENARIOS = {n: (f'test_runner:{i}', dos_envs.SCENARIOS[n][1], '') for n, i in test_runner.FAKE_IDS.items()}\n"
    "from dos_envs.benchmark.runner import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def _env(**extra: str) -> dict[str, str]:
    path = os.pathsep.join(filter(None, [str(TESTS), str(REPO), os.environ.get("PYTHONPATH")]))
    env = {k: v for k, v in os.environ.items() if k not in (CRASH, "DOS_TEST_EVENT_LOG", "RAY_ADDRESS")}
    return {**env, "PYTHONPATH": path, **extra}


def _bench(argv: list[str], **env: str) -> subprocess.Popen:
    """dos-bench on the fake env, the cases alone (process handling does not depend on twins)."""
    return subprocess.Popen([sys.executable, "-c", BENCH_DRIVER, *argv, "--members", "hazard"], cwd=REPO,
                            env=_env(**env), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _collect(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "experts.dataset.collect", *argv], cwd=REPO, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) is not None:
            children.setdefault(stat[1], []).append(int(entry.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] not in ("Z", "X")


def _wait_for_workers(proc: subprocess.Popen, count: int, ready=lambda: True, timeout: float = 120.0) -> set[int]:
    """The parent's descendants once `count` of them run and `ready()` holds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the command ended before its workers were up"
        found = descendants(proc.pid)
        if len(found) >= count and ready():
            return found
        time.sleep(0.2)
    raise AssertionError(f"fewer than {count} workers after {timeout} s")


def _assert_all_gone(pids: set[int], timeout: float = 60.0) -> None:
    """All of `pids` end within `timeout` (generous: a worker still importing when its parent dies notices
    only once its imports are done, which takes long on a loaded machine; an orphan never ends)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(map(_alive, pids)):
        time.sleep(0.1)
    left = {pid: Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120] for pid in pids if _alive(pid)}
    assert not left, f"orphans after {timeout} s: {left}"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_dos_bench_workers_die_with_it_and_a_rerun_is_complete(tmp_path: Path, sig: signal.Signals) -> None:
    out, events = tmp_path / "out", tmp_path / "events.log"
    proc = _bench(["--agent", CRASHING_AGENT, "--scenarios", "parked_cars", "--cases", "0,1,2,3", "--workers", "2",
                   "--out", str(out)], **{CRASH: "hang:0,hang:1,hang:2,hang:3", "DOS_TEST_EVENT_LOG": str(events)})
    # both workers in their (hanging) episodes: the fake env logs "reset <case>"
    workers = _wait_for_workers(proc, 2, ready=lambda: events.exists() and events.read_text().count("reset") == 2)
    proc.send_signal(sig)
    proc.wait(timeout=30)
    _assert_all_gone(workers)
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and "interrupted; rerun the same command to resume" in proc.stderr.read()
    rerun = _bench(["--agent", CRASHING_AGENT, "--scenarios", "parked_cars", "--cases", "0,1,2,3", "--workers", "2",
                    "--out", str(out)])  # the agent is fixed
    assert rerun.wait(timeout=300) == 0, rerun.stderr.read()
    records = [json.loads(p.read_text()) for p in sorted(out.glob("episodes/*/*.json"))]
    assert len(records) == 4 and all(r["error"] is None for r in records)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_dos_collect_workers_die_with_it_and_a_rerun_is_complete(tmp_path: Path, sig: signal.Signals) -> None:
    args = toy_args(tmp_path / "data", workers=2, env_config={"step_delay": 0.05})  # ~1.3 s per episode
    index = tmp_path / "data" / "index.jsonl"
    proc = _collect(as_argv(args))
    workers = _wait_for_workers(proc, 2, ready=lambda: index.exists() and index.read_text().count("\n") >= 2)
    proc.send_signal(sig)
    proc.wait(timeout=30)
    _assert_all_gone(workers)
    assert 2 <= len(list((tmp_path / "data").rglob("*.npz"))) < 8  # stopped mid-way
    rerun = _collect(["run", *as_argv(args)])  # the default command, named: the same collection
    assert rerun.wait(timeout=300) == 0
    lines = index.read_text().splitlines()
    assert len(lines) == 8 and len({json.loads(line)["name"] for line in lines}) == 8
    assert not list((tmp_path / "data").rglob("*.tmp"))


def test_two_agents_on_one_out_started_a_second_apart_do_not_mix(tmp_path: Path) -> None:
    """The issue's reproduction: before the lock, both exited 0 and the records and tables were mixed."""
    out = str(tmp_path / "out")
    common = ["--scenarios", "parked_cars", "--cases", "0,1,2,3", "--workers", "1", "--out", out]
    first = _bench(["--agent", CRASHING_AGENT, *common], **{CRASH: "slow:0,slow:1,slow:2,slow:3"})
    time.sleep(1.0)
    second = _bench(["--agent", "constant-speed", *common])
    results = {}
    for name, proc in (("first", first), ("second", second)):
        stdout, stderr = proc.communicate(timeout=300)
        results[name] = (proc.returncode, stdout, stderr)
    codes = sorted(code for code, _, _ in results.values())
    assert codes == [0, 2], results
    refused = next(stderr for code, _, stderr in results.values() if code == 2)
    assert "is in use by another run" in refused or "holds episodes of agent" in refused, refused
    assert len(refused.strip().splitlines()) == 1, refused
    winner = CRASHING_AGENT if results["first"][0] == 0 else "constant-speed"
    records = [json.loads(p.read_text()) for p in sorted(Path(out).glob("episodes/*/*.json"))]
    assert len(records) == 4 and {r["agent"] for r in records} == {winner}
    summary = json.loads((Path(out) / "summary.json").read_text())
    assert summary["agent"] == winner and summary["rows"][-1]["episodes"] == 4


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_dos_bench_ray_workers_die_with_it(tmp_path: Path, sig: signal.Signals) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'dos-reasonnet[ray]')")
    proc = _bench(["--agent", CRASHING_AGENT, "--scenarios", "parked_cars", "--cases", "0,1", "--workers", "2",
                   "--backend", "ray", "--out", str(tmp_path / "out")], **{CRASH: "hang:0,hang:1"})

    def tasks_running() -> bool:  # Ray names a worker process after the task it runs
        return sum(_cmdline(pid).startswith(b"ray::_ray_call") for pid in descendants(proc.pid)) == 2

    started = _wait_for_workers(proc, 2, ready=tasks_running)
    started |= descendants(proc.pid)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    if sig == signal.SIGTERM:  # the driver shuts its local Ray instance down
        _assert_all_gone(started)
    else:  # the episode workers, the raylet and the GCS go with the driver; Ray's own per-node agents
        # (dashboard and runtime-env agents, which run no episode) notice by themselves, in a minute or two
        _assert_all_gone({pid for pid in started if not _cmdline(pid).startswith((b"ray::DashboardAgent",
                                                                                  b"ray::RuntimeEnvAgent"))})
