"""dos-train end to end on a tiny collected dataset: the real-batch adapter through both stages, the
burn-in, the optimiser groups, checkpoints and --resume after SIGKILL, 2-process DDP, clear errors."""
from __future__ import annotations

import dataclasses
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from dos_envs.contract import NUM_LIGHT_STATES
from dos_envs.labels import BEV_CHANNELS
from experts.dataset.collect import Args, collect
from experts.dataset.index import read_index
from reasonnet_agent import ReasonNet, get_config
from reasonnet_agent.checkpoint import CheckpointError, check_sensors, load_model, read_checkpoint
from reasonnet_agent.data import DatasetError, balance_lights_at_rest, clip_dataset, to_model
from reasonnet_agent.losses import Targets, reasonnet_loss
from reasonnet_agent.build import build_model
from reasonnet_agent.train import build_trainer, main
from reasonnet_agent.train_config import load_train_config

REPO = Path(__file__).resolve().parents[1]
SENSORS = {"front": {"width": 48, "height": 48}, **{n: {"width": 32, "height": 32} for n in ("left", "right", "rear", "focus")},
           "lidar": {"points": 1024, "channels": 8, "azimuth_steps": 128}}


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """Toy-env episodes of 40 frames: 4 procedural per scenario (number 0 is validation with val_every=4)."""
    out = tmp_path_factory.mktemp("train_data")
    collect(Args(out=str(out), scenarios="parked_cars,left_turn", episodes=4, noise_rate=0.05,
                 env_factory="experts.dataset.toy:make_toy_env", expert="experts.dataset.toy:ToyExpert",
                 env_config=json.dumps({"episode_steps": 40})))
    return out


def config_file(tmp: Path, root: Path, **kw) -> Path:
    values = {"model": "tiny", "sensors": SENSORS, "data": str(root), "out": str(tmp / "run"), "epochs": 2,
              "warmup_epochs": 0.5, "batch_size": 4, "lr_reference_batch": 4, "val_every": 4, "workers": 0,
              "threads": 1, "log_every": 1, "checkpoint_every": 2, "loss_frames": 3, "frame_stride": 4, **kw}
    path = tmp / f"train_{len(list(tmp.glob('train_*.yaml')))}.yaml"
    path.write_text(yaml.safe_dump(values))
    return path


