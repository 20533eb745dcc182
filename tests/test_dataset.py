"""Dataset building blocks: shard format, recorder, noise, index, clip dataset (on the toy environment)."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from dos_envs.labels import build_labels
from dos_envs.simulation.scene import ActorKind, Actors, RoadMap, Scene
from experts.dataset.collect import Args, ControlNoise, collect, parse_cases
from experts.dataset.index import INDEX_NAME, read_index, reconcile
from experts.dataset.recorder import EpisodeRecorder, clean_horizon
from experts.dataset.shard import Shard, ShardError, pack_scenes, unpack_scene, write_shard
from experts.dataset.stats import dataset_stats, format_stats
from experts.dataset.torch_dataset import ClipDataset

CLIP_LEN = 12

TOY = dict(env_factory="experts.dataset.toy:make_toy_env", expert="experts.dataset.toy:ToyExpert",
           env_config=json.dumps({"episode_steps": 30}))


def toy_args(out, **kw) -> Args:
    return Args(out=str(out), scenarios="parked_cars,left_turn", episodes=2, **{**TOY, **kw})


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    collect(toy_args(root, cases="0", noise_rate=0.1))
    return root


def make_scenes(n: int) -> list[Scene]:
    scenes = []
    for t in range(n):
        rows = [dict(id=1, kind=ActorKind.CAR, position=(10.0 + t, 2.0), velocity=(10.0, 0.0), length=4.6, width=1.9)]
        rows += [dict(id=2, kind=ActorKind.PEDESTRIAN, position=(20.0, 5.0 - 0.1 * t), length=0.5, width=0.5)] * (t % 2)
        scenes.append(Scene(t / 10, np.array([0.8 * t, 0.0]), 0.01 * t, np.array([8.0, 0.0]),
                            actors=Actors.from_rows(rows)))
    return scenes


def test_scenes_round_trip_with_ragged_actors():
    scenes = make_scenes(5)
    packed = pack_scenes(scenes)
    np.testing.assert_array_equal(packed["actor_offsets"], [0, 1, 3, 4, 6, 7])
    for t, s in enumerate(scenes):
        back = unpack_scene(packed, t)
        assert back.time == s.time and back.ego_heading == s.ego_heading
        for name, value in s.actors.__dict__.items():
            np.testing.assert_array_equal(getattr(back.actors, name), value)


def test_shard_is_atomic_deterministic_and_random_access(tmp_path):
    arrays = {"time": np.arange(5.0), "x": np.random.default_rng(0).normal(size=(5, 3))}
    sha1 = write_shard(tmp_path / "a.npz", arrays, {"name": "a"})
    sha2 = write_shard(tmp_path / "b.npz", arrays, {"name": "a"})
    assert sha1 == sha2  # same content -> same bytes (fixed zip timestamps, sorted members)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temp file left
    shard = Shard(tmp_path / "a.npz")
    assert shard.meta == {"name": "a"} and len(shard) == 5
    np.testing.assert_array_equal(shard.arrays["x"][3], arrays["x"][3])
    with np.load(tmp_path / "a.npz") as npz:  # readable by plain numpy
        np.testing.assert_array_equal(npz["x"], arrays["x"])


def test_failed_write_leaves_no_file(tmp_path):
    with pytest.raises(ValueError, match="Object arrays"):
        write_shard(tmp_path / "a.npz", {"time": np.arange(3.0), "bad": np.array([object()])}, {})
    assert list(tmp_path.iterdir()) == []


def test_recorder_labels_match_build_labels():
    scenes = make_scenes(30)
    rec = EpisodeRecorder()
    for t, s in enumerate(scenes):
        rec.add({"scene": s, "command": 3, "target_point": (30.0, 0.0), "light_state": t % 4, "stop_sign": t > 20},
                np.array([0.1, 0.0]), np.array([0.1, 0.2 * (t == 3)]), t == 3)
    arrays = rec.finish(RoadMap.blank(-10, 10, -10, 10))
    assert arrays["bev_map"].shape == (30, 8, 50, 50) and arrays["occupancy"].shape == (30, 4, 50, 50)
    for t in (0, 12, 29):
        ref = build_labels(scenes, t)
        for key in ("bev_map", "occupancy", "future_valid", "waypoints"):
            np.testing.assert_array_equal(arrays[key][t], ref[key])
    np.testing.assert_array_equal(arrays["light_state"][:5], [0, 1, 2, 3, 0])
    assert arrays["stop_sign"][21] == 1 and arrays["stop_sign"][20] == 0
    np.testing.assert_allclose(arrays["speed"], 8.0)
    assert arrays["noise_active"].sum() == 1 and arrays["executed_action"][3, 1] == pytest.approx(0.2)
    np.testing.assert_allclose(arrays["expert_action"][3], [0.1, 0.0])


def test_clean_horizon_masks_frames_whose_future_saw_noise():
    noise = np.zeros(50, bool)
    noise[30] = True
    clean = clean_horizon(noise, 10.0)
    # the waypoint at t + 20 depends on actions t .. t + 19: frame 10 is clean, 11..30 are not
    assert clean[:11].all() and not clean[11:31].any() and clean[31:].all()


def test_noise_bursts_are_seeded_bounded_and_ramped():
    def run(seed):
        noise = ControlNoise(np.random.default_rng(seed), rate=0.05, max_steps=15, std=(0.4, 0.4))
        return zip(*[(noise(np.array([0.9, 0.0], np.float32)), noise.active) for _ in range(500)])

    actions, active = (np.array(v) for v in run(1))
    again, _ = (np.array(v) for v in run(1))
    np.testing.assert_array_equal(actions, again)
    assert 0.05 < active.mean() < 0.6
    assert np.abs(actions).max() <= 1.0
    np.testing.assert_array_equal(actions[~active], np.tile([0.9, 0.0], ((~active).sum(), 1)).astype(np.float32))
    assert np.abs(actions[active, 1]).max() > 0.05
    assert np.abs(np.diff(actions[:, 1])).max() < 0.4  # ramps, not jumps


def test_eval_cases_are_refused():
    assert parse_cases("train") == [0, 1, 2, 3, 4] and parse_cases("1,3") == [1, 3]
    with pytest.raises(ValueError, match="eval-split"):
        parse_cases("4,5")
    with pytest.raises(ValueError):
        parse_cases("30")


def test_collected_dataset_index_and_stats(toy_root):
    entries = read_index(toy_root)
    assert [e["name"] for e in entries] == ["left_turn-c00-r0000", "left_turn-p000000", "left_turn-p000001",
                                            "parked_cars-c00-r0000", "parked_cars-p000000", "parked_cars-p000001"]
    assert all(e["frames"] == 30 for e in entries)
    assert entries[0]["case"] == 0 and entries[1]["case"] is None
    assert len({e["seed"] for e in entries if e["source"] == "procedural"}) == 4
    stats = dataset_stats(entries)
    assert stats["frames"] == 180 and stats["frames_by_scenario"][("left_turn", "case")] == 30
    assert sum(stats["commands"].values()) == 180 and sum(stats["light_states"].values()) == 180
    assert 0 < stats["noise_frames"] < 180
    text = format_stats(stats)
    assert "parked_cars" in text and "KiB/frame" in text and "straight" in text
    shard = Shard(toy_root / entries[3]["path"])
    assert shard.meta["case"] == 0 and shard.meta["settings"]["noise_rate"] == 0.1
    noisy = shard.arrays["noise_active"]
    assert not np.array_equal(shard.arrays["expert_action"][noisy], shard.arrays["executed_action"][noisy])
    np.testing.assert_array_equal(shard.arrays["expert_action"][~noisy], shard.arrays["executed_action"][~noisy])
    assert shard.roadmap.grid.any()
    visible = shard.arrays["actor_visible"]
    assert visible.shape == shard.arrays["actor_id"].shape
    ped_visible = visible[shard.arrays["actor_kind"] == ActorKind.PEDESTRIAN]
    assert ped_visible.any() and not ped_visible.all()


def test_settings_mismatch_is_refused(toy_root):
    with pytest.raises(ValueError, match="other settings"):
        collect(toy_args(toy_root, cases="0", noise_rate=0.2))


def test_clip_dataset_yields_consecutive_frames_with_labels(toy_root):
    ds = ClipDataset(toy_root, clip_len=CLIP_LEN, stride=3)
    assert len(ds) == 6 * len(range(0, 30 - CLIP_LEN + 1, 3))
    item = ds[len(ds) - 1]
    assert item["bev_map"].shape == (CLIP_LEN, 8, 50, 50) and item["occupancy"].shape == (CLIP_LEN, 4, 50, 50)
    assert item["waypoints"].shape == (CLIP_LEN, 4, 2) and item["expert_action"].shape == (CLIP_LEN, 2)
    times = item["time"].numpy()
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
    shard = ds.shard(item["episode"])
    np.testing.assert_array_equal(item["bev_map"][0].numpy(), shard.arrays["bev_map"][item["start"]])
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=0)))
    assert batch["occupancy"].shape == (4, CLIP_LEN, 4, 50, 50)


def test_clips_with_a_lead_start_before_their_episode_with_those_frames_absent(toy_root):
    ds = ClipDataset(toy_root, clip_len=CLIP_LEN, stride=4, lead=8)
    assert len(ds) == 6 * len(range(-8, 30 - CLIP_LEN + 1, 4))
    first = ds[0]
    assert first["start"] == -8 and first["present"].tolist() == [False] * 8 + [True] * 4
    shard = ds.shard(first["episode"])
    np.testing.assert_array_equal(first["speed"].numpy(), shard.arrays["speed"][np.maximum(np.arange(-8, 4), 0)])
    assert ds[1]["present"].tolist() == [False] * 4 + [True] * 8 and ds[2]["present"].all()
    with pytest.raises(ValueError, match="lead"):
        ClipDataset(toy_root, clip_len=4, lead=4)


def test_clips_with_label_frames_carry_their_dense_labels_for_those_last_frames_only(toy_root):
    full, cut = ClipDataset(toy_root, clip_len=CLIP_LEN)[3], ClipDataset(toy_root, clip_len=CLIP_LEN, label_frames=2)[3]
    assert cut["bev_map"].shape[0] == cut["occupancy"].shape[0] == 2 and cut["speed"].shape[0] == CLIP_LEN
    torch.testing.assert_close(cut["occupancy"], full["occupancy"][-2:])
    torch.testing.assert_close(cut["waypoints"], full["waypoints"])  # the small labels stay whole
    with pytest.raises(ValueError, match="label_frames"):
        ClipDataset(toy_root, clip_len=4, label_frames=5)


def test_clip_dataset_renders_sensors_from_scene_and_roadmap(toy_root):
    def render(scene, roadmap):
        ahead = roadmap.lookup(scene.ego_position + np.array([[5.0, 0.0]]))
        return {"n_actors": np.array([len(scene.actors)]), "ground_ahead": ahead}

    item = ClipDataset(toy_root, clip_len=4, render=render)[0]
    assert item["n_actors"].shape == (4, 1) and (item["n_actors"] == 4).all()
    assert (item["ground_ahead"] == 1).all()  # road


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_corrupt_shard_error_names_the_file(toy_root, tmp_path, damage):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(toy_root, root)
    entry = read_index(root)[0]
    path = root / entry["path"]
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        for i in range(len(data) // 3, len(data) // 3 + 64):
            data[i] ^= 0xFF
    path.write_bytes(bytes(data))
    ds = ClipDataset(root, clip_len=4)
    with pytest.raises(ShardError, match=str(path)):
        ds[0]
    with pytest.raises(ShardError, match=str(path)):
        ClipDataset(root, clip_len=4, verify=True)[0]


def test_reconcile_repairs_a_killed_collectors_leftovers(toy_root, tmp_path):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(toy_root, root)
    reference = (root / INDEX_NAME).read_text()
    lines = reference.splitlines(keepends=True)
    (root / INDEX_NAME).write_text("".join(lines[:2]) + lines[2][:40])  # torn append, 4 shards not indexed
    reconcile(root)
    assert (root / INDEX_NAME).read_text() == reference
    with zipfile.ZipFile(root / read_index(root)[0]["path"]) as zf:
        assert "meta.npy" in zf.namelist()
