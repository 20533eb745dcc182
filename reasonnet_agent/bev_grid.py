"""The one place that fixes the BEV grid convention shared by inputs, labels and losses.

Ego frame: x forward, y left (metres). The grid has H rows and W columns at `resolution` metres:
    row = floor((x + H_b) / resolution)          x in [-H_b, H * resolution - H_b)
    col = floor((y + W * resolution / 2) / resolution)   y in [-W/2, W/2) metres
so row 0 is the rearmost strip and column 0 the rightmost one. Tensors are laid out (..., H, W) =
(..., row, col), matching the labels of dos_envs/labels.py ("row index = x cell, col = y cell").
"""

from __future__ import annotations

import torch


def ego_to_cell(x: torch.Tensor, y: torch.Tensor, back: float, width_m: float, cell: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer (row, col) of ego-frame points for a grid of `cell`-metre cells (may be out of range)."""
    row = torch.floor((x + back) / cell).long()
    col = torch.floor((y + width_m / 2) / cell).long()
    return row, col


def cell_centre(row: torch.Tensor, col: torch.Tensor, back: float, width_m: float, cell: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Ego-frame (x, y) of the centre of cell (row, col)."""
    return (row + 0.5) * cell - back, (col + 0.5) * cell - width_m / 2


def ego_to_sample_grid(xy: torch.Tensor, back: float, height_m: float, width_m: float) -> torch.Tensor:
    """Map ego (..., 2) points to `F.grid_sample` coordinates (align_corners=False) of a (H, W) map.

    grid_sample wants (u, v) with u indexing the last axis (columns = y) and v the rows (= x),
    both in [-1, 1] across the map's extent.
    """
    u = (xy[..., 1] + width_m / 2) / width_m * 2 - 1
    v = (xy[..., 0] + back) / height_m * 2 - 1
    return torch.stack([u, v], dim=-1)
