"""ReasonNet training losses (paper §3.3 consistency loss, §3.5 loss terms) and `Targets`, their input.

Every function accepts any leading dims (B or B x T); predictions are probabilities (the model's
outputs), clamped before the logarithm as in CenterNet. Each term is a mean over frames of a per-frame
value (focal losses are normalised by each frame's own positives, masked entries count as zero), so
the loss of a batch is the mean of the losses of any equal split of it: data-parallel ranks agree with
one process at the same global batch.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import nn

from dos_envs.contract import EGO_LENGTH, EGO_WIDTH
from dos_envs.labels import FUTURE_DT, PEDESTRIAN_MAX_LENGTH

from .bev_grid import ego_to_sample_grid
from .config import ReasonNetConfig


@dataclass
class Targets:
    """The labels of the supervised frames, with the same leading dims as the model's outputs."""

    waypoints: torch.Tensor  # (..., T_f, 2) expert's future positions, ego frame (m)
    waypoint_valid: torch.Tensor  # (..., T_f) bool: no noise executed before it and inside the episode
    bev_map: torch.Tensor  # (..., 8, H, W) CenterPoint target (dos_envs.labels)
    occupancy: torch.Tensor  # (..., T_f, H, W) in [0, 1], occluded actors included
    future_valid: torch.Tensor  # (..., T_f) bool: the future step lies inside the episode
    light_state: torch.Tensor  # (...) int64, LightState
    stop_sign: torch.Tensor  # (...) int64, 0/1
    occupancy_hidden: torch.Tensor | None = None  # (..., T_f, H, W) bool: hidden actors' cells (metrics, loss weight)

    def to(self, device: torch.device | str) -> "Targets":
        return Targets(**{f.name: None if (v := getattr(self, f.name)) is None else v.to(device) for f in fields(self)})

EPS = 1e-4
PEAK = 0.99  # heat-map cells at least this hot are object centres (CenterPoint's regression cells)


def weighted(mask: torch.Tensor, weight: float) -> torch.Tensor:
    """Per-element loss weights: `weight` where `mask` is True, 1 elsewhere."""
    return 1.0 + (weight - 1.0) * mask.float()


def focal_loss(prob: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, beta: float = 4.0, positive: float = PEAK,
               valid: torch.Tensor | None = None, positive_weight: torch.Tensor | None = None) -> torch.Tensor:
    """Penalty-reduced focal loss of CenterNet/CenterPoint on (..., H, W) maps, each map normalised by its
    own number of positives, averaged over maps (maps where `valid` (...) is False count as zero).

    Cells with target >= `positive` are positives; negatives are down-weighted by (1 - target)^beta
    near a Gaussian peak. beta = 0 with a binary target is the plain binary focal loss. `positive_weight`
    (..., H, W) scales each positive's term (the normaliser stays the count of positives).
    """
    p = prob.clamp(EPS, 1 - EPS)
    pos = target >= positive
    pos_term = (1 - p).pow(alpha) * p.log() * pos
    if positive_weight is not None:
        pos_term = pos_term * positive_weight
    neg_term = (1 - target).pow(beta) * p.pow(alpha) * (1 - p).log() * ~pos
    per_map = -(pos_term + neg_term).sum((-2, -1)) / pos.sum((-2, -1)).clamp(min=1)
    return (per_map if valid is None else per_map * valid).mean()


