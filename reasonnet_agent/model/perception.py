"""Perception module (paper §3.1): 2D image backbone + encoder, PointPillars 3D backbone, BEV decoder.

Takes the raw observation dict of design §4 (batched) and returns BEV features on the feature grid
(cfg.grid_h x cfg.grid_w), a traffic-sign feature and T_f waypoint features.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import torch
from torch import nn

from dos_envs.contract import CAMERA_NAMES as CAMERAS
from dos_envs.contract import COMMANDS

from ..bev_grid import cell_centre, ego_to_cell
from ..config import ReasonNetConfig
from .common import conv_bn_relu, grid_encoding, transformer_decoder, transformer_encoder
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ResidualBlock(nn.Module):
    """ResNet basic block (two 3x3 convs) or bottleneck block (1x1, 3x3, 1x1 with 4x expansion)."""

    def __init__(self, c_in: int, width: int, stride: int, bottleneck: bool) -> None:
        super().__init__()
        c_out = width * (4 if bottleneck else 1)
        if bottleneck:
            convs = [(c_in, width, 1, 1), (width, width, 3, stride), (width, c_out, 1, 1)]
        else:
            convs = [(c_in, width, 3, stride), (width, c_out, 3, 1)]
        layers: list[nn.Module] = []
        for a, b, k, s in convs:
            layers += [nn.Conv2d(a, b, k, s, k // 2, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True)]
        self.body = nn.Sequential(*layers[:-1])  # the last ReLU comes after the residual sum
        self.shortcut = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))
        )
        self.out_channels = c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.shortcut(x))


class ResNet(nn.Module):
    """ResNet trunk (stem + len(blocks) stages); returns the last stage (the paper's 5th, stride 32)."""

    def __init__(self, blocks: tuple[int, ...], width: int, bottleneck: bool) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, width, 7, 2, 3, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1)
        )
        stages, c = [], width
        for i, n in enumerate(blocks):
            stage = []
            for j in range(n):
                block = ResidualBlock(c, width * 2**i, stride=2 if (i > 0 and j == 0) else 1, bottleneck=bottleneck)
                stage.append(block)
                c = block.out_channels
            stages.append(nn.Sequential(*stage))
        self.stages = nn.Sequential(*stages)
        self.out_channels = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


