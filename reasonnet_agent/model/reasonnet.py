"""ReasonNet top level: `forward_clip(batch)` for training, `reset()` / `step(obs)` for streaming.

Both paths run the same per-frame code (`_reason`), so a clip forward equals stepping its frames
one by one (perception, which has no temporal state, is batched over the clip in training).

Stages (paper §3.5): stage 1 trains perception with the stage-1 BEV-map and sign heads (discarded
afterwards) and the waypoint GRU; stage 2 freezes perception and trains the temporal and global
reasoning modules, the final sign head, the waypoint GRU unless `stage2_trains_waypoint_decoder` is off (so
the waypoint and consistency losses of stage 2 have parameters to act on), and with `plan_reads_reasoning` the
plan readout.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import torch
from torch import nn

from dos_envs.contract import CAMERA_NAMES

from ..config import ReasonNetConfig
from .global_reasoning import GlobalReasoning
from .heads import BEVMapHead, PlanReadout, SignHead, WaypointGRU, cell_objectness, hidden_now
from .perception import Perception, PerceptionFeatures
from .temporal import MemoryBank, TemporalReasoning

Batch = dict[str, Any]
Outputs = dict[str, torch.Tensor]
# The observation keys the model reads and the shape of one frame (None: any size). A frame is
# checked against it exactly, so a missing or extra dimension is an error, never a broadcast.
FRAME_SHAPES: dict[str, tuple[int | None, ...]] = {
    **{name: (None, None, 3) for name in CAMERA_NAMES},  # uint8 H x W x RGB
    "lidar": (None, 4), "lidar_mask": (None,), "speed": (1,), "command": (), "target_point": (2,), "ego_pose": (3,),
    "lidar_past": (None, 4), "lidar_mask_past": (None,),  # lidar_past_frames > 0 only; streaming keeps them itself
}  # fmt: skip
PAST_SWEEP = ("lidar_past", "lidar_mask_past")
SENSED = tuple(k for k in FRAME_SHAPES if k not in PAST_SWEEP)  # what the env gives a streaming step
MEASUREMENTS = ("speed", "target_point", "ego_pose")  # what a forward from cached perception features still reads


STAGE1_ONLY = ("perception", "stage1_bev_head", "stage1_sign_head")  # stage 1's modules that stage 2 never trains


class ReasonNet(nn.Module):
    """The full model. Outputs per frame:
    waypoints (B, T_f, 2); bev_map (B, 8, H, W), channel 0 a probability; light_logits (B, 4);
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
        self.plan_readout = PlanReadout(cfg) if cfg.plan_reads_reasoning else None
        fuse_sign = cfg.use_global_reasoning and cfg.use_global_sign_feature
        self.sign_head = SignHead(cfg, cfg.dim * (2 if fuse_sign else 1))
        self.memory: MemoryBank | None = None
        self.reset()
        self.set_stage(stage)

    # ----- training stages -----
    def stage_modules(self, stage: int) -> list[nn.Module]:
        """The modules trained in `stage` (1 or 2)."""
        if stage == 1:
            return [*(getattr(self, name) for name in STAGE1_ONLY), self.waypoint_decoder]
        if stage == 2:
            decoder = self.waypoint_decoder if self.cfg.stage2_trains_waypoint_decoder else None
            modules = (self.temporal, self.global_reasoning, self.plan_readout, self.sign_head, decoder)
            return [m for m in modules if m is not None]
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

    def param_groups(self, lr: float, lr_image_backbone: float, weight_decay: float) -> list[dict[str, Any]]:
        """AdamW parameter groups of the current stage: the 2D backbone gets the paper's lower lr, and
        weight decay applies to weight matrices and kernels only (norms, biases, embeddings and
        queries, i.e. every parameter with fewer than 2 dims, are not decayed)."""
        backbone = {id(p) for p in self.perception.image_backbone.parameters()}
        groups = []
        for part, part_lr in (("image_backbone", lr_image_backbone), ("rest", lr)):
            for decayed in (True, False):
                params = [p for n, p in self.named_parameters() if p.requires_grad and (id(p) in backbone) == (part == "image_backbone")
                          and (p.dim() >= 2 and not _is_embedding(n)) == decayed]
                if params:
                    groups.append({"name": f"{part}{'' if decayed else '_no_decay'}", "params": params, "lr": part_lr,
                                   "weight_decay": weight_decay if decayed else 0.0})
        return groups

    # ----- per-frame computation -----
    def _stage1_outputs(self, feats: PerceptionFeatures, target_point: torch.Tensor) -> Outputs:
        light, stop = self.stage1_sign_head(feats.sign)
        return {
            "waypoints": self.waypoint_decoder(feats.waypoints, target_point),
            "bev_map": self.stage1_bev_head(feats.bev, feats.detail),
            "light_logits": light,
            "stop_logit": stop,
        }

    def _reason(self, feats: PerceptionFeatures, obs: dict[str, torch.Tensor], memory: MemoryBank, frame: int,
                maps: tuple[torch.Tensor, torch.Tensor] | None = None) -> Outputs:
        """Stage-2 outputs of one frame (`obs`: its speed (B, 1), target point (B, 2) and ego pose (B, 3)); reads and (every tau
        frames) writes `memory`. `maps`, for the motion cue and the object recall: stage 1's BEV maps of this frame and of
        `motion_lag` frames before (the first frame's while the episode or clip is younger)."""
        m_fused, m_p = self.temporal(feats, memory, write=frame % self.cfg.memory_every == 0,
                                     motion=_motion_cue(maps, obs["speed"]), pose=obs["ego_pose"],
                                     detections=None if maps is None else maps[0])
        target_point = obs["target_point"].float()
        out = {"bev_map": m_p}
        sign_feat, occupancy_cells = feats.sign, None
        if self.global_reasoning is not None:
            objectness = cell_objectness(m_p, self.cfg.feature_stride)  # (B, h*w)
            recalled = self.temporal.recalled  # (B, 1, H, W) or None: this frame's recall, zero below the floor
            if self.cfg.memory_recall_nodes and recalled is not None:  # a remembered object is a node (config.py)
                objectness = torch.maximum(objectness, cell_objectness((recalled > 0).float(), self.cfg.feature_stride))
            recall_maps = recalled  # (B, K, H, W) what the occupancy reads of the recall
            if self.cfg.memory_recall_hidden and recalled is not None:  # what was seen and is not now (config.py)
                recall_maps = torch.cat([recalled, hidden_now(recalled, m_p[:, 0].detach(), self.cfg.memory_object_min_heat)], dim=1)
            out["occupancy"], global_sign, occupancy_cells = self.global_reasoning(m_fused, objectness, recall_maps)
            if self.cfg.use_global_sign_feature:
                sign_feat = torch.cat([sign_feat, global_sign], dim=1)
        plan = feats.waypoints if self.plan_readout is None else self.plan_readout(feats.waypoints, m_fused, occupancy_cells)
        out["waypoints"] = self.waypoint_decoder(plan, target_point)
        out["light_logits"], out["stop_logit"] = self.sign_head(sign_feat)
        return out

    # ----- training: clips -----
    def forward_clip(self, batch: Batch, burn_in: int = 0, features: PerceptionFeatures | None = None,
                     present: torch.Tensor | None = None, burn_in_grad: int = 0) -> Outputs:
        """Training forward over clips. batch: observations with leading (B, T) dims (extra keys are
        ignored); with `features` (the frozen perception's output for every frame, leading dims flattened
        to B*T, e.g. from the stage-2 cache) only `target_point` is read from it.

        The memory starts empty at frame 0; the first `burn_in` frames only fill it (no outputs, and only what
        changes the memory is computed); their writes carry no gradient (truncated back-propagation) except those
        of the last `burn_in_grad` frames, through which the loss reaches what the memory writes seconds before. `present`
        (B, T) bool marks the burn-in frames of a clip that starts before its episode as absent (False): they
        write nothing, so the clip's first episode frame reads the memory a streaming episode starts with.
        Frame i writes when i % tau == 0, so a clip equals streaming when it starts at a multiple of tau.
        Returns every output with leading (B, T - burn_in) dims.
        """
        obs = self.prepare(batch, leading_dims=2, keys=MEASUREMENTS if features is not None else None)
        b, t = obs["target_point"].shape[:2]
        if not 0 <= burn_in < t:
            raise ValueError(f"burn_in must be in [0, {t}) for clips of {t} frames, got {burn_in}")
        if features is None:
            with torch.no_grad() if self.stage == 2 else torch.enable_grad():  # frozen in stage 2
                features = self.perception({k: v.flatten(0, 1) for k, v in obs.items()})
        if self.stage == 1:
            if burn_in:
                raise ValueError("stage 1 has no memory: burn_in must be 0")
            target = obs["target_point"].float().flatten(0, 1)
            return {k: v.unflatten(0, (b, t)) for k, v in self._stage1_outputs(features, target).items()}
        memory = MemoryBank(self.cfg)
        maps: dict[int, torch.Tensor] = {}  # stage 1's BEV maps (B, 8, H, W) of the frames read, frozen like the perception

        def stage1_map(i: int) -> torch.Tensor:
            if i not in maps:
                with torch.no_grad():
                    frame = _frame(features, b, i)
                    maps[i] = self.stage1_bev_head(frame.bev, frame.detail)
            return maps[i]

        def motion_maps(i: int) -> tuple[torch.Tensor, torch.Tensor] | None:
            """Frame i's and motion_lag frames before's, where frame i reads them (`_reads_stage1_map`)."""
            if not self._reads_stage1_map(i):
                return None
            return stage1_map(i), stage1_map(max(i - self.cfg.motion_lag, 0))

        grad = torch.is_grad_enabled()
        for i in range(burn_in):
            write = i % self.cfg.memory_every == 0
            stage1 = motion_maps(i)
            with torch.set_grad_enabled(grad and write and i >= burn_in - burn_in_grad):
                self.temporal(_frame(features, b, i), memory, write=write,
                              motion=_motion_cue(stage1, obs["speed"][:, i]),
                              present=None if present is None else present[:, i], remember_only=True,
                              pose=obs["ego_pose"][:, i], detections=None if stage1 is None else stage1[0])
        frames = [self._reason(_frame(features, b, i), {k: v[:, i] for k, v in obs.items()}, memory, i, motion_maps(i))
                  for i in range(burn_in, t)]
        return {k: torch.stack([f[k] for f in frames], dim=1) for k in frames[0]}

    forward = forward_clip  # so DistributedDataParallel wraps the training forward

    # ----- streaming inference -----
    def reset(self) -> None:
        """Forget the memory; call at the start of every episode."""
        self.memory = None
        self.frame_index = 0
        self.recent_maps: deque[torch.Tensor] = deque(maxlen=self.cfg.motion_lag + 1)  # stage-1 maps (_reads_stage1_map)
        self.recent_sweeps: deque[tuple[torch.Tensor, torch.Tensor]] = deque(maxlen=self.cfg.lidar_past_frames + 1)

    def _reads_stage1_map(self, frame: int) -> bool:
        """Stage 2 reads stage 1's BEV map of `frame`: the motion cue compares two of them at every frame, and the
        object recall (`memory_object_map`) keeps the centres of what stage 1 detected at the frames that write
        (a fifth of them: the head on every frame was a fifth of a training step)."""
        return bool(self.cfg.motion_lag or (self.cfg.memory_object_map and frame % self.cfg.memory_every == 0))

    @property
    def observation_keys(self) -> tuple[str, ...]:
        """The keys of a frame the model reads (in training: the dataset's; streaming adds the past sweep)."""
        return SENSED + PAST_SWEEP if self.cfg.lidar_past_frames else SENSED

    @torch.no_grad()
    def step(self, obs: Batch) -> Outputs:
        """One frame of streaming inference. `obs` is the raw observation dict (numpy or torch,
        with or without a leading batch dim); outputs always have a leading batch dim. Call
        `eval()` first, as for any inference."""
        obs = self.prepare(obs, leading_dims=1, keys=SENSED)
        if self.cfg.lidar_past_frames:  # the sweep lidar_past_frames steps ago; none (all masked) before it
            self.recent_sweeps.append((obs["lidar"].clone(), obs["lidar_mask"].clone()))  # not a view of the env's array
            past = self.recent_sweeps[0] if len(self.recent_sweeps) == self.recent_sweeps.maxlen else None
            obs["lidar_past"], obs["lidar_mask_past"] = past or (torch.zeros_like(obs["lidar"]), torch.zeros_like(obs["lidar_mask"]))
        feats = self.perception(obs)
        if self.stage == 1:
            return self._stage1_outputs(feats, obs["target_point"].float())
        if self.memory is None:
            self.memory = MemoryBank(self.cfg)
        maps = None
        if self._reads_stage1_map(self.frame_index):
            self.recent_maps.append(self.stage1_bev_head(feats.bev, feats.detail))
            maps = (self.recent_maps[-1], self.recent_maps[0])
        out = self._reason(feats, obs, self.memory, self.frame_index, maps)
        self.frame_index += 1
        return out

    def prepare(self, obs: Batch, leading_dims: int, keys: tuple[str, ...] | None = None) -> dict[str, torch.Tensor]:
        """Raw observation arrays -> tensors on the model's device with `leading_dims` leading dims
        ((B,) for streaming, (B, T) for clips). Streaming also takes one unbatched frame. Any other
        shape raises an error naming the key and both shapes. Image/LiDAR preprocessing is in Perception."""
        device = next(self.parameters()).device
        out, lead = {}, None
        for key in keys or self.observation_keys:
            frame = FRAME_SHAPES[key]
            if key not in obs:
                raise KeyError(f"observation has no {key!r} (keys: {sorted(obs)})")
            x = torch.as_tensor(obs[key])  # numpy arrays, tensors and Python scalars alike
            if leading_dims == 1 and x.dim() == len(frame):
                x = x.unsqueeze(0)  # one unbatched frame
            fits = x.dim() == leading_dims + len(frame) and all(n in (None, m) for n, m in zip(frame, x.shape[leading_dims:]))
            expected = "(" + ", ".join(("B", "T")[:leading_dims] + tuple("*" if n is None else str(n) for n in frame)) + ")"
            if not fits or (lead is not None and tuple(x.shape[:leading_dims]) != lead):
                got = f"shape {tuple(x.shape)}" + (f" with leading dims {lead} elsewhere" if fits else "")
                raise ValueError(f"observation {key!r} has {got}; the model expects {expected}")
            lead = tuple(x.shape[:leading_dims])
            out[key] = x.to(device)
        return out


def _is_embedding(name: str) -> bool:
    """Learned embeddings and queries (2-D parameters that are not weights of a layer)."""
    return name.rsplit(".", 1)[-1] in ("sensor_embed", "sign_query", "waypoint_queries", "node_type", "queries", "token_type")


def _motion_cue(maps: tuple[torch.Tensor, torch.Tensor] | None, speed: torch.Tensor):
    """The temporal module's motion cue: stage 1's maps of now and `motion_lag` frames ago, and the speed (B,)."""
    return None if maps is None else (*maps, speed.view(-1))


def _frame(feats: PerceptionFeatures, b: int, t: int) -> PerceptionFeatures:
    """Frame t of clip features flattened as (B*T, ...)."""
    return feats.map(lambda x: x.unflatten(0, (b, -1))[:, t])
