"""ReasonNet top level: `forward_clip(batch)` for training, `reset()` / `step(obs)` for streaming.

Both paths run the same per-frame code (`_reason`), so a clip forward equals stepping its frames
one by one (perception, which has no temporal state, is batched over the clip in training).

Stages (paper §3.5): stage 1 trains perception with the stage-1 BEV-map and sign heads (discarded
afterwards) and the waypoint GRU; stage 2 freezes perception and trains the temporal and global
reasoning modules, the final sign head and the waypoint GRU (so the waypoint and consistency losses
of stage 2 have parameters to act on).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import torch
from torch import nn

from ..config import ReasonNetConfig
from .global_reasoning import GlobalReasoning
from .heads import BEVMapHead, SignHead, WaypointGRU, cell_objectness
from .perception import Perception, PerceptionFeatures
from .temporal import MemoryBank, TemporalReasoning

Batch = dict[str, Any]
Outputs = dict[str, torch.Tensor]
# The observation keys the model reads (DESIGN §4) and their rank without batch/time dims, which
# tells an unbatched frame from a batched one.
OBSERVATION_RANK = {
    "front": 3, "left": 3, "right": 3, "rear": 3, "focus": 3,
    "lidar": 2, "lidar_mask": 1, "speed": 1, "command": 0, "target_point": 1,
}  # fmt: skip


class ReasonNet(nn.Module):
    """The full model. Outputs per frame:
    waypoints (B, T_f, 2); bev_map (B, 7, H, W), channel 0 a probability; light_logits (B, 4);
    stop_logit (B,); occupancy (B, T_f, H, W) in [0, 1] (stage 2 with global reasoning only).
    """

    def __init__(self, cfg: ReasonNetConfig, stage: int = 2) -> None:
        super().__init__()
        self.cfg = cfg
        self.perception = Perception(cfg)
        self.stage1_bev_head = BEVMapHead(cfg)
        self.stage1_sign_head = SignHead(cfg, cfg.dim)
        self.waypoint_decoder = WaypointGRU(cfg)
        self.temporal = TemporalReasoning(cfg)
        self.global_reasoning = GlobalReasoning(cfg) if cfg.use_global_reasoning else None
        fuse_sign = cfg.use_global_reasoning and cfg.use_global_sign_feature
        self.sign_head = SignHead(cfg, cfg.dim * (2 if fuse_sign else 1))
        self.memory: MemoryBank | None = None
        self.frame_index = 0
        self.set_stage(stage)

    # ----- training stages -----
    def stage_modules(self, stage: int) -> list[nn.Module]:
        """The modules trained in `stage` (1 or 2)."""
        if stage == 1:
            return [self.perception, self.stage1_bev_head, self.stage1_sign_head, self.waypoint_decoder]
        if stage == 2:
            return [m for m in (self.temporal, self.global_reasoning, self.sign_head, self.waypoint_decoder) if m is not None]
        raise ValueError(f"stage must be 1 or 2, got {stage}")

    def set_stage(self, stage: int) -> None:
        """Select the outputs of `stage` and make exactly its parameters trainable."""
        trained = {id(p) for m in self.stage_modules(stage) for p in m.parameters()}
        for p in self.parameters():
            p.requires_grad_(id(p) in trained)
        self.stage = stage
        self.train(self.training)

    def train(self, mode: bool = True) -> "ReasonNet":
        super().train(mode)
        if self.stage == 2:
            self.perception.eval()  # frozen: BatchNorm statistics and dropout fixed too
        return self

    def param_groups(self) -> list[dict[str, Any]]:
        """AdamW parameter groups of the current stage; the 2D backbone gets the paper's lower lr."""
        backbone = {id(p) for p in self.perception.image_backbone.parameters()}
        trainable = [p for p in self.parameters() if p.requires_grad]
        groups = [
            {"name": "image_backbone", "params": [p for p in trainable if id(p) in backbone], "lr": self.cfg.lr_image_backbone},
            {"name": "rest", "params": [p for p in trainable if id(p) not in backbone], "lr": self.cfg.lr},
        ]
        return [g for g in groups if g["params"]]

    # ----- per-frame computation -----
    def _stage1_outputs(self, feats: PerceptionFeatures, target_point: torch.Tensor) -> Outputs:
        light, stop = self.stage1_sign_head(feats.sign)
        return {
            "waypoints": self.waypoint_decoder(feats.waypoints, target_point),
            "bev_map": self.stage1_bev_head(feats.bev),
            "light_logits": light,
            "stop_logit": stop,
        }

    def _reason(self, feats: PerceptionFeatures, target_point: torch.Tensor, memory: MemoryBank, frame: int) -> Outputs:
        """Stage-2 outputs of one frame; reads and (every tau frames) writes `memory`."""
        m_fused, m_p = self.temporal(feats, memory, write=frame % self.cfg.memory_every == 0)
        out = {"waypoints": self.waypoint_decoder(feats.waypoints, target_point), "bev_map": m_p}
        sign_feat = feats.sign
        if self.global_reasoning is not None:
            out["occupancy"], global_sign = self.global_reasoning(m_fused, cell_objectness(m_p, self.cfg.feature_stride))
            if self.cfg.use_global_sign_feature:
                sign_feat = torch.cat([sign_feat, global_sign], dim=1)
        out["light_logits"], out["stop_logit"] = self.sign_head(sign_feat)
        return out

    # ----- training: clips -----
    def forward_clip(self, batch: Batch) -> Outputs:
        """batch: observations with leading (B, T) dims (extra label keys are ignored).
        Returns every output with leading (B, T) dims; memory starts empty at frame 0."""
        obs = self.prepare(batch, leading_dims=2)
        b, t = obs["speed"].shape[:2]
        flat = {k: v.flatten(0, 1) for k, v in obs.items()}
        feats = self.perception(flat)
        target = flat["target_point"].float()
        if self.stage == 1:
            return {k: v.unflatten(0, (b, t)) for k, v in self._stage1_outputs(feats, target).items()}
        memory = MemoryBank(self.cfg)
        frames = [self._reason(_frame(feats, b, i), target.view(b, t, 2)[:, i], memory, i) for i in range(t)]
        return {k: torch.stack([f[k] for f in frames], dim=1) for k in frames[0]}

    forward = forward_clip

    # ----- streaming inference -----
    def reset(self) -> None:
        """Forget the memory; call at the start of every episode."""
        self.memory = None
        self.frame_index = 0

    @torch.no_grad()
    def step(self, obs: Batch) -> Outputs:
        """One frame of streaming inference. `obs` is the raw observation dict (numpy or torch,
        with or without a leading batch dim); outputs always have a leading batch dim. Call
        `eval()` first, as for any inference."""
        obs = self.prepare(obs, leading_dims=1)
        feats = self.perception(obs)
        target = obs["target_point"].float()
        if self.stage == 1:
            return self._stage1_outputs(feats, target)
        if self.memory is None:
            self.memory = MemoryBank(self.cfg)
        out = self._reason(feats, target, self.memory, self.frame_index)
        self.frame_index += 1
        return out

    def prepare(self, obs: Batch, leading_dims: int) -> dict[str, torch.Tensor]:
        """Raw observation arrays -> tensors on the model's device with `leading_dims` batch dims
        (a single unbatched frame gets them added). Image and LiDAR preprocessing is in Perception."""
        device = next(self.parameters()).device
        out = {}
        for key, rank in OBSERVATION_RANK.items():
            x = torch.as_tensor(obs[key])  # numpy arrays, tensors and Python scalars alike
            while x.dim() < rank + leading_dims:
                x = x.unsqueeze(0)
            out[key] = x.to(device)
        return out


def _frame(feats: PerceptionFeatures, b: int, t: int) -> PerceptionFeatures:
    """Frame t of clip features flattened as (B*T, ...)."""
    return PerceptionFeatures(**{f.name: getattr(feats, f.name).unflatten(0, (b, -1))[:, t] for f in fields(feats)})
