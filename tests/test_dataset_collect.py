"""The collector end to end on the toy environment: resume after SIGKILL, worker-count and backend invariance."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import asdict
from pathlib import Path

import pytest

from dos_envs.plumbing.files import file_sha256
from dos_envs.plumbing.process import lock_folder
from experts.dataset.collect import Args, check_args, collect, episode_specs
from experts.dataset.collect import main as collect_main
from experts.dataset.index import INDEX_NAME, read_index

REPO = Path(__file__).resolve().parents[1]


def toy_args(out, **kw) -> Args:
    config = {"episode_steps": 25, **kw.pop("env_config", {})}
    return Args(out=str(out), scenarios="parked_cars,red_light_runner", episodes=3, cases="1", noise_rate=0.05,
                env_factory="experts.dataset.toy:make_toy_env", expert="experts.dataset.toy:ToyExpert",
                env_config=json.dumps(config), **kw)


def as_argv(args: Args) -> list[str]:
    return [f"--{k.replace('_', '-')}={v}" for k, v in asdict(args).items() if v is not None]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted single-worker run."""
    root = tmp_path_factory.mktemp("reference")
    collect(toy_args(root))
    return root


def assert_same_dataset(root: Path, reference: Path) -> None:
    assert (root / INDEX_NAME).read_text() == (reference / INDEX_NAME).read_text()
    for e in read_index(root):  # and the shards really are what the index says
        assert file_sha256(root / e["path"]) == e["sha256"]
    assert sorted(p.name for p in (root / "shards").rglob("*")) == sorted(
        p.name for p in (reference / "shards").rglob("*"))


def test_reference_run_has_every_episode(reference):
    names = [e["name"] for e in read_index(reference)]
    assert names == ["parked_cars-c01-r0000", "parked_cars-p000000", "parked_cars-p000001", "parked_cars-p000002",
                     "red_light_runner-c01-r0000", "red_light_runner-p000000", "red_light_runner-p000001",
                     "red_light_runner-p000002"]
    assert all(e["frames"] == 25 for e in read_index(reference))


def test_rerun_is_a_no_op(reference):
    before = {p: p.stat().st_mtime_ns for p in (reference / "shards").rglob("*.npz")}
    index = collect(toy_args(reference))
    assert len(index) == 8
    assert {p: p.stat().st_mtime_ns for p in (reference / "shards").rglob("*.npz")} == before


def test_two_workers_give_the_identical_dataset(reference, tmp_path):
    collect(toy_args(tmp_path, workers=2))
    assert_same_dataset(tmp_path, reference)


def test_sigkill_then_rerun_equals_uninterrupted_run(reference, tmp_path):
    slow = toy_args(tmp_path, env_config={"step_delay": 0.01})  # ~0.3 s per episode
    cmd = [sys.executable, "-m", "experts.dataset.collect", *as_argv(slow)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    index = tmp_path / INDEX_NAME
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if index.exists() and len(index.read_text().splitlines()) >= 3:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list(tmp_path.rglob("*.npz")))
    assert 3 <= done < 8, f"the kill should land mid-way, found {done} shards"
    subprocess.run(cmd, cwd=REPO, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert not list(tmp_path.rglob("*.tmp"))
    # the delay is a content setting (stored in each shard), so the uninterrupted run uses it too
    uninterrupted = tmp_path.parent / f"{tmp_path.name}-uninterrupted"
    collect(Args(**{**asdict(slow), "out": str(uninterrupted)}))
    assert_same_dataset(tmp_path, uninterrupted)


def test_ray_backend_gives_the_identical_dataset(reference, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'dos-reasonnet[ray]'): "
                                            "the Ray backend is not tested")
    try:
        collect(toy_args(tmp_path, workers=2, backend="ray"))
    finally:
        ray.shutdown()
    assert_same_dataset(tmp_path, reference)


@pytest.mark.slow
def test_real_parked_cars_episode_with_the_privileged_expert(tmp_path):
    """Integration with the DOS simulator and the expert (skipped until both import)."""
    import gymnasium as gym

    pytest.importorskip("experts.expert", reason="experts.expert (PrivilegedExpert) does not exist yet")
    try:
        gym.make("dos/ParkedCars-v0").close()
    except Exception as e:  # the environments are being written concurrently
        pytest.skip(f"dos/ParkedCars-v0 cannot be built: {e!r}")
    index = collect(Args(out=str(tmp_path), scenarios="parked_cars", episodes=1, cases="0"))
    assert len(index) == 2 and all(e["frames"] > 10 for e in index.values())
    from experts.dataset.torch_dataset import ClipDataset

    item = ClipDataset(tmp_path)[0]
    assert item["bev_map"][:, 0].amax() == 1.0  # parked cars are in view


