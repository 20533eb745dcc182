"""Synthetic observations and targets with the shapes of the env and its labels, for tests and benchmarks."""

from __future__ import annotations

import math

import torch

from dos_envs.contract import NUM_LIGHT_STATES
from dos_envs.labels import BEV_CHANNELS

from .config import ReasonNetConfig
from .losses import Targets


def synthetic_observation(
    leading: tuple[int, ...], front: int = 224, side: int = 128, points: int = 16384, seed: int = 0,
    focus: tuple[int, int] | None = None,
) -> dict[str, torch.Tensor]:
    """Random observation dict with leading dims `leading` (e.g. (B,) or (B, T)); square cameras, the focus view
    `focus` = (height, width) pixels when given (else `side` square)."""
    g = torch.Generator().manual_seed(seed)

    def image(size: int | tuple[int, int]) -> torch.Tensor:
        h, w = (size, size) if isinstance(size, int) else size
        return torch.randint(0, 256, (*leading, h, w, 3), dtype=torch.uint8, generator=g)

    def lidar() -> torch.Tensor:
        return torch.rand(*leading, points, 4, generator=g) * torch.tensor([60.0, 60.0, 4.0, 1.0]) - torch.tensor([25.0, 30.0, 2.0, 0.0])

    def lidar_mask() -> torch.Tensor:
        return (torch.rand(*leading, points, generator=g) < 0.9).to(torch.int8)

    points_now = lidar()
    return {
        "front": image(front),
        **{name: image(side) for name in ("left", "right", "rear")},
        "focus": image(focus or side),
        "lidar": points_now,
        "lidar_mask": lidar_mask(),
        "speed": torch.rand(*leading, 1, generator=g) * 8,
        "command": torch.randint(0, 4, leading, generator=g),
        "target_point": torch.rand(*leading, 2, generator=g) * torch.tensor([30.0, 10.0]) - torch.tensor([0.0, 5.0]),
        # a pose somewhere in a town, heading anywhere (rad)
        "ego_pose": torch.rand(*leading, 3, generator=g) * torch.tensor([400.0, 400.0, 2 * math.pi]) - torch.tensor([200.0, 200.0, math.pi]),
        "lidar_past": lidar(),  # read by models with lidar_past_frames only (a dataset's earlier sweep)
        "lidar_mask_past": lidar_mask(),
    }


def synthetic_labels(cfg: ReasonNetConfig, leading: tuple[int, ...], objects: int = 3, seed: int = 0) -> Targets:
    """Random targets: Gaussian heat peaks with box targets at their centres, blob occupancy,
    straight-ish expert waypoints and random signs; every step valid."""
    g = torch.Generator().manual_seed(seed)
    h, w, steps = cfg.bev_h, cfg.bev_w, cfg.future_steps
    n = int(torch.tensor(leading).prod()) if leading else 1
    rows, cols = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    bev = torch.zeros(n, BEV_CHANNELS, h, w)
    occupancy = torch.zeros(n, steps, h, w)
    for i in range(n):
        centres = torch.stack([torch.randint(2, h - 2, (objects,), generator=g), torch.randint(2, w - 2, (objects,), generator=g)], 1)
        for r, c in centres.tolist():
            heat = torch.exp(-((rows - r) ** 2 + (cols - c) ** 2) / 2.0)
            bev[i, 0] = torch.maximum(bev[i, 0], heat)
            heading = float(torch.rand(1, generator=g)) * 6.28 - 3.14
            box = torch.rand(4, generator=g) * torch.tensor([1.0, 1.0, 5.0, 2.0])
            bev[i, 1:, r, c] = torch.cat([box, torch.tensor([math.sin(heading), math.cos(heading)]), torch.rand(1, generator=g) * 8])
            for t in range(steps):
                occupancy[i, t, max(r - 2 + t, 0) : r + 1 + t, max(c - 1, 0) : c + 2] = 1.0
    speed = torch.rand(n, 1, generator=g) * 4 + 1
    waypoints = torch.stack([speed * 0.5 * (t + 1) * torch.tensor([1.0, 0.05]) for t in range(steps)], dim=1)
    valid = torch.ones(*leading, steps, dtype=torch.bool)
    return Targets(
        waypoints=waypoints.view(*leading, steps, 2),
        waypoint_valid=valid,
        bev_map=bev.view(*leading, BEV_CHANNELS, h, w),
        occupancy=occupancy.view(*leading, steps, h, w),
        future_valid=valid.clone(),
        light_state=torch.randint(0, NUM_LIGHT_STATES, leading, generator=g),
        stop_sign=torch.randint(0, 2, leading, generator=g),
    )