def object_centres(target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """target: (..., 8, H, W) BEV label -> (centres, pedestrians), both (..., H, W) bool: the object centres,
    and those whose label's box length is below PEDESTRIAN_MAX_LENGTH (the map itself is class-agnostic)."""
    centres = target[..., 0, :, :] >= PEAK
    return centres, centres & (target[..., 3, :, :] < PEDESTRIAN_MAX_LENGTH)


def bev_map_loss(pred: torch.Tensor, target: torch.Tensor, pedestrian_weight: float = 1.0,
                 speed_weight: float = 1.0) -> torch.Tensor:
    """pred, target: (..., 8, H, W). Focal loss on the heat map + L1 on the 7 box channels at centres
    (offset, extent, heading sin/cos, speed): the weighted mean error per channel at each frame's centres, the
    speed channel weighing `speed_weight` times each other one.
    A pedestrian's centre (`object_centres`) weighs `pedestrian_weight` times a vehicle's in the focal loss:
    the map is class-agnostic, where CenterPoint gives each class group its own head and normaliser."""
    centres, pedestrian = object_centres(target)
    weight = None if pedestrian_weight == 1.0 else weighted(pedestrian, pedestrian_weight)
    centres = centres[..., None, :, :]  # (..., 1, H, W), broadcast over the box channels
    heat = focal_loss(pred[..., 0, :, :], target[..., 0, :, :], positive_weight=weight)
    channels = torch.ones(target.shape[-3] - 1, device=pred.device)
    channels[-1] = speed_weight
    error = (pred[..., 1:, :, :] - target[..., 1:, :, :]).abs() * channels[:, None, None]  # (..., 7, H, W)
    box_error = (error * centres).sum((-3, -2, -1))
    return heat + (box_error / (centres.sum((-3, -2, -1)) * channels.sum()).clamp(min=1)).mean()


def occupancy_loss(pred: torch.Tensor, target: torch.Tensor, kind: str, valid: torch.Tensor | None = None,
                   hidden: torch.Tensor | None = None, hidden_weight: float = 1.0) -> torch.Tensor:
    """pred, target, hidden: (..., T_f, H, W); valid (..., T_f): steps inside the episode; kind "bce" or "focal".
    With `hidden_weight` != 1, each cell of `hidden` (the actors the sensors do not see now) weighs that much in
    the loss, every other cell 1."""
    weight = None
    if hidden_weight != 1.0:
        if hidden is None:
            raise ValueError("occupancy_hidden_weight needs the dataset's occupancy_hidden labels "
                             "(collected with record_visibility)")
        weight = weighted(hidden, hidden_weight)
    if kind == "focal":
        return focal_loss(pred, target, beta=0.0, positive=0.5, valid=valid, positive_weight=weight)
    bce = nn.functional.binary_cross_entropy(pred.clamp(EPS, 1 - EPS), target, reduction="none")
    bce = (bce if weight is None else bce * weight).mean((-2, -1))
    return (bce if valid is None else bce * valid).mean()


def segments(waypoints: torch.Tensor) -> torch.Tensor:
    """(..., T_f, 2) waypoints -> (..., T_f, 2) displacements, each from the previous waypoint (the first from the ego)."""
    return torch.diff(waypoints, dim=-2, prepend=torch.zeros_like(waypoints[..., :1, :]))


BRAKING_MIN_SPEED = 2.0  # [m/s] slower than this over the first segment, a frame is not "braking"


def braking_frames(target: torch.Tensor) -> torch.Tensor:
    """target: (..., T_f, 2) expert waypoints -> (...) bool: the expert's speed over its last segment is below half
    its speed over the first, which is at least BRAKING_MIN_SPEED: it is stopping or slowing hard within T_f."""
    segment = segments(target).norm(dim=-1)  # (..., T_f) metres per FUTURE_DT
    first = segment[..., 0] / FUTURE_DT
    return (first >= BRAKING_MIN_SPEED) & (segment[..., -1] < 0.5 * segment[..., 0])


def waypoint_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, brake_weight: float = 1.0) -> torch.Tensor:
    """L1 over (..., T_f, 2) waypoints; steps where `valid` (..., T_f) is False count as zero. A frame where the
    expert brakes (`braking_frames`, its last step valid) weighs `brake_weight` times any other (the mean stays over
    all frames)."""
    error = (pred - target).abs().sum(-1) * valid  # (..., T_f)
    if brake_weight != 1.0:
        braking = braking_frames(target) & (valid[..., -1] > 0)
        error = error * weighted(braking, brake_weight)[..., None]
    return error.mean() / 2


def sign_loss(light_logits: torch.Tensor, stop_logit: torch.Tensor, light: torch.Tensor, stop: torch.Tensor) -> torch.Tensor:
    """Cross-entropy on the light state + binary cross-entropy on the stop sign."""
    ce = nn.functional.cross_entropy(light_logits.reshape(-1, light_logits.shape[-1]), light.reshape(-1).long())
    return ce + nn.functional.binary_cross_entropy_with_logits(stop_logit.reshape(-1), stop.reshape(-1).float())


def footprint_points(waypoints: torch.Tensor, cfg: ReasonNetConfig, margin: float = 0.0) -> torch.Tensor:
    """Sample points covering the ego box, grown by `margin` metres on every side, at each waypoint, heading
    along the trajectory.

    waypoints: (N, T_f, 2) -> (N, T_f, S, 2) with S = footprint_samples^2. The heading is taken from
    the detached segment direction: it only decides where to look, and atan2 of a zero-length
    segment has no gradient.
    """
    n = cfg.footprint_samples
    half_length, half_width = EGO_LENGTH / 2 + margin, EGO_WIDTH / 2 + margin
    along = torch.linspace(-half_length, half_length, n, device=waypoints.device)
    across = torch.linspace(-half_width, half_width, n, device=waypoints.device)
    offsets = torch.stack(torch.meshgrid(along, across, indexing="ij"), dim=-1).view(-1, 2)  # (S, 2)
    segment = segments(waypoints).detach()
    length = segment.norm(dim=-1, keepdim=True)
    forward = torch.where(length > 1e-3, segment / length.clamp(min=1e-3), torch.tensor([1.0, 0.0], device=waypoints.device))
    left = torch.stack([-forward[..., 1], forward[..., 0]], dim=-1)
    return waypoints[:, :, None] + offsets[:, 0, None] * forward[:, :, None] + offsets[:, 1, None] * left[:, :, None]