@pytest.fixture(scope="module")
def stage1(root, tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("stage1")
    main(["--config", str(config_file(tmp, root, max_steps=0, epochs=1))])
    return tmp / "run" / "model.pt"


def losses(run: Path) -> dict[int, float]:
    with open(run / "train.csv") as f:
        return {int(r["step"]): float(r["loss"]) for r in csv.DictReader(f) if r.get("loss")}


def test_a_real_batch_goes_through_both_stages_and_the_loss(root):
    cfg = get_config("tiny")
    burn_in, loss_frames = cfg.burn_in, 3
    ds = clip_dataset(root, "train", 4, burn_in + loss_frames, loss_frames, SENSORS)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    obs, targets = to_model(batch, burn_in)
    b, t, tf, h, w = 2, burn_in + loss_frames, cfg.future_steps, cfg.bev_h, cfg.bev_w
    assert obs["front"].shape == (b, t, 48, 48, 3) and obs["left"].shape == (b, t, 32, 32, 3)
    assert obs["lidar"].shape == (b, t, 1024, 4) and obs["lidar_mask"].shape == (b, t, 1024)
    assert obs["speed"].shape == (b, t, 1) and obs["command"].shape == (b, t) and obs["target_point"].shape == (b, t, 2)
    # the pose the env observes: the stored ego position and heading
    torch.testing.assert_close(obs["ego_pose"], torch.cat([batch["ego_position"], batch["ego_heading"][..., None]], -1).float())
    n = loss_frames
    assert targets.waypoints.shape == (b, n, tf, 2) and targets.waypoint_valid.shape == (b, n, tf)
    assert targets.bev_map.shape == (b, n, BEV_CHANNELS, h, w) and targets.occupancy.shape == (b, n, tf, h, w)
    assert targets.occupancy_hidden.shape == (b, n, tf, h, w) and targets.occupancy_hidden.dtype == torch.bool
    assert targets.light_state.shape == (b, n) and targets.stop_sign.shape == (b, n)
    model = ReasonNet(cfg, stage=1).train()
    obs1, targets1 = to_model({k: v[:, :1] if torch.is_tensor(v) and v.dim() >= 2 else v for k, v in batch.items()})
    out = model(obs1)
    assert {k: tuple(v.shape) for k, v in out.items()} == {
        "waypoints": (b, 1, tf, 2), "bev_map": (b, 1, BEV_CHANNELS, h, w), "light_logits": (b, 1, NUM_LIGHT_STATES),
        "stop_logit": (b, 1)}
    loss, _ = reasonnet_loss(out, targets1, cfg)
    loss.backward()
    model.set_stage(2)
    out = model(obs, burn_in=burn_in)
    assert out["occupancy"].shape == (b, n, tf, h, w) and out["waypoints"].shape == (b, n, tf, 2)
    loss, terms = reasonnet_loss(out, targets, cfg)
    assert set(terms) == {"waypoints", "bev", "sign", "occupancy", "consistency"} and torch.isfinite(loss)
    loss.backward()


def test_burn_in_fills_the_memory_and_matches_streaming(root):
    """The loss frames after a burn-in read the memory streaming inference has after the same frames."""
    cfg = get_config("tiny")
    ds = clip_dataset(root, "train", 4, cfg.burn_in + 2, 2, SENSORS)
    obs, _ = to_model(torch.utils.data.default_collate([ds[0]]), cfg.burn_in)
    torch.manual_seed(0)
    model = ReasonNet(cfg, stage=2).eval()
    with torch.no_grad():
        clip = model(obs, burn_in=cfg.burn_in)
    model.reset()
    streamed = [model.step({k: v[0, i] for k, v in obs.items()}) for i in range(cfg.burn_in + 2)]
    assert len(model.memory.short) == cfg.short_term_frames and model.memory.long_term_frames() == cfg.long_term_frames
    for i in range(2):
        torch.testing.assert_close(clip["occupancy"][:, i], streamed[cfg.burn_in + i]["occupancy"], atol=1e-5, rtol=1e-4)
    paper = get_config("paper")
    assert paper.burn_in == 12  # tau = 2, T_s = 4, T_l = 2: the first long-term cells appear at frame 8


def test_optimiser_groups_scale_lr_with_batch_and_keep_norms_and_biases_out_of_decay(root, tmp_path):
    run = build_trainer(load_train_config(str(config_file(tmp_path, root)), ["batch_size=2", "lr=0.004", "lr_image_backbone=0.002"]))
    groups = {g["name"]: g for g in run.optimizer.param_groups}
    assert groups["rest"]["base_lr"] == pytest.approx(0.004 * 2 / 4) and groups["image_backbone"]["base_lr"] == pytest.approx(0.002 * 2 / 4)
    names = {id(p): n for n, p in run.model.named_parameters()}
    no_decay = [names[id(p)] for g in run.optimizer.param_groups if g["weight_decay"] == 0 for p in g["params"]]
    decay = [names[id(p)] for g in run.optimizer.param_groups if g["weight_decay"] > 0 for p in g["params"]]
    assert any(n.endswith(".bias") for n in no_decay) and any("norm" in n or ".1.weight" in n for n in no_decay)
    assert all(not n.endswith(".bias") for n in decay) and "perception.sensor_embed" in no_decay
    schedule = run.schedule
    assert [schedule.lr_factor(s) for s in (0, schedule.warmup_steps - 1)] == pytest.approx([1 / schedule.warmup_steps, 1.0])
    assert schedule.lr_factor(schedule.total_steps - 1) < 0.05


def test_stage2_checkpoint_rebuilds_the_model_and_names_a_sensor_mismatch(root, stage1, tmp_path):
    main(["--config", str(config_file(tmp_path, root, stage=2, init=str(stage1), epochs=1))])
    model, meta = load_model(tmp_path / "run" / "model.pt")
    assert meta["stage"] == 2 and model.cfg == get_config("tiny") and meta["dataset"]["index_sha256"]
    val = json.loads((tmp_path / "run" / "val.json").read_text())
    assert {"waypoint_ade_m", "bev_detection_ap", "occupancy_ap_occluded_2.0s", "light_accuracy"} <= set(val)
    check_sensors(meta, SENSORS)
    with pytest.raises(CheckpointError, match=r"front.width: trained 48, the environment 224"):
        check_sensors(meta, {})
    main(["eval", "--checkpoint", str(tmp_path / "run" / "model.pt"), "--untrained", "--json", str(tmp_path / "eval.json")])
    columns = json.loads((tmp_path / "eval.json").read_text())
    assert list(columns) == ["run/model.pt", "untrained"]
    assert columns["run/model.pt"]["frames"] == columns["untrained"]["frames"] == val["frames"]
    assert columns["run/model.pt"]["waypoint_ade_m"] == pytest.approx(val["waypoint_ade_m"])
    main(["plot", "--run", str(tmp_path / "run")])
    assert (tmp_path / "run" / "curves.png").stat().st_size > 10_000
    # a stage-2 checkpoint continues with new modules: every trained weight kept, only the new ones fresh
    trained = model.state_dict()
    config = str(config_file(tmp_path, root, stage=2, init=str(tmp_path / "run" / "model.pt"), out=str(tmp_path / "more")))
    grown, _ = build_model(load_train_config(config, ["model_overrides.motion_lag=2", "model_overrides.plan_reads_reasoning=true"]))
    new = {k for k in grown.state_dict() if k not in trained}
    assert new and all(k.startswith(("temporal.motion.", "plan_readout.")) for k in new)
    assert all(torch.equal(grown.state_dict()[k], v) for k, v in trained.items())
    no_memory = ["model_overrides.short_term_frames=0", "model_overrides.long_term_frames=0"]
    for overrides, message in ((no_memory, "dropped"), (["model_overrides.key_dim=4"], "change a trained module")):
        with pytest.raises(CheckpointError, match=message):
            build_model(load_train_config(config, overrides))


def test_stage2_with_model_overrides_keeps_every_stage1_module_of_its_init(root, stage1, tmp_path):
    """Stage 2 reads stage 1's BEV map (the motion cue, the object recall): a run whose model_overrides add modules
    must start from all of stage 1's weights, its heads included, not only the perception and the waypoint GRU."""
    trained, _ = load_model(stage1)
    config = str(config_file(tmp_path, root, stage=2, init=str(stage1)))
    grown, _ = build_model(load_train_config(config, ["model_overrides.memory_object_map=true"]))
    for mine, theirs in zip(grown.stage_modules(1), trained.stage_modules(1)):
        assert all(torch.equal(v, theirs.state_dict()[k]) for k, v in mine.state_dict().items())


@pytest.mark.parametrize("override", ["lidar_detail_channels=3", "lidar_past_frames=2"])
def test_a_perception_option_is_cached_for_stage_2_and_gives_the_losses_of_an_uncached_run(root, tmp_path, override):
    """The feature cache renders what the perception reads (the detail map; the earlier sweep of every frame)
    as the uncached clips do: the same losses."""
    for run in ("s1", "cached_True", "cached_False"):
        (tmp_path / run).mkdir()
    main(["--config", str(config_file(tmp_path / "s1", root, max_steps=0, epochs=1)), f"model_overrides.{override}"])
    init = str(tmp_path / "s1" / "run" / "model.pt")
    runs = {}
    for cached in (True, False):
        tmp = tmp_path / f"cached_{cached}"
        main(["--config", str(config_file(tmp, root, stage=2, init=init, epochs=1, cache_features=cached))])
        runs[cached] = losses(tmp / "run")
    assert runs[True] and runs[True] == pytest.approx(runs[False], rel=1e-4)
    model, _ = load_model(tmp_path / "cached_True" / "run" / "model.pt")
    key, value = override.split("=")
    assert getattr(model.cfg, key) == int(value)  # stage 2 keeps stage 1's perception config
    if key == "lidar_detail_channels":
        details = [np.load(f) for f in (root / "feature_cache").glob("*/*/detail.npy")]
        assert details and all(d.shape[1:] == (3, model.cfg.bev_h, model.cfg.bev_w) for d in details)


def test_a_clip_holds_the_sweep_past_frames_before_each_frame_and_none_before_the_first(root):
    k = 2
    ds = clip_dataset(root, "train", 4, 3, 1, SENSORS, past_frames=k)
    first, later = ds[0], ds[k + 1]  # clips of episode 0 starting at frames 0 and k + 1
    assert (first["lidar_past"][:k] == 0).all() and (first["lidar_mask_past"][:k] == 0).all()
    torch.testing.assert_close(first["lidar_past"][k], first["lidar"][0])  # LiDAR alone renders the same sweep
    torch.testing.assert_close(later["lidar_mask_past"][0], first["lidar_mask"][1])
    torch.testing.assert_close(later["lidar_past"][0], first["lidar"][1])
    assert {"front", "lidar"} <= set(later) and "front_past" not in later


def test_resume_after_sigkill_gives_the_same_losses(root, stage1, tmp_path):
    config = config_file(tmp_path, root, stage=2, init=str(stage1), epochs=3, checkpoint_every=1)
    main(["--config", str(config), "out=" + str(tmp_path / "straight")])
    reference = losses(tmp_path / "straight")
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "reasonnet_agent.train", "train", "--config", str(config), f"out={out}"]  # named; below, the default
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "train.csv").exists() or len(losses(out) if (out / "train.csv").exists() else {}) < 3:
        time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert max(losses(out)) < max(reference)
    main(["--config", str(config), f"out={out}", "--resume"])
    resumed = losses(out)
    assert sorted(resumed) == sorted(reference)
    for step, value in reference.items():
        assert resumed[step] == pytest.approx(value, rel=1e-5, abs=1e-6), step


