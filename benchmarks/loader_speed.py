"""Loader speed: clips/s and frames/s of `ClipDataset` through a `DataLoader` with N workers.

Run: `python benchmarks/loader_speed.py [--root data/] [--workers 2] [--render true] [--seconds 20]`.
Without --root it first collects a small dataset from the toy environment into a temporary root. With
--render the sensors (5 cameras + LiDAR, `dos_envs.sensors.SensorSuite`) are re-rendered in the loader
workers from the stored scenes, as in training; --render false measures the shard reading alone.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from torch.utils.data import DataLoader  # noqa: E402

from experts.dataset.args import parse_args  # noqa: E402
from experts.dataset.collect import Args as CollectArgs, collect  # noqa: E402
from experts.dataset.torch_dataset import ClipDataset, SensorRenderer  # noqa: E402


@dataclass
class Args:
    """Measure how fast training clips load."""

    root: str = field(default="", metadata={"help": "a collected dataset (default: collect a toy one)"})
    workers: int = field(default=2, metadata={"help": "DataLoader workers"})
    batch_size: int = field(default=4, metadata={"help": "clips per batch"})
    clip_len: int = field(default=20, metadata={"help": "frames per clip (the cpu config: 12 burn-in + 8 supervised)"})
    render: bool = field(default=True, metadata={"help": "re-render the sensors in the loader workers"})
    seconds: float = field(default=20.0, metadata={"help": "how long to measure (after the first batch)"})


def measure(args: Args, root: str) -> None:
    dataset = ClipDataset(root, clip_len=args.clip_len, render=SensorRenderer() if args.render else None)
    loader = DataLoader(dataset, batch_size=args.batch_size, shuffle=True, num_workers=args.workers,
                        persistent_workers=args.workers > 0)
    clips, start = 0, None
    while start is None or time.perf_counter() - start < args.seconds:
        for batch in loader:
            if start is None:  # exclude worker start-up
                start = time.perf_counter()
                continue
            clips += len(batch["start"])
            if time.perf_counter() - start >= args.seconds:
                break
    seconds = time.perf_counter() - start
    keys = ", ".join(k for k in batch if k in ("front", "lidar", "bev_map", "occupancy"))
    print(f"{len(dataset)} clips of {args.clip_len} frames ({keys}), {args.workers} workers, "
          f"render={args.render}")
    print(f"clips/s  {clips / seconds:8.1f}")
    print(f"frames/s {clips * args.clip_len / seconds:8.1f}")


def main() -> None:
    args = parse_args(Args)
    if args.root:
        measure(args, args.root)
        return
    with tempfile.TemporaryDirectory() as root:
        collect(CollectArgs(out=root, scenarios="parked_cars", episodes=4, env_factory="experts.dataset.toy:make_toy_env",
                            expert="experts.dataset.toy:ToyExpert", env_config=json.dumps({"episode_steps": 100})))
        measure(args, root)


if __name__ == "__main__":
    main()
