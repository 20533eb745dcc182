"""ReasonNet speed on this machine: parameter counts and streaming ms/frame (training: train_speed.py).

    python diagnostics/model_speed.py                 # tiny and small, 2 threads
    python diagnostics/model_speed.py --configs paper --frames 3

Inputs are synthetic tensors with the env's default observation shapes (front 224^2, other cameras
128^2, 16384 LiDAR points).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import torch

from dos_envs.plumbing.cli import option, parse_args
from reasonnet_agent import ReasonNet, get_config
from reasonnet_agent.synthetic import synthetic_observation


def count(params) -> str:
    return f"{sum(p.numel() for p in params) / 1e6:.2f}M"


def streaming_ms(name: str, frames: int) -> float:
    """Median ms/frame of `step` after the memory bank is full (T_s + T_l frames stored)."""
    cfg = get_config(name)
    model = ReasonNet(cfg).eval()
    warmup = cfg.memory_every * (cfg.max_memory_frames + 1) + 2
    clip = synthetic_observation((warmup + frames,))
    model.reset()
    times = []
    for t in range(warmup + frames):
        start = time.perf_counter()
        model.step({k: v[t] for k, v in clip.items()})
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times[warmup:])


def agent_ms(frames: int, threads: int) -> float:
    """Median ms of `ReasonNetAgent.act` (model step + controller) with the shipped checkpoint, memory full,
    on synthetic observations of the checkpoint's sensor sizes."""
    from reasonnet_agent.agent import ReasonNetAgent

    agent = ReasonNetAgent(threads=threads)
    cams, cfg = agent.sensors, agent.model.cfg
    warmup = cfg.memory_every * (cfg.max_memory_frames + 1) + 2
    clip = synthetic_observation((warmup + frames,), front=cams["front"]["width"], side=cams["left"]["width"],
                                 points=cams["lidar"]["points"], focus=(cams["focus"]["height"], cams["focus"]["width"]))
    agent.reset()
    times = []
    for t in range(warmup + frames):
        obs = {k: v[t].numpy() for k, v in clip.items()}
        start = time.perf_counter()
        agent.act(obs, {})
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times[warmup:])


@dataclass
class Args:
    """Parameter counts and streaming inference speed of ReasonNet configs."""

    configs: list[str] = option(help="model configs to time (reasonnet_agent/configs/<name>.yaml)",
                                default_factory=lambda: ["tiny", "cpu", "small"])
    threads: int = option(2, "torch threads")
    frames: int = option(30, "timed frames per config (after the memory bank is full)")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(Args, argv, description=__doc__)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")

    print("\nparameters (total | stage 1 trains | stage 2 trains)")
    for name in ("paper", "small", "cpu", "tiny"):
        model = ReasonNet(get_config(name))
        stage1, stage2 = ([p for m in model.stage_modules(s) for p in m.parameters()] for s in (1, 2))
        print(f"  {name:6s} {count(model.parameters()):>8s} | {count(stage1):>8s} | {count(stage2):>8s}")

    print("\nstreaming inference (batch 1, memory full, ms/frame)")
    for name in args.configs:
        print(f"  {name:6s} {streaming_ms(name, args.frames):7.1f}")

    print(f"\nReasonNetAgent.act, shipped reasonnet_agent/weights/cpu.pt (model + controller, ms/step): "
          f"{agent_ms(args.frames, args.threads):.1f}")


if __name__ == "__main__":
    main()