def test_a_run_stopped_by_max_steps_writes_its_model_and_a_resume_finishes_it(root, tmp_path):
    """max_steps ends a run as asked: model.pt is the model at that step (last.pt's), and --resume with the full
    schedule goes on from there and rewrites it with the finished model."""
    config = str(config_file(tmp_path, root, epochs=1, max_steps=2))
    main(["--config", config])
    run = tmp_path / "run"
    stopped, meta = load_model(run / "model.pt")
    last = read_checkpoint(run / "checkpoints" / "last.pt")
    assert meta["step"] == last["step"] == 2 and meta["epoch"] == last["epoch"] == 0
    assert stopped.state_dict().keys() == last["model"].keys()
    assert all(torch.equal(v, last["model"][k]) for k, v in stopped.state_dict().items())
    main(["--config", config, "max_steps=0", "--resume"])
    finished, meta = load_model(run / "model.pt")
    steps = max(losses(run))
    assert steps > 2 and meta["step"] == steps and meta["epoch"] == 1
    assert any(not torch.equal(v, stopped.state_dict()[k]) for k, v in finished.state_dict().items())


def _ddp_worker(rank: int, world: int, config: str, out: str, port: int) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    from reasonnet_agent.distributed import init_distributed

    dist = init_distributed()
    run = build_trainer(load_train_config(config, [f"out={out}"]), dist)
    run.fit()
    torch.save({n: p.detach().clone() for n, p in run.model.named_parameters() if p.requires_grad}, Path(out) / f"params{rank}.pt")
    torch.distributed.destroy_process_group()


