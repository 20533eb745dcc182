"""End-to-end tests of `dos-bench` on a small fake env that honours the DOS env contract.

The runner's workers are spawned processes: they import this module (gym.make's "module:ID" form, and
pickled agent classes), so the fake env and agents live at module level, and tests steer them through
environment variables, which spawned processes inherit.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import register, registry
from PIL import Image

import dos_envs
from dos_envs.benchmark import RunSpec, run_benchmark
from dos_envs.benchmark.agents import AgentError
from dos_envs.benchmark.pool import _Queue
from dos_envs.benchmark.records import Episode, RunError, code_version
from dos_envs.benchmark.runner import main
from dos_envs.plumbing.files import file_sha256
from dos_envs.plumbing.parallel import imap_unordered
from experts.baselines import ConstantSpeedAgent

EVENT_LOG = "DOS_TEST_EVENT_LOG"  # file the fake env appends "make" / "reset <case>" lines to
# "raise:<case>", "exit:<case>", "hang:<case>" (sleeps for an hour), "deaf:<case>" (hangs ignoring SIGALRM) or
# "slow:<case>" (0.05 s per step), comma-separated: how and where CrashingAgent fails
CRASH = "DOS_TEST_CRASH"

FAKE_IDS = {"parked_cars": "dos-test/FakeParked-v0", "left_turn": "dos-test/FakeTurn-v0"}
CRASHING_AGENT = f"{__name__}:CrashingAgent"


class FakeDOSEnv(gym.Env):
    """A straight route of `route_length_m`; odd cases have one vehicle collision (IS 0.6, no success), and
    so do the twins (reset option `twin`) of cases divisible by 3."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    DT = 0.1

    def __init__(self, config: dict[str, Any] | None = None, render_mode: str | None = None) -> None:
        self.config = {"route_length_m": 12.0, "policy_frequency": 10, **(config or {})}
        self.render_mode = render_mode
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "speed": gym.spaces.Box(0.0, 50.0, (1,), np.float32),
                "target_point": gym.spaces.Box(-100.0, 100.0, (2,), np.float32),
                "case": gym.spaces.Discrete(dos_envs.NUM_CASES),  # in the obs: agents are not handed unknown info keys
            }
        )
        _log_event("make")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # a procedural variant (no case option) plays the case of its seed's parity: odd seeds collide
        self.case = (options or {}).get("case", None if seed is None else seed % 2)
        self.twin = bool((options or {}).get("twin", False))
        self.position, self.speed, self.steps = 0.0, 0.0, 0
        _log_event(f"reset {self.case}{' twin' if self.twin else ''}")
        return self._obs(), {}

    def step(self, action: np.ndarray):
        self.speed = max(0.0, self.speed + 5.0 * float(action[0]) * self.DT)
        self.position += self.speed * self.DT
        self.steps += 1
        arrived = self.position >= self.config["route_length_m"]
        timeout = self.steps >= 300
        info: dict[str, Any] = {}
        if arrived or timeout:
            info["metrics"] = self._metrics(timeout)
        return self._obs(), 0.0, arrived, timeout and not arrived, info

    def render(self) -> np.ndarray:
        frame = np.zeros((16, 64, 3), np.uint8)
        frame[6:10, min(63, int(self.position * 4))] = 255
        frame[0, self.steps % 64] = 255  # every frame differs, so the GIF keeps them all
        return frame

    def _obs(self) -> dict[str, np.ndarray]:
        remaining = self.config["route_length_m"] - self.position
        return {"speed": np.array([self.speed], np.float32), "target_point": np.array([remaining, 0.0], np.float32),
                "case": self.case}

    def _metrics(self, timeout: bool) -> dict[str, Any]:
        route_length = self.config["route_length_m"]
        collided = self.case % 3 == 0 if self.twin else self.case % 2 == 1  # a twin fails other cases
        completion = 100.0 * min(1.0, self.position / route_length)
        infraction_score = 0.6 if collided else 1.0
        return {
            "twin": self.twin,
            "route_completion": completion,
            "infraction_score": infraction_score,
            "driving_score": completion * infraction_score,
            "success": not collided and not timeout,
            "driving_score_lb1": completion * infraction_score,  # no minimum-speed rule to differ by
            "success_lb1": not collided and not timeout,
            "route_length_m": route_length,
            "distance_m": self.position,
            "duration_s": self.steps * self.DT,
            "collisions_pedestrian": 0,
            "collisions_vehicle": int(collided),
            "collisions_layout": 0,
            "red_light": 0,
            "stop_sign": 0,
            "blocked": False,
            "timeout": timeout,
            "termination": "timeout" if timeout else "route_completed",
            "infractions": [{"type": "collision_vehicle", "time": 0.5, "actor_id": 7, "penalty": 0.6}] * collided,
        }


