"""Collector speed and size: frames/s per worker, bytes/frame, and what the paper's 2M frames would take.

Run: `python diagnostics/collect_speed.py [--scenarios all] [--episodes 2] [--workers 1]
[--expert experts.expert:PrivilegedExpert]`. Collects into a temporary root with the collector itself
(noise, labels, atomic shards: everything a real collection does), then extrapolates to `--target-frames`
on `--cores` cores assuming one worker per core. Also times the labels alone, to show their share.
Targets (issue): 2M frames in <= 50 GB and <= 24 h on 16 cores.
"""
from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from dos_envs import labels  # noqa: E402
from dos_envs.plumbing.cli import option, parse_args  # noqa: E402
from experts.dataset.collect import Args as CollectArgs, collect  # noqa: E402
from experts.dataset.shard import Shard  # noqa: E402


@dataclass
class Args:
    """Measure collection throughput and dataset size, and extrapolate to the paper's scale."""

    scenarios: str = option("all", "scenarios to collect")
    episodes: int = option(2, "procedural episodes per scenario")
    workers: int = option(1, "collector workers")
    expert: str = option(CollectArgs.expert, "module:class of the expert")
    env_factory: str = option(CollectArgs.env_factory, "module:function -> env")
    target_frames: int = option(2_000_000, "frames to extrapolate to")
    cores: int = option(16, "cores to extrapolate to (one worker each)")


def main() -> None:
    args = parse_args(Args, description=__doc__)
    with tempfile.TemporaryDirectory() as root:
        start = time.perf_counter()
        index = collect(CollectArgs(out=root, scenarios=args.scenarios, episodes=args.episodes,
                                    workers=args.workers, expert=args.expert, env_factory=args.env_factory))
        seconds = time.perf_counter() - start
        frames = sum(e["frames"] for e in index.values())
        nbytes = sum(e["bytes"] for e in index.values())
        shard = Shard(Path(root) / next(iter(index.values()))["path"])
        scenes = [shard.scene(t) for t in range(len(shard))]
        t0 = time.perf_counter()
        for t in range(len(scenes)):
            labels.build_labels(scenes, t)
        label_ms = (time.perf_counter() - t0) / len(scenes) * 1e3

    per_worker = frames / seconds / args.workers
    disk_gb = nbytes / frames * args.target_frames / 1e9
    hours = args.target_frames / (per_worker * args.cores) / 3600
    print(f"expert {args.expert}, scenarios {args.scenarios}: {len(index)} episodes, {frames} frames "
          f"in {seconds:.1f} s with {args.workers} worker(s)")
    print(f"frames/s per worker   {per_worker:8.1f}")
    print(f"labels                {label_ms:8.1f} ms/frame ({label_ms * per_worker / 10:.0f}% of a worker's time)")
    print(f"bytes/frame           {nbytes / frames:8.0f}")
    print(f"{args.target_frames / 1e6:g}M frames: disk {disk_gb:.1f} GB (target <= 50), "
          f"time on {args.cores} cores {hours:.1f} h (target <= 24)")


if __name__ == "__main__":
    main()
