"""Training speed on this machine: frames/s per model config and stage, and the loaders' frames/s beside it.

    python diagnostics/train_speed.py                       # tiny, cpu, small; synthetic batches, 2 threads
    python diagnostics/train_speed.py --root data/          # also the stage-1 loader (sensors re-rendered)
                                                           # and, if a feature cache exists, the stage-2 loader

A training step is what `dos-train` does: forward, the full loss, backward, gradient clip, AdamW step.
Stage 1 runs on single frames with the camera/LiDAR sizes of configs/train/cpu_stage1.yaml; stage 2 on
clips of burn_in + loss_frames supervised frames (configs/train/cpu_stage2.yaml's), from cached perception
features (`cache_features: true`, the shipped recipe) or, with --uncached, also from raw observations (frozen
perception recomputed every step: slow with the `cpu` memory's 80-frame burn-in). Frames/s count supervised
frames.
"""
from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from dos_envs.plumbing.cli import option, parse_args  # noqa: E402
from dos_envs.sensors.config import resolve_config  # noqa: E402
from reasonnet_agent import ReasonNet, get_config, reasonnet_loss  # noqa: E402
from reasonnet_agent.synthetic import synthetic_labels, synthetic_observation  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SENSORS = resolve_config(yaml.safe_load((REPO / "configs/train/cpu_stage1.yaml").read_text())["sensors"])
LOSS_FRAMES = yaml.safe_load((REPO / "configs/train/cpu_stage2.yaml").read_text())["loss_frames"]


def timed_steps(model, make_outputs, targets, cfg, iters: int) -> float:
    opt = torch.optim.AdamW(model.param_groups(1e-4, 1e-4, 0.07))
    times = []
    for _ in range(iters + 1):  # the first step warms up allocators and is not timed
        start = time.perf_counter()
        loss, _ = reasonnet_loss(make_outputs(), targets, cfg)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 10.0)
        opt.step()
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])


def observation(lead: tuple[int, ...]) -> dict[str, torch.Tensor]:
    return synthetic_observation(lead, front=SENSORS["front"]["width"], side=SENSORS["left"]["width"],
                                 points=SENSORS["lidar"]["points"])


def stage1_fps(name: str, batch: int, iters: int) -> float:
    cfg = get_config(name)
    model = ReasonNet(cfg, stage=1).train()
    obs = observation((batch, 1))
    return batch / timed_steps(model, lambda: model(obs), synthetic_labels(cfg, (batch, 1)), cfg, iters)


def stage2_fps(name: str, batch: int, loss_frames: int, iters: int, cached: bool) -> float:
    cfg = get_config(name)
    model = ReasonNet(cfg, stage=2).train()
    t = cfg.burn_in + loss_frames
    obs = observation((batch, t))
    targets = synthetic_labels(cfg, (batch, loss_frames))
    if cached:
        with torch.no_grad():
            flat = {k: v.flatten(0, 1) for k, v in model.prepare(obs, leading_dims=2).items()}
            feats = model.perception(flat)
        feats = feats.map(torch.clone)
        run = lambda: model(obs, burn_in=cfg.burn_in, features=feats)  # noqa: E731
    else:
        run = lambda: model(obs, burn_in=cfg.burn_in)  # noqa: E731
    return batch * loss_frames / timed_steps(model, run, targets, cfg, iters)


def loader_fps(dataset, batch: int, workers: int, seconds: float, frames_per_item: int) -> float:
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch, shuffle=False, num_workers=workers)
    items, start = 0, None
    for b in loader:
        if start is None:
            start = time.perf_counter()
            continue
        items += len(b["start"])
        if time.perf_counter() - start > seconds:
            break
    return items * frames_per_item / (time.perf_counter() - start)


@dataclass
class Args:
    """Training frames/s per model config and stage, and the loaders' frames/s."""

    configs: list[str] = option(help="model configs to time (reasonnet_agent/configs/<name>.yaml)",
                                default_factory=lambda: ["tiny", "cpu", "small"])
    threads: int = option(2, "torch threads")
    batch: int = option(16, "clips per training step")
    loss_frames: int = option(LOSS_FRAMES, "stage 2: supervised frames per clip after the burn-in")
    uncached: bool = option(False, "stage 2 from raw observations too (perception recomputed every step)")
    iters: int = option(3, "timed steps per config and stage (after one untimed)")
    root: str = option("", "a collected dataset, to time the loaders ('': none)")
    workers: int = option(1, "loader worker processes")
    seconds: float = option(15.0, "how long each loader is timed")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch}; cameras "
          f"{SENSORS['front']['width']}^2 / {SENSORS['left']['width']}^2, {SENSORS['lidar']['points']} LiDAR points")
    print(f"\n{'config':7s} {'stage 1':>9s} {'stage 2':>9s} {'stage 2 cached':>15s}   (supervised frames/s)")
    for name in args.configs:
        s1 = stage1_fps(name, args.batch, args.iters)
        s2 = stage2_fps(name, args.batch, args.loss_frames, args.iters, cached=False) if args.uncached else float("nan")
        s2c = stage2_fps(name, args.batch, args.loss_frames, args.iters, cached=True)
        print(f"{name:7s} {s1:9.1f} {s2:9.1f} {s2c:15.1f}")
    if args.root:
        from reasonnet_agent.data import FeatureClips, clip_dataset

        print(f"\nloaders on {args.root}, {args.workers} worker(s), frames/s")
        ds = clip_dataset(args.root, "train", 8, 1, 1, SENSORS)
        print(f"  stage 1 (sensors re-rendered)  {loader_fps(ds, args.batch, args.workers, args.seconds, 1):8.1f}")
        caches = sorted((Path(args.root) / "feature_cache").glob("*"), key=lambda p: len(list(p.iterdir())))
        if caches:  # the most complete cache (dos-train writes one per perception checkpoint)
            burn_in = get_config("cpu").burn_in
            clips = FeatureClips(clip_dataset(args.root, "train", 8, burn_in + args.loss_frames, args.loss_frames, None,
                                              lead=burn_in, label_frames=args.loss_frames), caches[-1])
            print(f"  stage 2 (cached features)      {loader_fps(clips, args.batch, args.workers, args.seconds, args.loss_frames):8.1f}")


if __name__ == "__main__":
    main()
