"""ReasonNet configuration: one dataclass, and the named configs of `reasonnet_agent/configs/*.yaml`.

The dataclass defaults are the paper's appendix; each YAML file holds the fields its config changes
(`paper.yaml` changes none; `cpu` is sized to train both stages on a 2-core CPU, `small` for streaming
inference on a CPU, `tiny` for unit tests). Every ablation of the paper is a field here (memory sizes,
long-term selection strategy, global-reasoning switches). What the environment fixes (commands,
light states, ego size) is taken from `dos_envs.contract`, not configured. The YAML files are package data,
read through `importlib.resources`, so that an installed wheel has them as a source checkout does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

import yaml

SELECTION_STRATEGIES = ("full", "object", "usage", "random")


@dataclass(frozen=True)
class ReasonNetConfig:
    # --- BEV grid (the labels of dos_envs/labels.py; conventions in reasonnet_agent/bev_grid.py) ---
    bev_h: int = 50  # H: cells along x (forward); row index
    bev_w: int = 50  # W: cells along y (left); column index
    bev_resolution: float = 1.0  # metres per cell
    bev_back: float = 20.0  # H_b: metres covered behind the ego vehicle
    # The reasoning modules work on an (H/s) x (W/s) feature grid; heads pixel-shuffle back to H x W.
    # s = 1 is the paper; s > 1 is what makes the CPU configs affordable (attention is quadratic in cells).
    feature_stride: int = 1

    # --- widths ---
    dim: int = 256  # C = C_v: every decoder / token / value width
    key_dim: int = 64  # C_k: memory key width
    heads: int = 8
    ffn_mult: int = 4
    dropout: float = 0.1

    # --- perception: 2D backbone (ResNet-style) ---
    resnet_blocks: tuple[int, ...] = (3, 4, 6, 3)  # ResNet-50
    resnet_width: int = 64
    resnet_bottleneck: bool = True
    encoder_layers: int = 1  # K_e
    # --- perception: 3D backbone (PointPillars) ---
    pillar_size: float = 0.25  # metres
    pillar_channels: int = 64
    # Channels of a LiDAR map on the BEV grid itself (H x W cells) that the BEV-map heads read beside the
    # feature grid (0: none, the paper, whose feature grid is the BEV grid). A departure for feature_stride > 1:
    # a 0.5 m pedestrian is then one sub-cell of a 5 m feature cell, and the cpu model found 2.7 % of them.
    lidar_detail_channels: int = 0
    # The LiDAR sweep this many frames (0.1 s each) before is pillarised too, onto its own canvas beside the
    # current one's (0: one sweep, the paper). A departure, after CenterPoint's multi-sweep input: one sweep shows
    # where a truck is, not that it brakes, and the cpu model's speed channel missed moving vehicles by 1.9 m/s.
    lidar_past_frames: int = 0
    # --- perception: BEV decoder and heads ---
    bev_decoder_layers: int = 3  # K_bev
    future_steps: int = 4  # T_f (0.5 s apart)

    # --- temporal reasoning / memory bank ---
    short_term_frames: int = 4  # T_s (0 allowed)
    long_term_frames: int = 2  # T_l (0 allowed)
    memory_every: int = 2  # tau: write to memory every tau frames
    long_term_selection: str = "full"  # one of SELECTION_STRATEGIES
    long_term_topk: int = 250  # K of the usage criterion (per evicted frame)
    object_threshold: float = 0.5  # M_p object probability that counts as "an object"
    # frames between the two perception maps stage 2's motion cue compares (0: none, the paper, whose memory
    # readout matches features by content and keeps no place; model/temporal.py MotionCue, a departure)
    motion_lag: int = 0
    # > 0: the readout also weighs each memory cell by how far from the query's place it was written, in the world
    # frame (the `ego_pose` measurement): -d^2 / (2 sigma^2) added to the logits, sigma in metres, and a zero key
    # 2 sigma away that takes the weight where no written cell lies near (a departure: the paper's readout matches by
    # content alone, and once the ego has driven on, the cell a pedestrian was seen in matches no query of the
    # place it stands hidden in; model/temporal.py l2_readout). 0: content alone, the paper.
    memory_alignment_sigma: float = 0.0
    # True: every short-term memory frame also keeps the heat of stage 1's object centres on the 1 m BEV grid, and each
    # frame reads back the hottest of them at every point, resampled into its own ego frame by the `ego_pose`
    # measurement (a departure, after BEVDet4D's ego-motion alignment; model/temporal.py, "Recalled object heat").
    # The feature cells are 5 m: a pedestrian seen 25 m ahead is one sub-cell of one, and after the ego has moved a
    # few metres no readout of features finds the sub-cell it was in. False: the paper's memory of features alone.
    memory_object_map: bool = False
    # the recall keeps stage 1's centres of at least this heat: every frame's map has local maxima of noise, and the
    # hottest of 8 frames' near a spot is 0.22 at #1's gap in the twin, against 0.32 where its pedestrian was seen; at
    # 0.3 the twin's falls to 0.10 and the pedestrian's stays (docs/experiments.md, "stage 2 had never loaded stage 1's
    # heads"). 0: every centre.
    memory_object_min_heat: float = 0.0
    # True: every recalled centre (above that floor) is also an object node of the global-reasoning graph. Trained
    # without it, the recall told #1's members apart (0.32 against 0.10) and the occupancy there stayed the twin's:
    # M_p's heat at the hidden pedestrian is 0.12, below `object_threshold`, so it was never a node, and the learnt
    # cue carried the vans both members share (docs/experiments.md, "a floor under the recall"). Needs
    # memory_object_map and a floor above 0 (every frame's map has centres of noise everywhere).
    memory_recall_nodes: bool = False
    # True: the recall also enters the occupancy decoder's output directly, convolutions on the 1 m grid added to the
    # occupancy logits of every horizon (a departure; model/global_reasoning.py RecallOccupancy). Through the graph, the
    # recall moved the occupancy at #1's hidden pedestrian by 0.01-0.03, alike in both members, while telling them
    # apart itself (docs/experiments.md, "a floor under the recall"): the path from a 1 m recall through 5 m cells,
    # nodes and queries back to a 1 m occupancy was too long to learn. Needs memory_object_map.
    memory_recall_occupancy: bool = False
    # True: that term also reads the recall where nothing is seen now (no centre of M_p, the frame's BEV map, of at
    # least the floor within 2 m; model/heads.py hidden_now). Trained without it, the term added nearly as much
    # occupancy in #1's twin as beside its hidden pedestrian (0.39 against 0.43): the vans both members share are
    # recalled objects too, and a van in view and a pedestrian gone from it were the same input (docs/experiments.md,
    # "the recall straight into the occupancy"). Needs memory_recall_occupancy and a floor above 0.
    memory_recall_hidden: bool = False

    # --- global reasoning ---
    use_global_reasoning: bool = True
    use_global_sign_feature: bool = True
    # the plan's waypoint features also read M_fused and the occupancy features in stage 2 (a departure; False:
    # the paper, whose waypoints come from the perception's single frame; model/heads.py PlanReadout)
    plan_reads_reasoning: bool = False
    # stage 2 trains the waypoint GRU too (True: our reading of the paper, whose stage 2 keeps the waypoint loss).
    # False keeps stage 1's GRU, and the waypoint loss reaches only the plan readout: trained in stage 2, the cpu
    # model's GRU took #3's left turns at 9-10 m/s and left the route by 8-11 m in every eval case (stage 1's: 0 m)
    stage2_trains_waypoint_decoder: bool = True
    max_objects: int = 64  # object nodes kept (the most probable cells above object_threshold)
    env_pool: int = 5  # environment nodes = M_fused average-pooled by this factor
    gat_layers: int = 2
    gat_heads: int = 4
    occupancy_decoder_layers: int = 3  # K_opy

    # --- losses (the paper's appendix) ---
    weight_sign: float = 0.2
    weight_waypoints: float = 0.4
    # a frame where the expert brakes hard (losses.braking_frames) weighs this many times any other in the
    # waypoint loss (1: the paper's mean): stopping for a hazard is a few per cent of the frames a plan learns from
    waypoint_brake_weight: float = 1.0
    weight_bev: float = 0.4
    # a pedestrian centre's weight in the BEV focal loss, against a vehicle's 1 (1: the paper's single map)
    bev_pedestrian_weight: float = 1.0
    # the speed channel's weight in the BEV box loss, against each other box channel's 1 (1: the paper's mean)
    bev_speed_weight: float = 1.0
    weight_occupancy: float = 0.2
    weight_consistency: float = 0.05
    use_consistency_loss: bool = True
    consistency_lambda: float = 0.01  # lambda: reward per metre of trajectory length
    occupancy_loss: str = "bce"  # "bce" or "focal"
    # the cells of actors hidden from the sensors now, in the occupancy loss, against every other cell's 1
    # (1: the paper's mean; a departure): they are a few cells in 2,500, and finding them is global reasoning's job
    occupancy_hidden_weight: float = 1.0
    footprint_samples: int = 5  # samples per side of the ego-footprint grid (size: dos_envs.contract)

    def __post_init__(self) -> None:
        if self.long_term_selection not in SELECTION_STRATEGIES:
            raise ValueError(f"long_term_selection must be one of {SELECTION_STRATEGIES}, got {self.long_term_selection!r}")
        if self.occupancy_loss not in ("bce", "focal"):
            raise ValueError(f"occupancy_loss must be 'bce' or 'focal', got {self.occupancy_loss!r}")
        if self.bev_h % self.feature_stride or self.bev_w % self.feature_stride:
            raise ValueError("feature_stride must divide bev_h and bev_w")
        if self.grid_h % self.env_pool or self.grid_w % self.env_pool:
            raise ValueError("env_pool must divide the feature grid")
        factor = self.pillar_downsample
        if factor < 1 or 2 ** round(math.log2(factor)) != factor:
            raise ValueError("feature cell size / pillar_size must be a power of two")
        if self.short_term_frames < 0 or self.long_term_frames < 0 or self.memory_every < 1:
            raise ValueError("memory sizes must be >= 0 and memory_every >= 1")
        if self.lidar_past_frames < 0:
            raise ValueError(f"lidar_past_frames must be >= 0 (0: one sweep), got {self.lidar_past_frames}")
        if self.memory_alignment_sigma < 0:
            raise ValueError(f"memory_alignment_sigma must be >= 0 (0: content alone), got {self.memory_alignment_sigma}")
        if not 0.0 <= self.memory_object_min_heat < 1.0:
            raise ValueError(f"memory_object_min_heat must be in [0, 1) (0: every centre), got {self.memory_object_min_heat}")
        if self.memory_recall_nodes and not (self.memory_object_map and self.memory_object_min_heat > 0):
            raise ValueError("memory_recall_nodes needs memory_object_map and memory_object_min_heat > 0, got "
                             f"memory_object_map={self.memory_object_map}, memory_object_min_heat={self.memory_object_min_heat}")
        if self.memory_recall_occupancy and not self.memory_object_map:
            raise ValueError("memory_recall_occupancy needs memory_object_map (the recall it reads)")
        if self.memory_recall_hidden and not (self.memory_recall_occupancy and self.memory_object_min_heat > 0):
            raise ValueError("memory_recall_hidden needs memory_recall_occupancy and memory_object_min_heat > 0, got "
                             f"memory_recall_occupancy={self.memory_recall_occupancy}, "
                             f"memory_object_min_heat={self.memory_object_min_heat}")
        if self.motion_lag < 0:
            raise ValueError(f"motion_lag must be >= 0 (0: no motion cue), got {self.motion_lag}")
        if self.dim % self.heads or (self.dim % self.gat_heads):
            raise ValueError("dim must be divisible by heads and gat_heads")

    # Derived sizes, kept here so every module agrees on them.
    @property
    def grid_h(self) -> int:
        return self.bev_h // self.feature_stride

    @property
    def grid_w(self) -> int:
        return self.bev_w // self.feature_stride

    @property
    def pillar_downsample(self) -> float:
        return self.bev_resolution * self.feature_stride / self.pillar_size

    @property
    def max_memory_frames(self) -> int:
        return self.short_term_frames + self.long_term_frames

    @property
    def burn_in(self) -> int:
        """Frames a training clip runs before its loss frames so that they read a full memory bank:
        tau * (T_s + T_l) frames make T_s + T_l writes, which fill the short-term buffer and move T_l
        frames into the long-term buffer, as after the same time in an episode at inference."""
        return self.memory_every * self.max_memory_frames if self.max_memory_frames else 0



CONFIG_DIR = files(__package__) / "configs"


def config_names() -> list[str]:
    return sorted(p.name.removesuffix(".yaml") for p in CONFIG_DIR.iterdir() if p.name.endswith(".yaml"))


def config_from_dict(values: dict[str, Any], source: str = "config") -> ReasonNetConfig:
    """A config from a dict of fields; an unknown key raises an error naming it and `source`."""
    known = {f.name for f in dataclasses.fields(ReasonNetConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise TypeError(f"{source}: unknown ReasonNetConfig key(s) {unknown}; valid keys: {sorted(known)}")
    types = {f.name: f.type for f in dataclasses.fields(ReasonNetConfig)}
    fixed = {k: tuple(v) if types[k].startswith("tuple") else v for k, v in values.items()}
    return ReasonNetConfig(**fixed)


def get_config(name: str, **overrides: Any) -> ReasonNetConfig:
    """The config of `reasonnet_agent/configs/<name>.yaml` with `overrides` applied; unknown names or keys raise."""
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        raise KeyError(f"unknown ReasonNet config {name!r}; choose from {config_names()} (files in {CONFIG_DIR})")
    values = yaml.safe_load(path.read_text()) or {}
    return config_from_dict({**values, **overrides}, source=str(path) if not overrides else f"{path} + overrides")