class PointPillars(nn.Module):
    """PointPillars 3D backbone with a simplified PointNet (FC + BN + ReLU, max over each pillar).

    Points in x in [-H_b, H - H_b), y in [-W/2, W/2) are binned into pillar_size pillars, the pillar
    features are scattered to a BEV canvas and downsampled by stride-2 convs to dim x grid_h x grid_w.
    With `lidar_detail_channels` the same point features are also max-pooled into the BEV grid's own cells
    and convolved to a (lidar_detail_channels, H, W) detail map. With `lidar_past_frames` an earlier sweep,
    in its own ego frame, is pillarised alone by the same PointNet and its canvas stacked on the current one's,
    so the first convolution compares the two sweeps cell by cell: a truck that keeps pace with the ego fills
    the same pillars in both, one that brakes does not. (Pooling both sweeps' points into shared pillars, as
    CenterPoint does with ego-compensated sweeps, blurred the current one: the cpu stage 1's vehicle recall
    fell from 0.67 to 0.30.)
    """

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.back = cfg.bev_back
        self.width_m = cfg.bev_w * cfg.bev_resolution
        self.pillar = cfg.pillar_size
        self.gx = round(cfg.bev_h * cfg.bev_resolution / cfg.pillar_size)
        self.gy = round(self.width_m / cfg.pillar_size)
        # 9 point features as in PointPillars: x, y, z, intensity, offset to the pillar's point mean (3),
        # offset to the pillar centre (2).
        self.pointnet = nn.Sequential(nn.Linear(9, cfg.pillar_channels, bias=False), nn.BatchNorm1d(cfg.pillar_channels), nn.ReLU())
        self.sweeps = 2 if cfg.lidar_past_frames else 1
        layers, c = [], cfg.pillar_channels * self.sweeps
        for _ in range(round(math.log2(cfg.pillar_downsample))):
            layers.append(conv_bn_relu(c, cfg.dim, stride=2))
            c = cfg.dim
        layers.append(conv_bn_relu(c, cfg.dim))
        self.downsample = nn.Sequential(*layers)
        self.bev_h, self.bev_w, self.cell = cfg.bev_h, cfg.bev_w, cfg.bev_resolution
        c_d = cfg.lidar_detail_channels
        self.detail = nn.Sequential(conv_bn_relu(cfg.pillar_channels, c_d), conv_bn_relu(c_d, c_d)) if c_d else None

    def forward(self, points: torch.Tensor, mask: torch.Tensor,
                past: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """points: (B, P, 4) ego-frame (x, y, z, intensity); mask: (B, P); past: the earlier sweep's (points, mask)
        (`lidar_past_frames` > 0 only) -> features (B, dim, grid_h, grid_w) and the detail map
        (B, lidar_detail_channels, H, W), None without one."""
        feats, pillar, pts, batch_idx = self._point_features(points, mask)
        b = points.shape[0]
        canvas = _max_canvas(feats, pillar, b, self.gx, self.gy)  # (B, C_p, gx, gy)
        if self.sweeps == 2:
            canvas = torch.cat([canvas, _max_canvas(*self._point_features(*past)[:2], b, self.gx, self.gy)], 1)
        grid = self.downsample(canvas)
        if self.detail is None:
            return grid, None
        # the kept points all lie inside the BEV extent, which the BEV grid's cells tile too
        r, c = ego_to_cell(pts[:, 0], pts[:, 1], self.back, self.width_m, self.cell)
        r, c = r.clamp(0, self.bev_h - 1), c.clamp(0, self.bev_w - 1)
        cells = (batch_idx * self.bev_h + r) * self.bev_w + c
        return grid, self.detail(_max_canvas(feats, cells, b, self.bev_h, self.bev_w))

    def _point_features(self, points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The PointNet features (N, C_p) of the N points inside the pillar grid, their flat pillar index (N,),
        the points (N, 4) and their batch index (N,)."""
        b, p, _ = points.shape
        row, col = ego_to_cell(points[..., 0], points[..., 1], self.back, self.width_m, self.pillar)
        keep = (mask > 0) & (row >= 0) & (row < self.gx) & (col >= 0) & (col < self.gy)
        batch_idx = torch.arange(b, device=points.device)[:, None].expand(b, p)[keep]
        pts, row, col = points[keep], row[keep], col[keep]
        pillar = (batch_idx * self.gx + row) * self.gy + col  # (N,) flat pillar index per kept point

        n_pillars = b * self.gx * self.gy
        count = torch.bincount(pillar, minlength=n_pillars).clamp(min=1).float()
        mean = torch.zeros(n_pillars, 3, device=points.device).index_add_(0, pillar, pts[:, :3]) / count[:, None]
        cx, cy = cell_centre(row, col, self.back, self.width_m, self.pillar)
        feats = torch.cat([pts, pts[:, :3] - mean[pillar], (pts[:, 0] - cx)[:, None], (pts[:, 1] - cy)[:, None]], dim=1)
        # (N, C_p), >= 0 after the ReLU, so a zero canvas is a valid max identity
        return self.pointnet(feats), pillar, pts, batch_idx


def _max_canvas(feats: torch.Tensor, index: torch.Tensor, b: int, rows: int, cols: int) -> torch.Tensor:
    """Point features (N, C) max-pooled into the cells `index` (N,) of b (rows, cols) canvases -> (b, C, rows, cols)."""
    canvas = feats.new_zeros(b * rows * cols, feats.shape[1])
    canvas = canvas.scatter_reduce(0, index[:, None].expand_as(feats), feats, "amax")
    return canvas.view(b, rows, cols, -1).permute(0, 3, 1, 2)


@dataclass
class PerceptionFeatures:
    lidar: torch.Tensor  # F: (B, C, h, w) 3D-backbone features (input of the temporal query encoder)
    bev: torch.Tensor  # (B, C, h, w) BEV decoder output (the current-frame value of the temporal module)
    sign: torch.Tensor  # (B, C) traffic-sign query output
    waypoints: torch.Tensor  # (B, T_f, C) waypoint query outputs
    detail: torch.Tensor | None = None  # (B, C_d, H, W) LiDAR detail map (cfg.lidar_detail_channels > 0 only)

    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> "PerceptionFeatures":
        """The same features with `fn` applied to every tensor (a missing detail map stays missing)."""
        return PerceptionFeatures(**{f.name: None if getattr(self, f.name) is None else fn(getattr(self, f.name))
                                     for f in fields(self)})


def images_to_tensor(image: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> ImageNet-normalised float (B, 3, H, W)."""
    # contiguous(): the permuted view is channels-last, and this torch build's CPU conv backward
    # aborts ("double free") on channels-last inputs of 224^2 images; NCHW is also faster here.
    x = image.permute(0, 3, 1, 2).contiguous().float() / 255.0
    return (x - mean) / std


class Perception(nn.Module):
    """Image tokens (keys/values) + LiDAR BEV queries -> BEV decoder (paper §3.1)."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("img_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("img_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.image_backbone = ResNet(cfg.resnet_blocks, cfg.resnet_width, cfg.resnet_bottleneck)
        self.image_proj = nn.Conv2d(self.image_backbone.out_channels, cfg.dim, 1)
        self.sensor_embed = nn.Parameter(torch.randn(len(CAMERAS), cfg.dim) * 0.02)
        # Speed and command enter as one extra token the BEV decoder can attend to.
        self.measurement_embed = nn.Linear(1 + len(COMMANDS), cfg.dim)
        self.encoder = transformer_encoder(cfg, cfg.encoder_layers)
        self.lidar_backbone = PointPillars(cfg)
        self.sign_query = nn.Parameter(torch.randn(1, cfg.dim) * 0.02)
        self.waypoint_queries = nn.Parameter(torch.randn(cfg.future_steps, cfg.dim) * 0.02)
        self.bev_decoder = transformer_decoder(cfg, cfg.bev_decoder_layers)

    def image_tokens(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Encode all cameras: (B, N_tokens, C). Cameras of equal size share one backbone call."""
        by_size: dict[tuple[int, int], list[int]] = {}
        for i, name in enumerate(CAMERAS):
            by_size.setdefault(tuple(obs[name].shape[1:3]), []).append(i)
        tokens: list[torch.Tensor | None] = [None] * len(CAMERAS)
        for views in by_size.values():
            x = torch.cat([images_to_tensor(obs[CAMERAS[i]], self.img_mean, self.img_std) for i in views])
            f = self.image_proj(self.image_backbone(x))  # (V*B, C, h, w)
            _, c, h, w = f.shape
            f = f.flatten(2).transpose(1, 2) + grid_encoding(h, w, c, f.device)  # (V*B, h*w, C)
            for view, chunk in zip(views, f.chunk(len(views))):
                tokens[view] = chunk + self.sensor_embed[view]
        return torch.cat(tokens, dim=1)

    def forward(self, obs: dict[str, torch.Tensor]) -> PerceptionFeatures:
        cfg = self.cfg
        command = nn.functional.one_hot(obs["command"].long().view(-1), len(COMMANDS)).float()
        measurement = self.measurement_embed(torch.cat([obs["speed"].view(-1, 1).float(), command], dim=1))
        memory = self.encoder(torch.cat([self.image_tokens(obs), measurement[:, None]], dim=1))

        past = (obs["lidar_past"].float(), obs["lidar_mask_past"]) if cfg.lidar_past_frames else None
        lidar, detail = self.lidar_backbone(obs["lidar"].float(), obs["lidar_mask"], past)  # (B, C, h, w), (B, C_d, H, W)
        b, c, h, w = lidar.shape
        bev_queries = lidar.flatten(2).transpose(1, 2) + grid_encoding(h, w, c, lidar.device)
        queries = torch.cat(
            [bev_queries, self.sign_query.expand(b, -1, -1), self.waypoint_queries.expand(b, -1, -1)], dim=1
        )
        out = self.bev_decoder(queries, memory)
        n = h * w
        return PerceptionFeatures(
            lidar=lidar,
            bev=out[:, :n].transpose(1, 2).reshape(b, c, h, w),
            sign=out[:, n],
            waypoints=out[:, n + 1 :],
            detail=detail,
        )