for _env_id in FAKE_IDS.values():
    if _env_id not in registry:
        register(id=_env_id, entry_point=f"{__name__}:FakeDOSEnv")


def _log_event(line: str) -> None:
    if os.environ.get(EVENT_LOG):
        with open(os.environ[EVENT_LOG], "a") as log:
            log.write(f"{line}\n")


class CrashingAgent(ConstantSpeedAgent):
    """The constant-speed agent, failing on the cases named by $DOS_TEST_CRASH (unset: the bug is fixed)."""

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        for item in filter(None, os.environ.get(CRASH, "").split(",")):
            how, _, case = item.partition(":")
            if obs["case"] == int(case):
                if how == "exit":
                    os._exit(3)  # the worker process dies without a Python exception
                if how in ("hang", "deaf"):
                    if how == "deaf":  # like a hang inside C code: the worker's alarm cannot interrupt it
                        signal.signal(signal.SIGALRM, signal.SIG_IGN)
                    time.sleep(3600)
                if how == "slow":
                    time.sleep(0.05)
                    continue
                raise RuntimeError(f"agent bug on case {case}")
        return super().act(obs, info)


class FileAgent(ConstantSpeedAgent):
    """The constant-speed agent built from a file, as a checkpoint-loading agent is."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self.path = path

    @classmethod
    def artifacts_for(cls, path: str, **_: Any) -> list[str]:
        return [path]


@pytest.fixture
def events(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Route the scenarios to the fake env; returns the event log the env writes."""
    scenarios = {name: (f"{__name__}:{env_id}", dos_envs.SCENARIOS[name][1], "") for name, env_id in FAKE_IDS.items()}
    monkeypatch.setattr(dos_envs, "SCENARIOS", scenarios)
    log = tmp_path / "events.log"
    monkeypatch.setenv(EVENT_LOG, str(log))
    monkeypatch.delenv(CRASH, raising=False)
    return log


def _resets(log: Path) -> list[str]:
    return [line for line in log.read_text().splitlines() if line.startswith("reset")] if log.exists() else []


def _record(out: Path, scenario: str, case: int, repeat: int = 0) -> dict[str, Any]:
    return json.loads((out / "episodes" / scenario / f"case{case}_rep{repeat}.json").read_text())