def consistency_loss(waypoints: torch.Tensor, occupancy: torch.Tensor, cfg: ReasonNetConfig) -> torch.Tensor:
    """Paper Eq. 3: mean occupancy probability under the ego footprint at each predicted waypoint
    (bilinear, so differentiable in the waypoints) minus lambda x trajectory length, over T_f.

    The occupancy map is detached: the loss moves the plan away from predicted obstacles, and must not
    teach the occupancy decoder to see no obstacle where the plan goes.

    The equation writes the length term as sum_t ||w_t||_1; the text asks for the l2 length of the
    trajectory, which is what we use (sum of segment lengths from the ego origin).
    waypoints: (..., T_f, 2); occupancy: (..., T_f, H, W).
    """
    steps, h, w = occupancy.shape[-3:]
    wp = waypoints.reshape(-1, steps, 2)
    points = footprint_points(wp, cfg)  # (N, T_f, S, 2)
    grid = ego_to_sample_grid(points, cfg.bev_back, h * cfg.bev_resolution, w * cfg.bev_resolution)
    occ = occupancy.detach().reshape(-1, 1, h, w)  # one map per (sample, step)
    covered = nn.functional.grid_sample(occ, grid.reshape(occ.shape[0], 1, -1, 2), align_corners=False)
    covered = covered.view(wp.shape[0], steps, -1).mean(-1)  # (N, T_f) average over the covered area
    length = segments(wp).norm(dim=-1).sum(-1)  # (N,)
    return ((covered.sum(-1) - cfg.consistency_lambda * length) / steps).mean()


def check_shapes(outputs: dict[str, torch.Tensor], targets: Targets) -> None:
    """Outputs and targets must agree exactly: a mismatch would broadcast silently in the losses."""
    pairs = [("waypoints", "waypoints"), ("bev_map", "bev_map"), ("light_logits", "light_state"), ("stop_logit", "stop_sign")]
    if "occupancy" in outputs:
        pairs.append(("occupancy", "occupancy"))
    for out_key, target_key in pairs:
        got, want = tuple(outputs[out_key].shape), tuple(getattr(targets, target_key).shape)
        if out_key == "light_logits":
            got = got[:-1]
        if got != want:
            raise ValueError(f"output {out_key!r} has shape {tuple(outputs[out_key].shape)} but target "
                             f"{target_key!r} has shape {want}")


def reasonnet_loss(outputs: dict[str, torch.Tensor], targets: Targets, cfg: ReasonNetConfig) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Weighted total loss and its terms. Occupancy and consistency terms apply when the outputs
    carry an occupancy map (stage 2 with global reasoning); the consistency term can be switched off."""
    check_shapes(outputs, targets)
    valid = targets.future_valid.float()
    terms = {
        "waypoints": waypoint_loss(outputs["waypoints"], targets.waypoints, targets.waypoint_valid.float(),
                                   cfg.waypoint_brake_weight),
        "bev": bev_map_loss(outputs["bev_map"], targets.bev_map, cfg.bev_pedestrian_weight, cfg.bev_speed_weight),
        "sign": sign_loss(outputs["light_logits"], outputs["stop_logit"], targets.light_state, targets.stop_sign),
    }
    weights = {"waypoints": cfg.weight_waypoints, "bev": cfg.weight_bev, "sign": cfg.weight_sign}
    if "occupancy" in outputs:
        terms["occupancy"] = occupancy_loss(outputs["occupancy"], targets.occupancy, cfg.occupancy_loss, valid,
                                            targets.occupancy_hidden, cfg.occupancy_hidden_weight)
        weights["occupancy"] = cfg.weight_occupancy
        if cfg.use_consistency_loss:
            terms["consistency"] = consistency_loss(outputs["waypoints"], outputs["occupancy"], cfg)
            weights["consistency"] = cfg.weight_consistency
    total = sum(weights[k] * v for k, v in terms.items())
    return total, terms
