"""Prediction heads: CenterPoint-style BEV map, dense grid maps, traffic signs, GRU waypoints."""

from __future__ import annotations

import math

import torch
from torch import nn

from dos_envs.contract import NUM_LIGHT_STATES
from dos_envs.labels import BEV_CHANNELS  # heat, offset x/y, length, width, heading sin/cos, speed

from ..config import ReasonNetConfig
from .common import grid_encoding, mlp, transformer_decoder


class GridHead(nn.Module):
    """Conv head on the (h, w) feature grid that predicts `out_channels` maps at the full (H, W) grid.

    With feature_stride s > 1 each feature cell predicts its s x s sub-cells (pixel shuffle), so the
    head is exact at s = 1 and adds no interpolation otherwise.
    """

    def __init__(self, dim: int, out_channels: int, stride: int, prior_channels: int = 0, prior: float = 0.1) -> None:
        super().__init__()
        out = nn.Conv2d(dim, out_channels * stride**2, 1)
        # Probability maps (the first `prior_channels`) start at a low prior, as in CenterNet, so
        # the sparse targets do not produce a huge initial loss. Pixel shuffle reads output map c
        # from conv channels [c * s^2, (c + 1) * s^2).
        nn.init.constant_(out.bias[: prior_channels * stride**2], math.log(prior / (1 - prior)))
        self.net = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.ReLU(inplace=True), out)
        self.shuffle = nn.PixelShuffle(stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.shuffle(self.net(x))


class BEVMapHead(GridHead):
    """One-stage CenterPoint head: (B, C, h, w) -> (B, 8, H, W) with channel 0 an object probability. With a
    LiDAR detail map (B, C_d, H, W) its convolution is added to the pixel-shuffled maps (before the sigmoid)."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__(cfg.dim, BEV_CHANNELS, cfg.feature_stride, prior_channels=1)
        c_d = cfg.lidar_detail_channels
        self.detail = nn.Sequential(nn.Conv2d(c_d, c_d, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(c_d, BEV_CHANNELS, 1)) if c_d else None

    def forward(self, x: torch.Tensor, detail: torch.Tensor | None = None) -> torch.Tensor:
        raw = super().forward(x)
        if self.detail is not None:
            raw = raw + self.detail(detail)
        return torch.cat([torch.sigmoid(raw[:, :1]), raw[:, 1:]], dim=1)


def cell_objectness(bev_map: torch.Tensor, stride: int) -> torch.Tensor:
    """Object probability per feature-grid cell: (B, 8, H, W) -> (B, h*w). A feature cell is an
    object if any of its stride x stride BEV cells is."""
    return nn.functional.max_pool2d(bev_map[:, :1], stride).flatten(1)


def centre_heat(heat: torch.Tensor, floor: float = 0.0) -> torch.Tensor:
    """(B, H, W) object heat -> the heat of the objects' centres (the 3 x 3 local maxima of at least `floor`), zero
    elsewhere: a van's Gaussian halo reaches the pedestrian standing at its end, and in the heat map itself outshines it."""
    return heat * ((heat == nn.functional.max_pool2d(heat[:, None], 3, 1, 1)[:, 0]) & (heat >= floor))


def hidden_now(recalled: torch.Tensor, heat: torch.Tensor, floor: float) -> torch.Tensor:
    """The recall (B, 1, H, W) where nothing is seen now: zero within 2 pixels of a centre of this frame's object heat
    (B, H, W) of at least `floor`, the recall elsewhere. A parked van in view is recalled and seen; a pedestrian it
    hides is recalled alone."""
    seen = nn.functional.max_pool2d((centre_heat(heat, floor) > 0).float()[:, None], 5, 1, 2)
    return recalled * (1.0 - seen)


class SignHead(nn.Module):
    """2-layer MLP traffic-sign classifier: light-state logits (B, 4) and stop-sign logit (B,)."""

    def __init__(self, cfg: ReasonNetConfig, in_dim: int) -> None:
        super().__init__()
        self.net = mlp([in_dim, cfg.dim, NUM_LIGHT_STATES + 1])

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(feat)
        return out[:, :-1], out[:, -1]


class WaypointGRU(nn.Module):
    """Single-layer GRU that auto-regressively emits T_f waypoints conditioned on the target point.

    Step t reads its waypoint-query feature, the previous waypoint and the target point and predicts
    the displacement to the next waypoint (so waypoints accumulate from the ego origin).
    """

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.cell = nn.GRUCell(cfg.dim + 4, cfg.dim)
        self.delta = nn.Linear(cfg.dim, 2)

    def forward(self, feats: torch.Tensor, target_point: torch.Tensor) -> torch.Tensor:
        """feats: (B, T_f, C); target_point: (B, 2) -> waypoints (B, T_f, 2) in the ego frame."""
        b, steps, c = feats.shape
        h = feats.new_zeros(b, c)
        wp = feats.new_zeros(b, 2)
        out = []
        for t in range(steps):
            h = self.cell(torch.cat([feats[:, t], wp, target_point], dim=1), h)
            wp = wp + self.delta(h)
            out.append(wp)
        return torch.stack(out, dim=1)


class PlanReadout(nn.Module):
    """Stage 2's waypoint-query features read the reasoning modules' cells before the GRU (`plan_reads_reasoning`,
    a departure). In the paper the waypoints come from the perception's BEV decoder, one frame's view, so
    neither the memory nor the graph could change the plan, only the controller's emergency stops; and a
    frozen perception leaves stage 2's waypoint and consistency losses little to act on. Here the T_f
    waypoint features (queries) attend to M_fused (the memory's fusion) and, with global reasoning, to the
    occupancy decoder's cell features, in one transformer-decoder layer; its output projection starts at
    zero, so stage 2 starts from stage 1's plan."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.token_type = nn.Parameter(torch.randn(2, cfg.dim) * 0.02)  # 0: M_fused cell, 1: occupancy cell
        self.decoder = transformer_decoder(cfg, 1)
        self.out = nn.Linear(cfg.dim, cfg.dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, queries: torch.Tensor, m_fused: torch.Tensor, occupancy_cells: torch.Tensor | None) -> torch.Tensor:
        """queries: (B, T_f, C); m_fused: (B, C, h, w); occupancy_cells: (B, h*w, C) or None -> (B, T_f, C)."""
        _, c, h, w = m_fused.shape
        position = grid_encoding(h, w, c, m_fused.device)  # (h*w, C)
        tokens = [m_fused.flatten(2).transpose(1, 2) + position + self.token_type[0]]
        if occupancy_cells is not None:
            tokens.append(occupancy_cells + position + self.token_type[1])
        return queries + self.out(self.decoder(queries, torch.cat(tokens, dim=1)))