def test_two_ddp_processes_agree_with_each_other_and_with_one_process(root, stage1, tmp_path):
    config = config_file(tmp_path, root, stage=2, init=str(stage1), epochs=1, max_steps=3, val_every=4)
    main(["--config", str(config), f"out={tmp_path / 'single'}"])
    port = 29500 + os.getpid() % 1000
    torch.multiprocessing.spawn(_ddp_worker, args=(2, str(config), str(tmp_path / "ddp"), port), nprocs=2)
    p0, p1 = (torch.load(tmp_path / "ddp" / f"params{r}.pt") for r in (0, 1))
    assert all(torch.equal(p0[n], p1[n]) for n in p0)
    single, ddp = losses(tmp_path / "single"), losses(tmp_path / "ddp")
    assert sorted(single) == sorted(ddp) == [1, 2, 3]
    for step in single:
        assert ddp[step] == pytest.approx(single[step], rel=1e-4), step


def test_ablations_train_each_variant_drive_it_and_resume_without_redoing_anything(root, stage1, tmp_path, capsys):
    config = config_file(tmp_path, root, stage=2, init=str(stage1), epochs=1)
    out = tmp_path / "ablations"
    argv = ["ablations", "--config", str(config), "--out", str(out), "--variants", "full,no-global", "--nproc", "1",
            "--workers", "1", "--scenarios", "parked_cars", "--cases", "5"]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    first = capsys.readouterr().out
    assert "[1/2] full seed 0: training" in first and "[2/2] no-global seed 0: training" in first
    no_global, _ = load_model(out / "no-global" / "seed0" / "train" / "model.pt")
    assert not no_global.cfg.use_global_reasoning and no_global.cfg.short_term_frames == get_config("tiny").short_term_frames
    for variant in ("full", "no-global"):
        record = json.loads((out / variant / "seed0" / "bench" / "episodes" / "parked_cars" / "case5_rep0.json").read_text())
        assert record["error"] is None and record["metrics"]["duration_s"] > 0
    table = (out / "ablations.md").read_text().splitlines()
    assert table[0].startswith("| variant | setting | seeds | pair SR #1") and len(table) == 4
    assert table[2].startswith("| `full` |") and table[2].endswith("| 63 | 73 | 80 | 70 |") and "| 1 |" in table[2]
    assert "| - |" in table[3]  # no occupancy head, no occluded AP
    stamp = (out / "full" / "seed0" / "train" / "model.pt").stat().st_mtime_ns
    with pytest.raises(SystemExit):
        main(argv)
    again = capsys.readouterr().out
    assert "[1/2] full seed 0: trained" in again and "training" not in again
    assert (out / "full" / "seed0" / "train" / "model.pt").stat().st_mtime_ns == stamp
    assert (out / "ablations.md").read_text().splitlines() == table
    # the memory-wipe row drives full's model with its memory emptied every frame, and trains nothing
    with pytest.raises(SystemExit):
        main([*argv[:6], "full,memory-wipe", *argv[7:]])
    wiped = capsys.readouterr().out
    assert "[2/2] memory-wipe seed 0: trained" in wiped and "training" not in wiped
    assert (out / "memory-wipe" / "seed0" / "bench" / "episodes" / "parked_cars" / "case5_rep0.json").is_file()
    assert (out / "ablations.md").read_text().splitlines()[3].endswith("| – | – | – | – |")
    with pytest.raises(SystemExit) as e:
        main([*argv[:4], str(tmp_path / "elsewhere"), argv[5], "memory-wipe", *argv[7:]])
    assert e.value.code == 2 and "run the full variant first" in capsys.readouterr().err
    # the key=value overrides reach every variant (here the stage 1 of a config that names none); a model put in place by
    # hand, without its val.json, is validated: the same metrics as its training's last validation
    (out / "full" / "seed0" / "train" / "val.json").unlink()
    bare = config_file(tmp_path, root, stage=2, init="nowhere.pt", epochs=1)
    with pytest.raises(SystemExit):
        main(["ablations", "--config", str(bare), f"init={stage1}", *argv[3:]])
    assert "[1/2] full seed 0: dos-train eval" in capsys.readouterr().out
    assert (out / "ablations.md").read_text().splitlines() == table
    # a second training seed: seed 0 is kept, seed 1 trained with it, and the cells become mean ± std over both
    with pytest.raises(SystemExit):
        main([*argv[:6], "full", "--seeds", "0,1", *argv[7:]])
    seeds = capsys.readouterr().out
    assert "[1/2] full seed 0: trained" in seeds and "[2/2] full seed 1: training" in seeds
    assert load_model(out / "full" / "seed1" / "train" / "model.pt")[1]["train_config"]["seed"] == 1
    row = (out / "ablations.md").read_text().splitlines()[2]
    assert row.startswith("| `full` |") and "| 2 |" in row and " ± " in row
    # a new stage 1 (here: one perception weight changed) does not meet the variants trained on the old one
    state = torch.load(stage1, weights_only=True)  # a checkpoint is tensors and plain data
    state["model"]["perception.sign_query"] = state["model"]["perception.sign_query"] + 1.0
    torch.save(state, tmp_path / "other_stage1.pt")
    other = config_file(tmp_path, root, stage=2, init=str(tmp_path / "other_stage1.pt"), epochs=1)
    with pytest.raises(SystemExit) as e:
        main(["ablations", "--config", str(other), *argv[3:]])
    assert e.value.code == 2
    assert "trained on another stage 1" in capsys.readouterr().err
    del state["model"]["perception.sign_query"]  # a stage 1 of another architecture
    torch.save(state, tmp_path / "other_stage1.pt")
    with pytest.raises(SystemExit) as e:
        main(["ablations", "--config", str(other), *argv[3:]])
    assert e.value.code == 2 and "perception.sign_query differs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["ablations", "--config", str(config), "--variants", "full,no-memory"])
    assert e.value.code == 2 and "unknown variant(s) ['no-memory']" in capsys.readouterr().err
    for seeds in ("0,0", "1,b"):
        with pytest.raises(SystemExit) as e:
            main(["ablations", "--config", str(config), "--seeds", seeds])
        assert e.value.code == 2 and "--seeds must be" in capsys.readouterr().err