def test_run_writes_records_summary_and_video(events: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    spec = RunSpec(members="hazard", 
        agent="constant-speed", scenarios="all", cases=[0, 1], repeats=2, seed=10, workers=2, out=out,
        video=["parked_cars:1"],
    )
    summary = run_benchmark(spec)

    records = sorted((out / "episodes").glob("*/*.json"))
    assert len(records) == 2 * 2 * 2
    record = _record(out, "left_turn", 1, repeat=1)
    assert (record["agent"], record["scenario"], record["case"], record["repeat"], record["seed"]) == (
        "constant-speed", "left_turn", 1, 1, 11,
    )
    assert record["error"] is None and record["wall_time_s"] > 0 and record["steps"] > 0
    assert record["metrics"]["collisions_vehicle"] == 1 and record["metrics"]["route_completion"] == 100.0
    # Episodes of one scenario share a worker's env: far fewer envs built than episodes run.
    assert events.read_text().count("make") < len(records)

    assert [row.label for row in summary.rows] == ["#1 FakeParked", "#3 FakeTurn", "all"]
    all_row = summary.rows[-1]
    assert all_row.episodes == 8
    assert all_row.stats["SR"].mean == pytest.approx(50.0)  # the odd case collides
    assert all_row.stats["IS"].mean == pytest.approx(0.8)
    assert summary.errors == [] and (summary.ran, summary.skipped) == (8, 0)
    assert "#3 FakeTurn" in summary.table() and "50.0 ± 0.0" in summary.table()
    csv_lines = (out / "summary.csv").read_text().splitlines()
    assert csv_lines[0].startswith("scenario,label,agent,privileged,episodes,DS_mean,DS_std")
    assert len(csv_lines) == 1 + 3
    assert json.loads((out / "summary.json").read_text())["rows"][2]["episodes"] == 8

    videos = sorted(path.name for path in (out / "videos").iterdir())
    assert videos == ["parked_cars_case1_rep0.gif", "parked_cars_case1_rep1.gif"]
    with Image.open(out / "videos" / videos[0]) as gif:
        assert gif.n_frames == _record(out, "parked_cars", 1)["steps"] + 1  # the reset frame, then one per step


def test_every_case_runs_with_its_twin_and_counts_only_as_a_pair(events: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    spec = dict(agent="constant-speed", scenarios="parked_cars", cases=[0, 1, 2, 3], workers=2, out=out)
    summary = run_benchmark(RunSpec(**spec))
    names = sorted(path.name for path in (out / "episodes" / "parked_cars").glob("*.json"))
    assert names == [f"case{c}{t}_rep0.json" for c in range(4) for t in ("", "_twin")]
    record = json.loads((out / "episodes" / "parked_cars" / "case3_twin_rep0.json").read_text())
    assert (record["case"], record["twin"]) == (3, True)
    assert sorted(_resets(events)) == sorted(f"reset {c}{t}" for c in range(4) for t in ("", " twin"))
    row = summary.rows[0]
    # hazard members succeed on 0 and 2, twins on 1 and 2: only case 2 is a success as a pair
    assert row.episodes == 8
    assert (row.stats["SR"].mean, row.stats["SR_hazard"].mean, row.stats["SR_twin"].mean) == (25.0, 50.0, 50.0)
    assert row.stats["SR_LB1"].mean == 50.0  # the paper's columns: the hazard members
    assert run_benchmark(RunSpec(**spec)).ran == 0  # a rerun resumes both members
    twins_only = run_benchmark(RunSpec(**{**spec, "out": tmp_path / "twins"}, members="twin"))
    assert twins_only.rows[0].episodes == 4 and twins_only.rows[0].stats["SR"].mean == 50.0
    assert math.isnan(twins_only.rows[0].stats["SR_hazard"].mean)


def test_the_variants_split_runs_procedural_variants_recorded_by_seed(events: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    summary = run_benchmark(RunSpec(members="hazard", agent="constant-speed", scenarios="parked_cars", split="variants", variants=3,
                                    seed=2, workers=1, out=out))
    names = sorted(path.name for path in (out / "episodes" / "parked_cars").glob("*.json"))
    assert names == ["seed5002_rep0.json", "seed5003_rep0.json", "seed5004_rep0.json"]
    record = json.loads((out / "episodes" / "parked_cars" / "seed5003_rep0.json").read_text())
    assert (record["case"], record["seed"], record["metrics"]["success"]) == (None, 5003, False)
    assert sorted(_resets(events)) == ["reset 0", "reset 0", "reset 1"]  # reset with no case option each time
    assert summary.rows[-1].episodes == 3 and summary.rows[-1].stats["SR"].mean == pytest.approx(200 / 3)
    assert run_benchmark(RunSpec(members="hazard", agent="constant-speed", scenarios="parked_cars", split="variants", variants=3,
                                 seed=2, workers=1, out=out)).ran == 0  # a rerun resumes


def test_rerun_skips_recorded_episodes(events: Path, tmp_path: Path) -> None:
    spec = dict(agent="constant-speed", scenarios="parked_cars", cases=[2, 3], workers=1, out=tmp_path / "out")
    run_benchmark(RunSpec(members="hazard", **spec))
    assert len(_resets(events)) == 2

    again = run_benchmark(RunSpec(members="hazard", **spec))
    assert len(_resets(events)) == 2
    assert (again.ran, again.skipped) == (0, 2) and again.rows[0].episodes == 2

    more = run_benchmark(RunSpec(members="hazard", **spec, repeats=2))  # only the new repeat runs
    assert sorted(_resets(events)[2:]) == ["reset 2", "reset 3"]
    assert (more.ran, more.skipped, more.rows[-1].episodes) == (2, 2, 4)


def test_every_invocation_appends_its_provenance(events: Path, tmp_path: Path) -> None:
    """The run's output folder says where and how its figures were made: one line per invocation."""
    spec = RunSpec(agent="constant-speed", scenarios="parked_cars", cases=[2], members="hazard", workers=1,
                   out=tmp_path / "out")
    run_benchmark(spec)
    run_benchmark(spec)  # a resume: nothing runs, and it says so
    first, second = (json.loads(line) for line in (tmp_path / "out" / "runs.jsonl").read_text().splitlines())
    assert (first["episodes_run"], second["episodes_run"]) == (1, 0)
    for run in (first, second):
        assert run["completed"] and run["agent"] == "constant-speed" and run["code"] == code_version()
        assert run["cpus"] >= 1 and run["cpu"] and run["versions"]["python"] and run["wall_s"] >= 0
        assert len(run["load_average_start"]) == 3 and len(run["load_average_end"]) == 3
        assert run["git"] is None or len(run["git"]["commit"]) == 40


def test_a_record_made_by_other_code_is_run_again(events: Path, tmp_path: Path) -> None:
    """A changed scenario, rule or agent makes earlier records another benchmark's results."""
    spec = dict(agent="constant-speed", scenarios="parked_cars", cases=[2], workers=1, out=tmp_path / "out")
    run_benchmark(RunSpec(members="hazard", **spec))
    path = tmp_path / "out" / "episodes" / "parked_cars" / "case2_rep0.json"
    record = json.loads(path.read_text())
    assert record["code"] == code_version()
    path.write_text(json.dumps({**record, "code": "0" * 16}))
    again = run_benchmark(RunSpec(members="hazard", **spec))
    assert (again.ran, again.skipped) == (1, 0) and len(_resets(events)) == 2


def test_a_record_made_from_another_file_at_the_same_path_is_run_again(events: Path, tmp_path: Path) -> None:
    """A checkpoint retrained (or copied over) at the path the records name makes another agent."""
    weights = tmp_path / "model.pt"
    weights.write_bytes(b"first training run")
    spec = dict(agent=f"{__name__}:FileAgent", agent_kwargs={"path": str(weights)}, scenarios="parked_cars",
                cases=[2], workers=1, out=tmp_path / "out")
    run_benchmark(RunSpec(members="hazard", **spec))
    assert _record(tmp_path / "out", "parked_cars", 2)["artifacts"] == {str(weights): file_sha256(weights)}
    assert run_benchmark(RunSpec(members="hazard", **spec)).ran == 0
    weights.write_bytes(b"second training run")
    assert run_benchmark(RunSpec(members="hazard", **spec)).ran == 1 and len(_resets(events)) == 2
    weights.unlink()
    with pytest.raises(AgentError, match="cannot read FileAgent's file"):
        run_benchmark(RunSpec(members="hazard", **spec))


def test_crashing_agent_is_recorded_and_retried(events: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    argv = ["--agent", CRASHING_AGENT, "--scenarios", "parked_cars", "--cases", "4,5,6", "--workers", "2",
            "--members", "hazard"]
    argv += ["--out", str(out)]
    monkeypatch.setenv(CRASH, "raise:5")
    assert main(argv) == 1
    failed = _record(out, "parked_cars", 5)
    assert failed["metrics"] is None and "RuntimeError: agent bug on case 5" in failed["error"]
    assert "Traceback" in failed["error"]
    assert _record(out, "parked_cars", 4)["error"] is None and _record(out, "parked_cars", 6)["error"] is None
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rows"][0]["episodes"] == 2
    assert [error["episode"] for error in summary["errors"]] == ["parked_cars/case5_rep0"]

    monkeypatch.delenv(CRASH)  # the agent is fixed: only the errored episode runs again
    assert main(argv) == 0
    assert sorted(_resets(events)) == ["reset 4", "reset 5", "reset 5", "reset 6"]
    assert _record(out, "parked_cars", 5)["metrics"]["success"] is False  # odd case: a collision


def test_dying_worker_is_charged_to_its_episode(events: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CRASH, "exit:1")
    spec = RunSpec(members="hazard", agent=CRASHING_AGENT, scenarios="parked_cars", cases=[0, 1, 2], workers=1, out=tmp_path / "out")
    summary = run_benchmark(spec)
    assert [error["episode"] for error in summary.errors] == ["parked_cars/case1_rep0"]
    assert "died (exit code 3)" in _record(tmp_path / "out", "parked_cars", 1)["error"]
    assert summary.rows[0].episodes == 2  # the replacement worker ran the remaining case


WALL_CLOCK_FIELDS = ("wall_time_s",)


def _records(out: Path) -> dict[str, dict[str, Any]]:
    """Every episode record under `out` by episode name, less its wall-clock fields."""
    records = {}
    for path in sorted((out / "episodes").glob("*/*.json")):
        record = json.loads(path.read_text())
        records[f"{path.parent.name}/{path.stem}"] = {k: v for k, v in record.items() if k not in WALL_CLOCK_FIELDS}
    return records


def test_ray_backend_writes_the_local_backends_records(
    events: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ray = pytest.importorskip(
        "ray", reason="Ray is not installed (pip install 'dos-reasonnet[ray]'): dos-bench --backend ray is not tested"
    )
    # Ray workers import this module (the fake env, the agent) by name and read $DOS_TEST_CRASH: they inherit
    # the environment of the local Ray instance, which ray.init starts from this process.
    tests_dir = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [tests_dir, os.environ.get("PYTHONPATH")])))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv(CRASH, "raise:1,exit:2")  # case 1: the agent raises; case 2: its worker process dies
    spec = dict(agent=CRASHING_AGENT, scenarios="all", cases=[0, 1, 2], workers=2)
    local = run_benchmark(RunSpec(members="hazard", **spec, out=tmp_path / "local"))
    if ray.is_initialized():
        ray.shutdown()
    try:
        on_ray = run_benchmark(RunSpec(members="hazard", **spec, backend="ray", out=tmp_path / "ray"))
        assert ray.is_initialized() and ray.cluster_resources()["CPU"] == 2  # a local instance of `workers` CPUs
    finally:
        ray.shutdown()

    local_records, ray_records = _records(tmp_path / "local"), _records(tmp_path / "ray")
    assert len(ray_records) == 6
    died = {name for name in local_records if name.endswith("case2_rep0")}
    assert {name: r for name, r in ray_records.items() if name not in died} == {
        name: r for name, r in local_records.items() if name not in died
    }
    assert "RuntimeError: agent bug on case 1" in ray_records["left_turn/case1_rep0"]["error"]
    for name in died:  # a dead Ray worker is an error of its episode, as a dead local worker is
        assert ray_records[name]["metrics"] is None and ray_records[name]["steps"] == 0
        assert "WorkerCrashedError" in ray_records[name]["error"]
        assert "died (exit code 3)" in local_records[name]["error"]
    errored = ["left_turn/case1_rep0", "left_turn/case2_rep0", "parked_cars/case1_rep0", "parked_cars/case2_rep0"]
    assert sorted(error["episode"] for error in on_ray.errors) == errored
    assert [row.episodes for row in on_ray.rows] == [row.episodes for row in local.rows] == [1, 1, 2]

    monkeypatch.delenv(CRASH)  # fixed: a rerun (here on the local backend) runs only the errored episodes again
    resumed = run_benchmark(RunSpec(members="hazard", **spec, out=tmp_path / "ray"))
    assert (resumed.ran, resumed.skipped, resumed.errors) == (4, 2, [])


def _reciprocal(x: int) -> float:
    return 1 / x


def test_imap_unordered_hands_failed_jobs_to_on_error() -> None:
    results = imap_unordered(_reciprocal, [1, 0, 2], on_error=lambda item, exc: (item, type(exc).__name__))
    assert list(results) == [1.0, (0, "ZeroDivisionError"), 0.5]
    with pytest.raises(ZeroDivisionError):
        list(imap_unordered(_reciprocal, [1, 0, 2]))
    with pytest.raises(ValueError, match="unknown backend 'slurm'"):
        list(imap_unordered(_reciprocal, [1], backend="slurm"))


def test_ray_address_needs_the_ray_backend(events: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["--ray-address", "auto"])
    assert "--ray-address needs --backend ray" in capsys.readouterr().err


def test_refuses_an_out_dir_of_another_agent(events: Path, tmp_path: Path) -> None:
    run_benchmark(RunSpec(members="hazard", agent="constant-speed", scenarios="parked_cars", cases=[0], workers=1, out=tmp_path))
    with pytest.raises(RunError, match="holds episodes of agent 'constant-speed'"):
        run_benchmark(RunSpec(members="hazard", agent=CRASHING_AGENT, scenarios="parked_cars", cases=[0], workers=1, out=tmp_path))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenarios", "parked_cars,nowhere"], "unknown scenario 'nowhere'; valid: parked_cars, left_turn, all"),
        (["--cases", "3,25"], "case 25 is outside 0..24"),
        (["--cases", "3,x"], "argument --cases: expected comma-separated integers, got '3,x'"),
        (["--agent-kwargs", "{target_speed: 3}"], "--agent-kwargs is not valid JSON"),
        (["--agent-kwargs", "[1]"], "--agent-kwargs must be a JSON object"),
        (["--video", "left_turn:3"], "video item 'left_turn:3' is not among this run's scenarios and cases"),
        (["--split", "variants", "--cases", "3"], "--split variants runs procedural variants: --cases and --video"),
        (["--split", "variants", "--repeats", "2"], "a variant is its seed, so --repeats must be 1"),
        (["--split", "variants", "--variants", "0"], "variants must be an integer >= 1, got 0"),
    ],
)
def test_bad_arguments_are_named(events: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_unknown_agent_lists_registered_names(events: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["--agent", "nobody", "--out", "unused"]) == 2
    assert "unknown agent 'nobody'; registered agents: constant-speed, expert" in capsys.readouterr().err


def test_workers_keep_their_scenario_while_it_lasts() -> None:
    def episode(scenario: str, case: int) -> Episode:
        return Episode(scenario, "unused", case, repeat=0, seed=0)

    queue = _Queue([episode("a", 0), episode("a", 1), episode("b", 0), episode("b", 1), episode("b", 2)])
    assert queue.pop(None) == episode("b", 0)  # no env yet: the scenario with most left
    assert queue.pop("a") == episode("a", 0)
    assert queue.pop("a") == episode("a", 1)
    assert queue.pop("a") == episode("b", 1)  # "a" is used up: switch
    assert queue.pop("b") == episode("b", 2)
    assert not queue and queue.pop("b") is None


# -- hardening: wall-clock limit, output folder checks and lock, unreadable records, scenario names ----------
def test_hung_agent_episode_becomes_an_error_naming_the_limit(events: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    # The limit is generous for the fake env's episodes (0.1 s) even on a loaded machine: only case 1 hangs.
    monkeypatch.setenv(CRASH, "hang:1")
    spec = RunSpec(members="hazard", agent=CRASHING_AGENT, scenarios="parked_cars", cases=[0, 1, 2], workers=1, episode_timeout=10,
                   out=tmp_path / "out")
    summary = run_benchmark(spec)
    assert [error["episode"] for error in summary.errors] == ["parked_cars/case1_rep0"]
    error = _record(tmp_path / "out", "parked_cars", 1)["error"]
    assert "EpisodeTimeout: the episode exceeded its wall-clock limit of 10 s (--episode-timeout)" in error
    assert "time.sleep(3600)" in error  # the traceback shows where the agent hung
    assert summary.rows[0].episodes == 2  # the same worker went on with case 2


def test_hung_agent_episode_on_ray_becomes_an_error_naming_the_limit(events: Path, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'dos-reasonnet[ray]')")
    tests_dir = str(Path(__file__).resolve().parent)  # Ray workers import this module (see the Ray test above)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [tests_dir, os.environ.get("PYTHONPATH")])))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv(CRASH, "hang:1")
    spec = RunSpec(members="hazard", agent=CRASHING_AGENT, scenarios="parked_cars", cases=[0, 1], workers=2, episode_timeout=5,
                   backend="ray", out=tmp_path / "out")
    if ray.is_initialized():
        ray.shutdown()
    try:
        summary = run_benchmark(spec)
    finally:
        ray.shutdown()
    assert [error["episode"] for error in summary.errors] == ["parked_cars/case1_rep0"]
    assert "wall-clock limit of 5 s" in _record(tmp_path / "out", "parked_cars", 1)["error"]


def test_agent_deaf_to_the_alarm_is_killed_a_little_after_the_limit(events: Path, tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CRASH, "deaf:0")
    spec = RunSpec(members="hazard", agent=CRASHING_AGENT, scenarios="parked_cars", cases=[0, 1], workers=1, episode_timeout=6,
                   out=tmp_path / "out")
    started = time.monotonic()
    summary = run_benchmark(spec)
    assert time.monotonic() - started < 3600  # the deaf agent sleeps for an hour
    assert [error["episode"] for error in summary.errors] == ["parked_cars/case0_rep0"]
    error = _record(tmp_path / "out", "parked_cars", 0)["error"]
    assert "wall-clock limit of 6 s (--episode-timeout); its worker did not stop and was killed" in error
    assert summary.rows[0].episodes == 1  # a fresh worker ran case 1


@pytest.mark.parametrize("timeout", ["0", "-1", "nan", "inf"])
def test_episode_timeout_must_be_positive_and_finite(events: Path, timeout: str, capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--episode-timeout", timeout])
    assert "episode_timeout must be a number of seconds > 0" in capsys.readouterr().err


def _refused_before_any_episode(events: Path, out: str, capsys) -> str:
    assert main(["--agent", "constant-speed", "--scenarios", "parked_cars", "--cases", "0", "--out", out]) == 2
    err = capsys.readouterr().err
    assert not _resets(events) and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_out_that_is_a_file_is_refused_in_one_line(events: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "taken").write_text("not a folder")
    assert "is a file, not a folder" in _refused_before_any_episode(events, str(tmp_path / "taken"), capsys)
    err = _refused_before_any_episode(events, str(tmp_path / "taken" / "sub"), capsys)
    assert "cannot write to output folder" in err and "Not a directory" in err


def test_unwritable_out_is_refused_in_one_line(events: Path, capsys) -> None:
    try:
        os.mkdir("/sys/dos-bench-out")
    except OSError:  # as expected: /sys refuses new folders, even to root
        pass
    else:
        os.rmdir("/sys/dos-bench-out")
        pytest.skip("/sys takes new folders here: no unwritable place to test with")
    assert "cannot write to output folder" in _refused_before_any_episode(events, "/sys/dos-bench-out", capsys)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused_in_one_line(events: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "ro").mkdir(mode=0o555)
    err = _refused_before_any_episode(events, str(tmp_path / "ro"), capsys)
    assert "cannot write to output folder" in err and "Permission denied" in err


def _hold_lock(folder: Path) -> subprocess.Popen:
    """A process holding `folder`'s lock until it is killed."""
    code = ("import sys, time; from dos_envs.plumbing.process import lock_folder\n"
            "with lock_folder(sys.argv[1]):\n    print('locked', flush=True); time.sleep(3600)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    return holder


def test_out_held_by_a_live_run_is_refused_and_a_dead_runs_lock_does_not_block(events: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    holder = _hold_lock(out)
    spec = dict(agent="constant-speed", scenarios="parked_cars", cases=[0], workers=1, out=out)
    try:
        with pytest.raises(RunError, match=rf"{out} is in use by another run \(pid {holder.pid}: "):
            run_benchmark(RunSpec(members="hazard", **spec))
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert not _resets(events)
    assert run_benchmark(RunSpec(members="hazard", **spec)).ran == 1  # the killed holder's lock went with it


def test_record_that_is_a_json_list_is_run_again(events: Path, tmp_path: Path) -> None:
    spec = dict(agent="constant-speed", scenarios="parked_cars", cases=[0, 1], workers=1, out=tmp_path / "out")
    run_benchmark(RunSpec(members="hazard", **spec))
    path = tmp_path / "out" / "episodes" / "parked_cars" / "case0_rep0.json"
    path.write_text("[1, 2, 3]\n")
    again = run_benchmark(RunSpec(members="hazard", **spec))
    assert (again.ran, again.skipped, again.errors) == (1, 1, [])
    assert _record(tmp_path / "out", "parked_cars", 0)["agent"] == "constant-speed"


def test_scenarios_are_accepted_by_env_id_and_its_name() -> None:
    spec = RunSpec(members="hazard", scenarios="ParkedCars,dos/LeftTurn-v0,dos_envs:dos/SuddenBrake-v0,red_light_runner",
                   cases=[5], video="ParkedCars:5,dos/LeftTurn-v0:5")
    assert spec.scenarios == ("parked_cars", "left_turn", "sudden_brake", "red_light_runner")
    assert spec.video == ("parked_cars:5", "left_turn:5")
    with pytest.raises(ValueError, match="unknown scenario 'Parked'"):
        RunSpec(members="hazard", scenarios="Parked")
