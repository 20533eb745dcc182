"""Global reasoning module (paper §3.3): object/environment graph, GAT, occupancy decoder."""

from __future__ import annotations

import torch
from torch import nn

from ..config import ReasonNetConfig
from .common import grid_centres, grid_encoding, grid_positions, sinusoidal_2d, transformer_decoder
from .heads import GridHead


class GATLayer(nn.Module):
    """Multi-head graph attention layer (Velickovic et al., ICLR 2018), heads concatenated.

    e_ij = LeakyReLU(a^T [W h_i || W h_j]), alpha_ij = softmax over the neighbours j of i,
    h'_i = ||_heads sum_j alpha_ij W h_j. The nonlinearity is left to the caller.
    """

    def __init__(self, in_dim: int, out_dim: int, heads: int, negative_slope: float = 0.2) -> None:
        super().__init__()
        if out_dim % heads:
            raise ValueError("out_dim must be divisible by heads")
        self.heads, self.head_dim = heads, out_dim // heads
        self.proj = nn.Linear(in_dim, out_dim, bias=False)  # W, all heads at once
        # a = [a_dst || a_src]: a^T [W h_i || W h_j] = a_dst . W h_i + a_src . W h_j
        self.att_dst = nn.Parameter(torch.randn(heads, self.head_dim) * self.head_dim**-0.5)
        self.att_src = nn.Parameter(torch.randn(heads, self.head_dim) * self.head_dim**-0.5)
        self.leaky_relu = nn.LeakyReLU(negative_slope)

    def forward(self, x: torch.Tensor, adjacency: torch.Tensor) -> torch.Tensor:
        """x: (B, N, in_dim); adjacency: (B, N, N) bool, [b, i, j] = j is a neighbour of i (each node
        needs at least one, e.g. itself). Returns (B, N, out_dim)."""
        b, n, _ = x.shape
        h = self.proj(x).view(b, n, self.heads, self.head_dim)
        e_dst = (h * self.att_dst).sum(-1)  # (B, N, heads)
        e_src = (h * self.att_src).sum(-1)
        scores = self.leaky_relu(e_dst[:, :, None] + e_src[:, None, :])  # (B, N_i, N_j, heads)
        scores = scores.masked_fill(~adjacency[..., None], float("-inf"))
        alpha = torch.softmax(scores, dim=2)
        return torch.einsum("bijh,bjhd->bihd", alpha, h).reshape(b, n, -1)


