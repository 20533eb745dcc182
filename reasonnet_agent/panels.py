"""What ReasonNet predicted at one step, as `dos-dashboard` panels (the paper's Fig. 5).

Every panel is drawn as the dashboard draws the labels beside it: forward up, the ego's left on the left (the
grids of `bev_grid.py` flipped on both axes). The memory panel shows, for one BEV cell (the dashboard passes
the hidden hazard's position), the readout's attention over each memory frame's cells, oldest frame first; the
recall panel (`memory_object_map`), the object heat the memory brings back to this frame's grid.
"""
from __future__ import annotations

import numpy as np
import torch

from dos_envs.simulation.scene import LightState

from .bev_grid import ego_to_cell
from .config import ReasonNetConfig

WAYPOINT_RGB = (0, 255, 255)
FOCUS_RGB = (0, 255, 0)


def _shown(grid: np.ndarray) -> np.ndarray:
    """(rows = x, cols = y) -> forward up, left on the left."""
    return grid[::-1, ::-1]


def _cell(point: np.ndarray, cfg: ReasonNetConfig, cell: float) -> tuple[int, int] | None:
    """(row, col) of an ego-frame point in a grid of `cell`-metre cells over the BEV extent, None outside."""
    row, col = ego_to_cell(torch.tensor(float(point[0])), torch.tensor(float(point[1])), cfg.bev_back,
                           cfg.bev_w * cfg.bev_resolution, cell)
    rows, cols = round(cfg.bev_h * cfg.bev_resolution / cell), round(cfg.bev_w * cfg.bev_resolution / cell)
    return (int(row), int(col)) if 0 <= row < rows and 0 <= col < cols else None


def _heat_rgb(heat: np.ndarray) -> np.ndarray:
    grey = (np.clip(heat, 0.0, 1.0) * 200).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=-1)


def prediction_panels(out: dict[str, torch.Tensor], cfg: ReasonNetConfig, attention: torch.Tensor | None,
                      focus: np.ndarray | None, recalled: torch.Tensor | None = None) -> dict[str, np.ndarray]:
    """out: one frame's outputs (batch 1); attention: the temporal module's (1, F, N, N) weights or None;
    focus: an ego-frame (x, y) point for the attention panel and the recall panel's mark; recalled: the memory's
    recalled object heat (1, 1, H, W) or None. Title -> image."""
    panels: dict[str, np.ndarray] = {}
    bev = out["bev_map"][0, 0].float().numpy()  # (H, W) object probability
    image = _heat_rgb(bev)
    for x, y in out["waypoints"][0].float().numpy():
        cell = _cell(np.array([x, y]), cfg, cfg.bev_resolution)
        if cell is not None:
            image[cell] = WAYPOINT_RGB
    if focus is not None and (cell := _cell(focus, cfg, cfg.bev_resolution)) is not None:
        image[cell] = FOCUS_RGB
    light = torch.softmax(out["light_logits"][0].float(), -1).numpy()
    stop = float(torch.sigmoid(out["stop_logit"].float().reshape(-1)[0]))
    state = LightState(int(light.argmax())).name.lower()
    panels[f"prediction: BEV + waypoints, light {state} {light.max():.2f}, stop {stop:.2f}"] = _shown(image)
    if "occupancy" in out:
        occupancy = out["occupancy"][0].float().numpy()  # (T_f, H, W)
        panels["prediction: occupancy +0.5..+2 s"] = np.concatenate([_shown(o) for o in occupancy], axis=1)
    if recalled is not None:
        image = _heat_rgb(recalled[0, 0].float().numpy())
        if focus is not None and (cell := _cell(focus, cfg, cfg.bev_resolution)) is not None:
            image[cell] = FOCUS_RGB
        panels["memory: recalled object heat"] = _shown(image)
    if attention is not None and focus is not None:
        cell = _cell(focus, cfg, cfg.bev_resolution * cfg.feature_stride)
        if cell is not None:
            query = cell[0] * cfg.grid_w + cell[1]
            frames = attention[0, :, query].float().numpy()  # (F, N)
            maps = [_shown(f.reshape(cfg.grid_h, cfg.grid_w) / max(float(f.max()), 1e-9)) for f in frames]
            gap = np.full((cfg.grid_h, 1), np.nan)
            strip = np.concatenate([m for pair in zip(maps, [gap] * len(maps)) for m in pair][:-1], axis=1)
            panels[f"memory attention, hazard cell {cell}, old to new"] = strip
    return panels