# -- hardening: resume verifies shards, repeated index lines, argument checks, the folder lock -----------------
def _corrupt(path: Path, where: str) -> None:
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        members = {info.filename: info for info in zf.infolist()}
        directory = zf.start_dir
    if where == "truncated":
        del data[len(data) // 2:]
    elif where == "empty":
        data.clear()
    else:
        if where.startswith("zipdir"):  # the central directory's first header: its CRC field, or "made by"
            offset = directory + (16 if where == "zipdir_crc" else 4)
        else:  # the middle of a member's compressed data
            info = members[f"{where}.npy"]
            offset = info.header_offset + 30 + len(info.filename) + info.compress_size // 2
        data[offset] ^= 0x40
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("indexed", [True, False], ids=["indexed", "unindexed"])
@pytest.mark.parametrize("where", ["bev_map", "actor_position", "meta", "zipdir_crc", "zipdir_version", "truncated",
                                   "empty"])
def test_resume_collects_a_corrupt_shard_again(reference, tmp_path, where, indexed):
    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    entry = read_index(tmp_path)[3]
    _corrupt(tmp_path / entry["path"], where)
    if not indexed:  # as a collector killed between writing the shard and indexing it leaves it
        index = tmp_path / INDEX_NAME
        index.write_text("".join(line + "\n" for line in index.read_text().splitlines() if entry["name"] not in line))
    collect(toy_args(tmp_path))
    assert_same_dataset(tmp_path, reference)


def test_a_repeated_index_line_counts_once(reference, tmp_path, capsys):
    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    index = tmp_path / INDEX_NAME
    lines = index.read_text().splitlines()
    index.write_text("\n".join([*lines, lines[0], lines[2]]) + "\n")
    entries = read_index(tmp_path)
    assert sorted(entries, key=lambda e: e["name"]) == read_index(reference)  # each episode once
    collect_main(["stats", "--out", str(tmp_path)])
    repeated = capsys.readouterr().out
    collect_main(["stats", "--out", str(reference)])
    assert repeated == capsys.readouterr().out and "episodes 8," in repeated


@pytest.mark.parametrize("argv, message", [
    (["--episodes", "-1"], "--episodes must be an integer >= 0, got -1"),
    (["--case-repeats", "-3"], "--case-repeats must be an integer >= 1, got -3"),
    (["--workers", "0"], "--workers must be an integer >= 1, got 0"),
    (["--noise-rate", "5"], "--noise-rate must be a number in [0.0, 1.0], got 5.0"),
    (["--noise-rate", "nan"], "--noise-rate must be a number in [0.0, 1.0], got nan"),
    (["--noise-steer", "-1"], "--noise-steer must be a number >= 0.0, got -1.0"),
    (["--cases", "eval"], "--cases must be 'train' or a comma list of train cases [0, 1, 2, 3, 4], got 'eval'"),
    (["--cases", "7"], "cases [7] are eval-split cases"),
    (["--scenarios", "nowhere"], "--scenarios: unknown scenario 'nowhere'; valid: parked_cars (dos/ParkedCars-v0)"),
    (["--env-config", "not json"], "--env-config is not valid JSON"),
    (["--env-config", "[1]"], "--env-config must be a JSON object"),
    (["--env-config", '{"max_speed": -5}'], "--env-config: config 'max_speed' must be a number in (0.0, 50.0], got -5"),
    (["--env-config", '{"sensors": {"enabled": "false"}}'], "config 'sensors.enabled' must be true or false"),
    (["--expert", "experts.nowhere:Expert"], "--expert or --env-factory cannot be loaded"),
    (["--ray-address", "auto"], "--ray-address needs --backend ray"),
    (["--sensors-from", str(Path(__file__).parents[1] / "configs" / "train" / "cpu_stage2.yaml")], "has no `sensors` section"),
    (["--sensors-from", "nowhere.yaml"], "--sensors-from: cannot read nowhere.yaml"),
])
def test_bad_arguments_are_refused_in_one_line_before_anything_is_written(tmp_path, capsys, argv, message):
    out = tmp_path / "data"
    assert collect_main(["--out", str(out), "--episodes", "1", "--scenarios", "parked_cars", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dos-collect: error: ") and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_corrected_command_runs_after_a_refused_one(tmp_path):
    args = toy_args(tmp_path / "data")
    assert collect_main(as_argv(Args(**{**asdict(args), "env_config": "not json"}))) == 2
    assert collect_main(as_argv(args)) == 0
    assert len(read_index(tmp_path / "data")) == 8


def test_out_that_is_a_file_or_held_by_another_collector_is_refused(reference, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert collect_main(as_argv(toy_args(tmp_path / "file"))) == 2
    assert capsys.readouterr().err.strip() == f"dos-collect: error: output folder {tmp_path / 'file'} is a file, not a folder"
    with lock_folder(reference):
        assert collect_main(as_argv(toy_args(reference))) == 2
    assert f"{reference} is in use by another run (pid {os.getpid()}" in capsys.readouterr().err


def test_scenarios_by_env_id_or_its_name():
    specs = episode_specs(Args(scenarios="ParkedCars,dos/RedLightRunner-v0", episodes=1))
    assert [s.scenario for s in specs] == ["parked_cars", "red_light_runner"]


def test_a_non_privileged_demonstrator_brakes_only_after_a_cue_its_sensors_saw(tmp_path):
    """The CPU recipe's demonstrator (`tracking+social`, README "Training ReasonNet") is collected like the
    expert. In #4 its first brake comes no earlier than the first hard braking of a truck the sensors see, so
    the label has a cause in the observation history; the privileged expert, which knows the hidden runner,
    starts slowing 1.8 s before that in this case."""
    import numpy as np

    from dos_envs.simulation.scene import ActorKind

    index = collect(Args(out=str(tmp_path), scenarios="red_light_runner", episodes=0, cases="0",
                         noise_rate=0.0, expert="experts.baselines:TrackingSocialAgent"))
    assert json.loads((tmp_path / "dataset.json").read_text())["expert"] == "experts.baselines:TrackingSocialAgent"
    (entry,) = index.values()
    z = np.load(tmp_path / entry["path"])
    offsets, dt = z["actor_offsets"], float(np.diff(z["time"][:2])[0])
    seen_speed: dict[int, float] = {}
    first_cue = None
    for t in range(len(z["speed"])):
        rows = slice(offsets[t], offsets[t + 1])
        for k, kind, v, visible in zip(z["actor_id"][rows], z["actor_kind"][rows], z["actor_velocity"][rows],
                                       z["actor_visible"][rows]):
            speed = float(np.hypot(*v))
            if kind == ActorKind.TRUCK and visible:
                if first_cue is None and (seen_speed.get(int(k), speed) - speed) / dt > 2.5:
                    first_cue = t
                seen_speed[int(k)] = speed
    brakes = np.flatnonzero(z["expert_action"][:, 0] < -0.05)
    assert first_cue is not None and len(brakes) > 0
    assert brakes[0] >= first_cue


def test_twins_are_collected_beside_their_originals_with_the_same_seeds():
    specs = episode_specs(Args(scenarios="parked_cars", episodes=2, cases="0", twins=True))
    originals, twins = [s for s in specs if not s.twin], [s for s in specs if s.twin]
    assert len(originals) == len(twins) == 3
    assert [t.name for t in twins] == [o.name + "-twin" for o in originals]
    assert all(t.seeds(7) == o.seeds(7) for o, t in zip(originals, twins))  # the same scene and the same noise
    with pytest.raises(ValueError, match="no counterfactual twins"):
        episode_specs(Args(scenarios="town", episodes=1, twins=True))


def test_sensors_from_a_train_config_decide_what_the_demonstrator_sees():
    import yaml

    config = Path(__file__).parents[1] / "configs" / "train" / "cpu_stage1.yaml"
    args = Args(out="unused", scenarios="parked_cars", episodes=1, sensors_from=str(config))
    check_args(args)
    rig = yaml.safe_load(config.read_text())["sensors"]
    assert json.loads(args.env_config) == {"sensors": {"enabled": False, **rig}}  # what dataset.json records