class RecallOccupancy(nn.Module):
    """The memory's recalled object heat (B, K, H, W: the recall, and with `memory_recall_hidden` the recall where
    nothing is seen now) -> an addition to the occupancy logits (B, T_f, H, W) on the 1 m grid
    (`memory_recall_occupancy`, a departure). Its input is each map and the map times the pixel's ego-frame position
    (in units of half the grid's width): a convolution alone is blind to which side of the road a hidden pedestrian
    stands on, and so to which way it will walk. A 5 x 5 convolution and a 5 x 5 one dilated by 2 reach 6 m, a
    pedestrian's walk over the recall's 4 s. No biases: no recall (an empty or wiped memory) adds nothing; the output
    convolution starts at zero, so stage 2 starts as it would without it."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        width, maps = 16, 2 if cfg.memory_recall_hidden else 1
        self.net = nn.Sequential(nn.Conv2d(3 * maps, width, 5, padding=2, bias=False), nn.ReLU(inplace=True),
                                 nn.Conv2d(width, cfg.future_steps, 5, padding=4, dilation=2, bias=False))
        nn.init.zeros_(self.net[-1].weight)
        half_width = cfg.bev_w * cfg.bev_resolution / 2
        position = grid_centres(cfg, cfg.bev_h, cfg.bev_w, cfg.bev_resolution).permute(2, 0, 1) / half_width  # (2, H, W)
        self.register_buffer("position", position, persistent=False)

    def forward(self, recalled: torch.Tensor) -> torch.Tensor:
        b, k, h, w = recalled.shape
        placed = (recalled[:, :, None] * self.position).reshape(b, 2 * k, h, w)  # (B, 2K, H, W)
        return self.net(torch.cat([recalled, placed], dim=1))


class GlobalReasoning(nn.Module):
    """Graph of object nodes (M_fused at likely-object cells) and environment nodes (pooled M_fused),
    GAT interaction modelling, then an occupancy decoder whose learnable positional queries attend to
    the GAT outputs -> occupancy O (B, T_f, H, W) in [0, 1], a traffic-sign feature (B, C) and the decoder's
    occupancy feature of every cell (B, h*w, C), which the plan reads with `plan_reads_reasoning`. With
    `memory_recall_occupancy` the memory's recalled object heat (B, K, H, W) also enters the occupancy logits
    (`RecallOccupancy`)."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.node_type = nn.Parameter(torch.randn(2, cfg.dim) * 0.02)  # 0: object, 1: environment
        self.gat = nn.ModuleList(GATLayer(cfg.dim, cfg.dim, cfg.gat_heads) for _ in range(cfg.gat_layers))
        self.norm = nn.LayerNorm(cfg.dim)
        # Queries: one per feature-grid cell (occupancy) + one traffic-sign query.
        self.queries = nn.Parameter(torch.randn(cfg.grid_h * cfg.grid_w + 1, cfg.dim) * 0.02)
        self.decoder = transformer_decoder(cfg, cfg.occupancy_decoder_layers)
        self.occupancy_head = GridHead(cfg.dim, cfg.future_steps, cfg.feature_stride, prior_channels=cfg.future_steps)
        self.recall_occupancy = RecallOccupancy(cfg) if cfg.memory_recall_occupancy else None

    def graph_nodes(self, m_fused: torch.Tensor, objectness: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """m_fused: (B, C, h, w); objectness: (B, h*w). Returns nodes (B, K + E, C) and valid (B, K + E).

        Object nodes are the max_objects most probable cells, valid where the probability exceeds
        object_threshold (a fixed K keeps the batch rectangular). Positions enter as sinusoidal
        encodings so the graph and the occupancy queries know where each node is.
        """
        cfg = self.cfg
        b, c, h, w = m_fused.shape
        cells = m_fused.flatten(2).transpose(1, 2) + grid_encoding(h, w, c, m_fused.device)  # (B, h*w, C)
        prob, idx = objectness.topk(min(cfg.max_objects, h * w), dim=1)
        objects = cells.gather(1, idx[..., None].expand(-1, -1, c)) + self.node_type[0]

        p = cfg.env_pool
        env = nn.functional.avg_pool2d(m_fused, p).flatten(2).transpose(1, 2)
        rows, cols = grid_positions(h // p, w // p, m_fused.device)
        env = env + sinusoidal_2d(rows * p + (p - 1) / 2, cols * p + (p - 1) / 2, c) + self.node_type[1]

        valid = torch.cat([prob > cfg.object_threshold, torch.ones(env.shape[:2], dtype=torch.bool, device=env.device)], dim=1)
        return torch.cat([objects, env], dim=1), valid

    def forward(self, m_fused: torch.Tensor, objectness: torch.Tensor,
                recalled: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, c, h, w = m_fused.shape
        x, valid = self.graph_nodes(m_fused, objectness)
        # Fully connected graph over the valid nodes (object-object, object-environment, environment-
        # environment); self-loops keep every row of the attention non-empty.
        eye = torch.eye(x.shape[1], dtype=torch.bool, device=x.device)
        adjacency = (valid[:, :, None] & valid[:, None, :]) | eye
        for layer in self.gat:
            x = x + nn.functional.elu(layer(x, adjacency))  # residual, so stacked layers stay trainable
        x = self.norm(x)
        out = self.decoder(self.queries.expand(b, -1, -1), x, memory_key_padding_mask=~valid)
        cells = out[:, :-1]  # (B, h*w, C)
        logits = self.occupancy_head(cells.transpose(1, 2).reshape(b, c, h, w))  # (B, T_f, H, W)
        if self.recall_occupancy is not None and recalled is not None:
            logits = logits + self.recall_occupancy(recalled)
        return torch.sigmoid(logits), out[:, -1], cells