def error_of(args: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_bad_inputs_stop_with_one_clear_message(root, tmp_path, capsys):
    config = str(config_file(tmp_path, root))
    assert "does not exist" in error_of(["--config", config, f"data={tmp_path / 'nowhere'}"], capsys)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "index.jsonl").write_text("")
    assert "is empty" in error_of(["--config", config, f"data={empty}"], capsys)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(root, corrupt)
    shard = corrupt / read_index(corrupt)[1]["path"]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    message = error_of(["--config", config, f"data={corrupt}"], capsys)
    assert "corrupt" in message and str(shard) in message
    assert "unknown train config key(s) ['learning_rate']" in error_of(["--config", config, "learning_rate=1"], capsys)
    assert "epochs must be of type int, got 'two'" in error_of(["--config", config, "epochs=two"], capsys)
    assert load_train_config(config, ["lr=5e-4"]).lr == 5e-4  # YAML reads 5e-4 as a string
    assert "stage 2 starts from a stage-1 checkpoint" in error_of(["--config", config, "stage=2"], capsys)
    assert "no checkpoint at" in error_of(["--config", config, "stage=2", f"init={tmp_path / 'none.pt'}"], capsys)
    assert "unknown sensor config key 'front.pixels'" in error_of(["--config", config, "sensors.front.pixels=3"], capsys)
    assert "bev_label='bev'" in error_of(["--config", config, "bev_label=bev"], capsys)


