"""The collector end to end on the toy environment: resume after SIGKILL, worker-count and backend invariance."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest

from experts.dataset.collect import Args, collect
from experts.dataset.index import INDEX_NAME, read_index
from experts.dataset.shard import file_sha256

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
