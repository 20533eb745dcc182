"""ReasonNet configuration: one dataclass, a registry of named configs and `get_config`.

`paper` holds the values of the paper's appendix (and DESIGN §7); `small` is sized to train and to
run streaming inference on a 2-core CPU; `tiny` is for unit tests. Every ablation of the paper is a
field here (memory sizes, long-term selection strategy, global-reasoning switches).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

SELECTION_STRATEGIES = ("full", "object", "usage", "random")


@dataclass(frozen=True)
class ReasonNetConfig:
    # --- BEV grid (DESIGN §5; conventions in reasonnet_agent/bev_grid.py) ---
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
    # --- perception: BEV decoder and heads ---
    bev_decoder_layers: int = 3  # K_bev
    future_steps: int = 4  # T_f (0.5 s apart)
    num_light_states: int = 4  # none / red / yellow / green
    num_commands: int = 4

    # --- temporal reasoning / memory bank ---
    short_term_frames: int = 4  # T_s (0 allowed)
    long_term_frames: int = 2  # T_l (0 allowed)
    memory_every: int = 2  # tau: write to memory every tau frames
    long_term_selection: str = "full"  # one of SELECTION_STRATEGIES
    long_term_topk: int = 250  # K of the usage criterion (per evicted frame)
    object_threshold: float = 0.5  # M_p object probability that counts as "an object"

    # --- global reasoning ---
    use_global_reasoning: bool = True
    use_global_sign_feature: bool = True
    max_objects: int = 64  # object nodes kept (the most probable cells above object_threshold)
    env_pool: int = 5  # environment nodes = M_fused average-pooled by this factor
    gat_layers: int = 2
    gat_heads: int = 4
    occupancy_decoder_layers: int = 3  # K_opy

    # --- losses (DESIGN §7) ---
    weight_sign: float = 0.2
    weight_waypoints: float = 0.4
    weight_bev: float = 0.4
    weight_occupancy: float = 0.2
    weight_consistency: float = 0.05
    use_consistency_loss: bool = True
    consistency_lambda: float = 0.01  # lambda: reward per metre of trajectory length
    occupancy_loss: str = "bce"  # "bce" or "focal"
    ego_length: float = 4.5  # ego footprint used by the consistency loss (metres)
    ego_width: float = 2.0
    footprint_samples: int = 5  # samples per side of the footprint grid

    # --- optimisation (appendix) ---
    lr: float = 5e-4  # x batch/512 in the paper; scaled by the trainer
    lr_image_backbone: float = 2e-4
    weight_decay: float = 0.07
    grad_clip: float = 10.0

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


_SMALL = ReasonNetConfig(
    feature_stride=2,
    dim=64,
    key_dim=16,
    heads=4,
    resnet_blocks=(1, 1, 1, 1),
    resnet_width=16,
    resnet_bottleneck=False,
    pillar_size=0.5,
    pillar_channels=32,
    bev_decoder_layers=1,
    long_term_topk=64,
    max_objects=32,
    gat_layers=1,
    occupancy_decoder_layers=1,
)

CONFIGS: dict[str, ReasonNetConfig] = {
    "paper": ReasonNetConfig(),
    # ~40 ms/frame streaming inference on 2 CPU cores (benchmarks/model_speed.py).
    "small": _SMALL,
    # Unit tests: a 10 x 10 feature grid and memory that fills after 3 frames.
    "tiny": dataclasses.replace(
        _SMALL,
        feature_stride=5,
        dim=32,
        key_dim=8,
        heads=2,
        ffn_mult=2,
        dropout=0.0,
        resnet_width=8,
        pillar_size=1.25,
        pillar_channels=16,
        short_term_frames=2,
        long_term_frames=1,
        memory_every=1,
        long_term_topk=10,
        max_objects=8,
        env_pool=2,
        gat_heads=2,
    ),
}


def get_config(name: str, **overrides: Any) -> ReasonNetConfig:
    """Return the named config with `overrides` applied; unknown names or keys raise a clear error."""
    if name not in CONFIGS:
        raise KeyError(f"unknown ReasonNet config {name!r}; choose from {sorted(CONFIGS)}")
    known = {f.name for f in dataclasses.fields(ReasonNetConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TypeError(f"unknown ReasonNetConfig key(s) {unknown}; valid keys: {sorted(known)}")
    return dataclasses.replace(CONFIGS[name], **overrides)