def test_clips_without_their_burn_ins_dense_labels_give_the_same_targets(root):
    def first_batch(**kw):
        return next(iter(torch.utils.data.DataLoader(clip_dataset(root, "train", 4, 6, 6, None, **kw), batch_size=3)))

    full, cut = first_batch(), first_batch(label_frames=2)
    for field in dataclasses.fields(Targets):
        torch.testing.assert_close(getattr(to_model(cut, 4)[1], field.name), getattr(to_model(full, 4)[1], field.name))
    with pytest.raises(ValueError, match="burn_in=3 supervises 3"):
        to_model(cut, 3)


def test_the_bev_label_option_picks_the_visible_actors_map(root):
    batch = next(iter(torch.utils.data.DataLoader(clip_dataset(root, "train", 4, 1, 1, None), batch_size=4)))
    _, visible = to_model(batch, bev_label="bev_map_visible")
    torch.testing.assert_close(visible.bev_map, batch["bev_map_visible"].float())
    without = {k: v for k, v in batch.items() if k != "bev_map_visible"}
    with pytest.raises(DatasetError, match="no 'bev_map_visible' label"):
        to_model(without, bev_label="bev_map_visible")


def test_balancing_the_lights_at_rest_gives_as_many_green_frames_at_rest_as_red_ones():
    """An expert's episode in miniature: 60 frames at rest under red, 6 at rest under green, 30 moving under
    green. Stage 1 takes every 3rd frame (20 red at rest, 2 green); the balance adds the other 4 green frames
    at rest and repeats them up to 20, and leaves every other clip as it was."""
    import numpy as np

    from dos_envs.simulation.scene import LightState

    class Shard:
        arrays = {"light_state": np.array([LightState.RED] * 60 + [LightState.GREEN] * 36),
                  "speed": np.array([0.0] * 66 + [3.0] * 30)}

    class Clips:
        entries = [{}]
        clips = np.array([(0, t) for t in range(0, 96, 3)])

        def shard(self, episode):
            return Shard()

    ds = Clips()
    before = ds.clips.copy()
    balance_lights_at_rest(ds)
    assert (ds.clips[: len(before)] == before).all()
    added = ds.clips[len(before):, 1]
    assert ((added >= 60) & (added < 66)).all()  # only green frames at rest were added
    green_at_rest = int(((ds.clips[:, 1] >= 60) & (ds.clips[:, 1] < 66)).sum())
    assert green_at_rest == 20 == int((ds.clips[:, 1] < 60).sum())
    assert set(added.tolist()) == set(range(60, 66))  # every green frame at rest, not only the strided two


def test_a_demonstrator_seeing_through_another_rig_than_the_models_is_named():
    from dos_envs.sensors.config import resolve_config
    from reasonnet_agent.data import demonstrator_rig_differences

    rig = {"focus": {"width": 176, "height": 128}, "lidar": {"points": 4096}}
    seen = {"expert": "experts.baselines:TrackingSocialAgent", "env_config": json.dumps({"sensors": {"enabled": False, **rig}})}
    assert demonstrator_rig_differences(seen, resolve_config(rig)) == []
    assert demonstrator_rig_differences({**seen, "env_config": "{}"}, resolve_config(rig)) == ["focus.width", "lidar.points"]
    privileged = {**seen, "expert": "experts.expert:PrivilegedExpert", "env_config": "{}"}
    assert demonstrator_rig_differences(privileged, resolve_config(rig)) == []  # it sees everything anyway
