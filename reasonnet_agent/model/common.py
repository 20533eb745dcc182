"""Small building blocks shared by the ReasonNet modules."""

from __future__ import annotations

import math

import torch
from torch import nn

from ..bev_grid import cell_centre
from ..config import ReasonNetConfig


def sinusoidal_2d(rows: torch.Tensor, cols: torch.Tensor, dim: int) -> torch.Tensor:
    """DETR-style 2D sinusoidal encoding of (possibly fractional) positions.

    rows, cols: (N,) float positions in cell units -> (N, dim); half the channels encode the row,
    half the column, each as interleaved sin/cos at geometrically spaced frequencies.
    """
    quarter = dim // 4
    freqs = torch.exp(-math.log(10000.0) * torch.arange(quarter, device=rows.device, dtype=torch.float32) / quarter)
    parts = []
    for pos in (rows, cols):
        angles = pos.float()[:, None] * freqs[None]
        parts += [angles.sin(), angles.cos()]
    enc = torch.cat(parts, dim=-1)
    return nn.functional.pad(enc, (0, dim - enc.shape[-1]))  # dim not divisible by 4: zero-pad


def grid_positions(h: int, w: int, device: torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Row and column index of every cell of an h x w grid, flattened row-major: two (h*w,) tensors."""
    rows, cols = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
    return rows.flatten().float(), cols.flatten().float()


def grid_encoding(h: int, w: int, dim: int, device: torch.device | None = None) -> torch.Tensor:
    """Sinusoidal encoding of an h x w grid, row-major: (h*w, dim)."""
    return sinusoidal_2d(*grid_positions(h, w, device), dim)


def mlp(dims: list[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (d_in, d_out) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(d_in, d_out))
        if i < len(dims) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def transformer_encoder(cfg: ReasonNetConfig, layers: int) -> nn.TransformerEncoder:
    """Standard pre-norm transformer encoder (MHSA + MLP + LayerNorm), batch-first."""
    layer = nn.TransformerEncoderLayer(cfg.dim, cfg.heads, cfg.dim * cfg.ffn_mult, cfg.dropout, batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(cfg.dim), enable_nested_tensor=False)


def transformer_decoder(cfg: ReasonNetConfig, layers: int) -> nn.TransformerDecoder:
    """Standard pre-norm transformer decoder (self-attn, cross-attn, MLP), batch-first."""
    layer = nn.TransformerDecoderLayer(cfg.dim, cfg.heads, cfg.dim * cfg.ffn_mult, cfg.dropout, batch_first=True, norm_first=True)
    return nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(cfg.dim))


def conv_bn_relu(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def grid_centres(cfg: ReasonNetConfig, rows: int, cols: int, cell: float) -> torch.Tensor:
    """The ego-frame centres (rows, cols, 2) of a grid of `cell`-metre cells over the BEV extent."""
    r, c = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
    x, y = cell_centre(r, c, cfg.bev_back, cfg.bev_w * cfg.bev_resolution, cell)
    return torch.stack([x, y], dim=-1).float()
