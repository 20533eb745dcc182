"""Temporal reasoning module (paper §3.2): L2 memory readout, GRU fusion and the memory bank.

Relation to the paper's Eq. 1. Eq. 1 normalises the squared L2 distance between the current query
q_{h,w} and each memory key k_{t,i,j} by its sum over the H x W keys of frame t. Read literally that
gives the *farthest* key the largest weight; the text says the similarity is STCN's L2 similarity.
We therefore implement STCN: S = softmax_{i,j}( -||k_{t,i,j} - q_{h,w}||^2 / sqrt(C_k) ). Like Eq. 1 it
is a per-frame distribution over the H x W memory cells derived from the squared L2 distance (it sums
to one over (i, j)); the exponential normalisation of the *negative* distance makes nearer keys weigh
more. ||q||^2 is constant over (i, j) and cancels in the softmax, so the logits are
(2 q.k - ||k||^2) / sqrt(C_k), one matrix product (STCN's formulation). Eq. 2 (the readout
M_t = sum_{i,j} v_{t,i,j} S) is then a weighted sum of the frame's values.

Placement (`memory_alignment_sigma` > 0, a departure). Content alone cannot find a place again once the ego has
driven on: #1's pedestrian, seen 25 m ahead and then hidden behind a van, was written into a cell whose key says
"a return among parked cars", and the query of the cell it stands in now says "shadow"; the shipped model held no
more of it than of the empty spot in its twin (diagnostics/hazard_belief.py). Every memory cell therefore keeps
the world position it was written at (from the `ego_pose` measurement), and the logits add
-||p_cell - p_query||^2 / (2 sigma^2): a query reads, in each remembered frame, what lay at its own place then,
as BEVDet4D aligns past BEV features by the ego's motion, softly. A zero key placed 2 sigma from every query joins
each frame's softmax with a zero value: where no written cell lies near (the grid ahead of an old frame's reach),
the readout fades to zero instead of returning the nearest edge cell.

Recalled object heat (`memory_object_map`, a departure). Placement finds the 5 m cell again, not the place inside
it: with the placed readout the cells near #1's hidden pedestrian still read out within 3-6 % of its twin's. So
each short-term frame also keeps what stage 1 detected on the 1 m grid (the heat of its map's local maxima,
`centre_heat`: the whole heat map recalled a van's halo over the pedestrian beside it) with the pose it was written
at, and every frame reads back the hottest of them at each of its pixels, resampled into its own ego frame
(`MemoryBank.recalled_heat`): a pedestrian seen at a pixel stays a hot pixel at the same world point while it is
hidden, as a tracker keeps an actor it saw. The detections are stage 1's, not M_p's: M_p learns the hidden actors
(its label has them), so its map also draws where they tend to be, and recalled, that prior told #1's twin of a
pedestrian it never saw (0.40 against 0.31 in the original). `memory_object_min_heat` drops the centres below a
floor: a single frame's map has local maxima of noise everywhere, and the hottest of 8 frames' is one near any
spot. The map enters the current value through a small convolution that starts at zero (`bev_cue`); what the fused
features, M_p and the occupancy make of it is learnt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ..config import ReasonNetConfig
from ..bev_grid import ego_to_sample_grid
from .common import grid_centres
from .heads import BEV_CHANNELS, BEVMapHead, cell_objectness, centre_heat
from .perception import PerceptionFeatures

SPEED_SCALE = 10.0  # m/s per unit of the motion cue's speed channel (DOS speeds are 0-14 m/s)


@dataclass
class Placement:
    """Where the cells of a readout lie, for the placement term (module docstring): the query cells' positions
    (B, Nq, 2) and the memory cells' (B, F, N, 2), both relative to the current ego position (world axes, m)."""

    query: torch.Tensor
    memory: torch.Tensor
    sigma: float


def l2_readout(
    query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, mask: torch.Tensor, placement: Placement | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-frame STCN L2 readout (Eq. 1-2), with the placement term when `placement` is given.

    query: (B, Nq, Ck); keys: (B, F, N, Ck); values: (B, F, N, Cv); mask: (B, F, N) bool, False for
    empty long-term slots. Returns readout (B, F, Nq, Cv), usage (B, F, N): the similarity each
    memory cell received, summed over the queries, and the weights (B, F, Nq, N) themselves.
    """
    b, f, n, ck = keys.shape
    scale = 1.0 / math.sqrt(ck)
    # Empty slots get a large negative (finite) bias, so they receive zero weight. Empty slots hold
    # zero values, so a frame with no valid slot at all (uniform weights) reads out exactly zero.
    bias = -keys.pow(2).sum(-1) * scale - (~mask).float() * 1e9  # (B, F, N)
    q = (2 * scale * query).repeat_interleave(f, dim=0)  # (B*F, Nq, Ck)
    logits = torch.baddbmm(bias.view(b * f, 1, n), q, keys.reshape(b * f, n, ck).transpose(1, 2))
    if placement is not None:
        where = placement.query.repeat_interleave(f, dim=0)  # (B*F, Nq, 2)
        distance2 = torch.cdist(where, placement.memory.reshape(b * f, n, 2)).pow(2)  # (B*F, Nq, N)
        logits = logits - distance2 / (2 * placement.sigma**2)
        # the zero key 2 sigma away: content logit 0, placement logit -2; its zero value is dropped with it
        logits = torch.cat([logits, logits.new_full((*logits.shape[:2], 1), -2.0)], dim=-1)
    weights = torch.softmax(logits, dim=-1)[..., :n]  # (B*F, Nq, N)
    readout = torch.bmm(weights, values.reshape(b * f, n, -1))
    return readout.view(b, f, -1, values.shape[-1]), weights.sum(dim=1).view(b, f, n), weights.view(b, f, -1, n)


@dataclass
class ShortTermEntry:
    keys: torch.Tensor  # (B, N, Ck) the frame's query q, copied as memory key
    values: torch.Tensor  # (B, N, Cv) value-encoder output
    objectness: torch.Tensor  # (B, N) M_p object probability when written
    usage: torch.Tensor  # (B, N) cumulative normalised similarity (no grad)
    positions: torch.Tensor  # (B, N, 2) world position of each cell when written (zeros without placement)
    present: torch.Tensor  # (B,) bool: False where the frame lies before the sample's episode (a padded clip)
    heat: torch.Tensor | None = None  # (B, H, W) stage 1's object centres' heat when written (memory_object_map), no grad
    pose: torch.Tensor | None = None  # (B, 3) the ego pose it was written at (memory_object_map)


def _topk_mask(scores: torch.Tensor, k: int) -> torch.Tensor:
    mask = torch.zeros_like(scores, dtype=torch.bool)
    return mask.scatter_(1, scores.topk(min(k, scores.shape[1]), dim=1).indices, True)


def select_long_term(entry: ShortTermEntry, cfg: ReasonNetConfig) -> torch.Tensor:
    """Cells of an entry leaving the short-term buffer that the long-term buffer keeps: (B, N) bool.

    full: object criterion OR usage criterion (the paper); object / usage: one criterion (ablation);
    random: K random cells (the ablation's baseline, with the usage criterion's budget).
    """
    strategy = cfg.long_term_selection
    if strategy == "random":
        return _topk_mask(torch.rand_like(entry.usage), cfg.long_term_topk)
    keep = torch.zeros_like(entry.usage, dtype=torch.bool)
    if strategy in ("object", "full"):
        keep |= entry.objectness > cfg.object_threshold
    if strategy in ("usage", "full"):
        keep |= _topk_mask(entry.usage, cfg.long_term_topk)
    return keep


class MemoryBank:
    """Short-term FIFO of T_s frames plus a long-term buffer of at most T_l packed frames.

    Long-term features are stored per sample as a flat list of (key, value) cells in arrival order;
    frame f is cells [f*N, (f+1)*N). Appending to the last frame until it is full, opening a new zero
    frame and dropping the oldest frame beyond T_l is then: concatenate, then drop leading whole frames.

    `frames()` always returns T_l + T_s frames, the slots not yet filled masked and zero (a departure: the
    paper reads the frames it has). A clip padded before its episode's first frame (`present` False) then
    reads what a streaming episode reads at the same time: its absent frames are masked slots, and a streaming
    episode's missing frames are masked slots too, at the same (oldest) places."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        self.cfg = cfg
        self.short: list[ShortTermEntry] = []
        self.long_keys: list[torch.Tensor] = []  # per sample (n_b, Ck)
        self.long_values: list[torch.Tensor] = []  # per sample (n_b, Cv)
        self.long_positions: list[torch.Tensor] = []  # per sample (n_b, 2)
        self.cells = 0  # N, known after the first write

    def long_term_frames(self) -> int:
        """Frames in the long-term buffer (the largest over the batch)."""
        n = max((k.shape[0] for k in self.long_keys), default=0)
        return math.ceil(n / self.cells) if self.cells else 0

    def num_frames(self) -> int:
        return len(self.short) + self.long_term_frames()

    def frames(self, query: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The T_l + T_s frame slots, oldest first (long-term, then short-term; empty slots first within
        each), for a readout by `query` (B, Nq, Ck); before the first write the slots take the query's grid
        (N = Nq) and the model's value width C: keys (B, F, N, Ck), values (B, F, N, C), mask (B, F, N) with
        F = T_l + T_s."""
        b, _, ck = query.shape
        cfg = self.cfg
        if not self.long_keys:  # nothing written yet
            self.cells = query.shape[1]
            self.long_keys = [query.new_zeros(0, ck) for _ in range(b)]
            self.long_values = [query.new_zeros(0, cfg.dim) for _ in range(b)]
            self.long_positions = [query.new_zeros(0, 2) for _ in range(b)]
        n = self.cells
        fill = torch.tensor([k.shape[0] for k in self.long_keys], device=query.device)
        long_mask = (torch.arange(cfg.long_term_frames * n, device=query.device)[None] < fill[:, None]).view(b, -1, n)
        empty = cfg.short_term_frames - len(self.short)
        short_present = torch.cat([torch.zeros(b, empty, dtype=torch.bool, device=query.device),
                                   *(e.present[:, None] for e in self.short)], dim=1)
        mask = torch.cat([long_mask, short_present[..., None].expand(b, -1, n)], dim=1)
        return self._slots(self.long_keys, "keys"), self._slots(self.long_values, "values"), mask

    def positions(self) -> torch.Tensor:
        """The world positions (B, F, N, 2) of the cells of `frames()` (call it after `frames()`)."""
        return self._slots(self.long_positions, "positions")

    def _slots(self, long: list[torch.Tensor], field: str) -> torch.Tensor:
        """One field of every frame slot (B, F, N, D): the long-term cells zero-padded to T_l whole frames, the
        empty short-term slots zero, then the short-term entries' `field`."""
        b, n, width = len(long), self.cells, long[0].shape[-1]
        n_long = self.cfg.long_term_frames * n
        packed = torch.stack([nn.functional.pad(x, (0, 0, 0, n_long - x.shape[0])) for x in long])
        empty = long[0].new_zeros(b, self.cfg.short_term_frames - len(self.short), n, width)
        return torch.cat([packed.view(b, -1, n, width), empty, *(getattr(e, field)[:, None] for e in self.short)], dim=1)

    def recalled_heat(self, pose: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor | None:
        """The short-term frames' object heat, each resampled into the ego frame at `pose` (B, 3) at the BEV
        pixels' centres `pixels` (H, W, 2, ego frame), the hottest frame at every pixel: (B, 1, H, W); None before
        the first write. A point outside a frame's grid reads zero there; so does an absent frame (zero heat)."""
        entries = [e for e in self.short if e.heat is not None]
        if not entries:
            return None
        heat = torch.stack([e.heat for e in entries], dim=1)  # (B, F, H, W)
        then = torch.stack([e.pose for e in entries], dim=1)  # (B, F, 3)
        b, f, h, w = heat.shape
        turn = pose[:, None, 2] - then[..., 2]  # (B, F): the ego's heading change since each frame
        shift = pose[:, None, :2] - then[..., :2]  # (B, F, 2) world
        c, s = then[..., 2].cos(), then[..., 2].sin()
        shift = torch.stack([c * shift[..., 0] + s * shift[..., 1], -s * shift[..., 0] + c * shift[..., 1]], dim=-1)
        ct, st = turn.cos()[..., None, None], turn.sin()[..., None, None]  # (B, F, 1, 1)
        x, y = pixels[..., 0], pixels[..., 1]  # (H, W)
        where = torch.stack([ct * x - st * y, st * x + ct * y], dim=-1) + shift[:, :, None, None]  # (B, F, H, W, 2)
        grid = ego_to_sample_grid(where, self.cfg.bev_back, h * self.cfg.bev_resolution, w * self.cfg.bev_resolution)
        sampled = nn.functional.grid_sample(heat.reshape(b * f, 1, h, w), grid.reshape(b * f, h, w, 2), align_corners=False)
        return sampled.view(b, f, h, w).amax(dim=1, keepdim=True)

    def record_usage(self, usage: torch.Tensor) -> None:
        """Accumulate the (B, F, N) usage of a readout of `frames()` into the short-term entries."""
        for entry, u in zip(self.short, usage[:, usage.shape[1] - len(self.short) :].unbind(1)):
            entry.usage = entry.usage + u.detach()

    def write(self, keys: torch.Tensor, values: torch.Tensor, objectness: torch.Tensor,
              present: torch.Tensor | None = None, positions: torch.Tensor | None = None,
              heat: torch.Tensor | None = None, pose: torch.Tensor | None = None) -> None:
        """Append a frame (keys (B, N, Ck), values (B, N, Cv), objectness (B, N), the cells' world positions
        (B, N, 2) or None, and for `recalled_heat` stage 1's object heat (B, H, W) with the ego pose (B, 3)); evict and
        select. `present` (B,) bool: False for a sample whose clip has not reached its episode's first frame yet
        (stored as an empty slot, never moved to the long-term buffer)."""
        b, self.cells = keys.shape[:2]
        if not self.long_keys:
            self.long_keys = [keys.new_zeros(0, keys.shape[-1]) for _ in range(b)]
            self.long_values = [values.new_zeros(0, values.shape[-1]) for _ in range(b)]
            self.long_positions = [keys.new_zeros(0, 2) for _ in range(b)]
        if positions is None:
            positions = keys.new_zeros(b, self.cells, 2)
        if present is None:
            present = torch.ones(b, dtype=torch.bool, device=keys.device)
        else:  # an empty slot holds zeros, as a slot not yet filled
            keys, values = keys * present[:, None, None], values * present[:, None, None]
            heat = None if heat is None else heat * present[:, None, None]
        self.short.append(ShortTermEntry(keys, values, objectness.detach(), keys.new_zeros(b, self.cells), positions, present,
                                         None if heat is None else heat.detach(), pose))
        while len(self.short) > self.cfg.short_term_frames:
            self._to_long_term(self.short.pop(0))

    def _to_long_term(self, entry: ShortTermEntry) -> None:
        if self.cfg.long_term_frames == 0:
            return
        keep = select_long_term(entry, self.cfg) & entry.present[:, None]
        capacity = self.cfg.long_term_frames * self.cells
        for i in range(keep.shape[0]):
            k = torch.cat([self.long_keys[i], entry.keys[i][keep[i]]])
            v = torch.cat([self.long_values[i], entry.values[i][keep[i]]])
            p = torch.cat([self.long_positions[i], entry.positions[i][keep[i]]])
            drop = math.ceil(max(k.shape[0] - capacity, 0) / self.cells) * self.cells
            self.long_keys[i], self.long_values[i], self.long_positions[i] = k[drop:], v[drop:], p[drop:]


def bev_cue(channels: int, cfg: ReasonNetConfig) -> nn.Sequential:
    """A map on the 1 m BEV grid (B, channels, H, W) -> an addition to the 5 m feature cells' value (B, C, h, w):
    two 3x3 convolutions, folded into the feature grid (pixel-unshuffle, so the sub-cell place survives) and a 1x1
    convolution that starts at zero, so that stage 2 starts as it would without the cue."""
    hidden, s = 16, cfg.feature_stride
    net = nn.Sequential(
        nn.Conv2d(channels, hidden, 3, padding=1), nn.ReLU(inplace=True),
        nn.Conv2d(hidden, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.PixelUnshuffle(s),
        nn.Conv2d(hidden * s * s, cfg.dim, 1),
    )
    nn.init.zeros_(net[-1].weight)
    nn.init.zeros_(net[-1].bias)
    return net


class MotionCue(nn.Module):
    """Stage 1's object maps of now and of `motion_lag` frames ago, side by side (`motion_lag` > 0, a departure).

    The memory readout matches cells by content and returns what the matched cells held, not where they were,
    so a truck braking beside the ego that paced it looks much the same to it before and after: in #2 case 6
    the shipped model's M_p speed of that truck lagged its braking by more than a second, and its plan with
    it; a first version of this cue, on the 5 m perception features, did not change that. Here the cue reads
    the frozen stage-1 BEV head's maps (1 m cells, with sub-cell offsets), where 0.5 s of braking moves a
    truck's centre by a cell, and the ego's speed (in the ego frame a standing object moves by it), through
    `bev_cue`. Its output is added to the current value before the fusion GRU."""

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.net = bev_cue(2 * BEV_CHANNELS + 1, cfg)

    def forward(self, now: torch.Tensor, past: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """now, past: (B, 8, H, W) stage-1 BEV maps; speed: (B,) m/s -> (B, C, h, w) added to the value."""
        b, _, h, w = now.shape
        speed_map = (speed.float() / SPEED_SCALE).view(b, 1, 1, 1).expand(b, 1, h, w)
        return self.net(torch.cat([now, past, speed_map], dim=1))


class TemporalReasoning(nn.Module):
    """Reads the memory with the current query, fuses readouts and the current value with a GRU
    (-> M_fused), predicts the BEV map M_p and, when asked, writes (q, value) to the memory.

    `attention` holds the last readout's weights (B, F, N_query, N_memory), oldest memory frame first, for
    dashboards (None while the memory is empty); the readout computes them anyway, so keeping a reference
    until the next frame costs nothing. `recalled` holds the last frame's recalled object heat (B, 1, H, W) with
    `memory_object_map` (None otherwise or before the first write)."""

    attention: torch.Tensor | None = None
    recalled: torch.Tensor | None = None

    def __init__(self, cfg: ReasonNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.fuse = nn.GRU(cfg.dim, cfg.dim, batch_first=True)  # per BEV cell, over T_h + 1 steps
        self.bev_head = BEVMapHead(cfg)  # M_p
        self.motion = MotionCue(cfg) if cfg.motion_lag else None
        # Without a memory (T_s = T_l = 0, the paper's no-temporal ablation) nothing is read or written, and
        # the key and value encoders would be parameters without gradients (which DDP refuses).
        self.remembers = cfg.max_memory_frames > 0
        if self.remembers:
            self.query_encoder = nn.Sequential(
                nn.Conv2d(cfg.dim, cfg.dim, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(cfg.dim, cfg.key_dim, 1)
            )
            s2 = cfg.feature_stride**2
            self.value_encoder = nn.Sequential(
                nn.Conv2d(cfg.dim + BEV_CHANNELS * s2, cfg.dim, 3, padding=1), nn.ReLU(inplace=True),
                nn.Conv2d(cfg.dim, cfg.dim, 3, padding=1)
            )
        # the feature cells' centres in the ego frame (N, 2), row-major as the grid is flattened; not a parameter
        cell = cfg.bev_resolution * cfg.feature_stride
        self.register_buffer("cell_centres", grid_centres(cfg, cfg.grid_h, cfg.grid_w, cell).flatten(0, 1), persistent=False)
        # the recalled object heat (memory_object_map): stage 1's object centres of the short-term frames on the BEV grid,
        # placed by the ego's motion (MemoryBank.recalled_heat), a cue added to the current value before the fusion GRU
        self.recall = bev_cue(1, cfg) if cfg.memory_object_map and cfg.short_term_frames else None
        if self.recall is not None:  # (H, W, 2)
            self.register_buffer("pixel_centres", grid_centres(cfg, cfg.bev_h, cfg.bev_w, cfg.bev_resolution), persistent=False)

    def _cell_offsets(self, pose: torch.Tensor | None) -> torch.Tensor | None:
        """The feature cells' positions relative to the ego (B, N, 2), on world axes, at `pose` (B, 3); None
        without the placement term (`memory_alignment_sigma` 0)."""
        if not self.cfg.memory_alignment_sigma:
            return None
        c, s = pose[:, 2].cos()[:, None], pose[:, 2].sin()[:, None]
        x, y = self.cell_centres[:, 0], self.cell_centres[:, 1]
        return torch.stack([c * x - s * y, s * x + c * y], dim=-1)

    def _read(self, query: torch.Tensor, memory: MemoryBank, pose: torch.Tensor | None, offsets: torch.Tensor | None):
        """`l2_readout` of `memory` by `query`, placed when `offsets` (`_cell_offsets(pose)`) are given."""
        keys, values, mask = memory.frames(query)
        placement = None
        if offsets is not None:
            placement = Placement(offsets, memory.positions() - pose[:, None, None, :2], self.cfg.memory_alignment_sigma)
        return l2_readout(query, keys, values, mask, placement)

    def forward(self, feats: PerceptionFeatures, memory: MemoryBank, write: bool,
                motion: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
                present: torch.Tensor | None = None, remember_only: bool = False,
                pose: torch.Tensor | None = None, detections: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Returns M_fused (B, C, h, w) and M_p (B, 8, H, W); updates `memory` in place. `motion`: the motion
        cue's input (stage-1 BEV maps now and `motion_lag` frames ago, (B, 8, H, W) each, and the speed (B,)).
        `present` (B,) bool: False for samples whose clip has not reached its episode yet (nothing written).
        `remember_only` (a clip's burn-in): only what changes the memory is computed, and None returned; a frame
        that does not write then only reads (its readout's usage feeds the long-term selection). `pose` (B, 3):
        the ego_pose measurement, which the placement term (`memory_alignment_sigma` > 0) and the object recall
        (`memory_object_map`) read. `detections` (B, 8, H, W): stage 1's BEV map of this frame, whose object centres
        the object recall writes."""
        if pose is None and self.remembers and (self.cfg.memory_alignment_sigma or self.recall is not None):
            raise ValueError("memory_alignment_sigma > 0 or memory_object_map: the temporal module needs the ego_pose measurement")
        if detections is None and self.recall is not None and write:
            raise ValueError("memory_object_map: the temporal module needs stage 1's BEV map of the frame (detections)")
        pose = None if pose is None else pose.float()
        offsets = self._cell_offsets(pose) if self.remembers else None
        if remember_only and not write:
            if self.remembers:
                query = self.query_encoder(feats.lidar).flatten(2).transpose(1, 2)
                memory.record_usage(self._read(query, memory, pose, offsets)[1])
            return None
        b, c, h, w = feats.bev.shape
        current = feats.bev
        if self.motion is not None:
            if motion is None:
                raise ValueError(f"motion_lag={self.cfg.motion_lag}: the temporal module needs the motion cue's input")
            current = current + self.motion(*motion)
        self.recalled = None if self.recall is None else memory.recalled_heat(pose, self.pixel_centres)
        if self.recalled is not None:
            current = current + self.recall(self.recalled)
        steps = [current.flatten(2).transpose(1, 2)[:, None]]  # current value, (B, 1, N, C)
        self.attention = None
        if self.remembers:
            query = self.query_encoder(feats.lidar).flatten(2).transpose(1, 2)  # (B, N, Ck)
            readout, usage, weights = self._read(query, memory, pose, offsets)  # (B, F, N, C)
            self.attention = weights.detach()
            memory.record_usage(usage)
            steps.insert(0, readout)
        seq = torch.cat(steps, dim=1)  # (B, F + 1, N, C), oldest first, current frame last
        _, hidden = self.fuse(seq.permute(0, 2, 1, 3).reshape(b * h * w, -1, c))
        m_fused = hidden[-1].view(b, h, w, c).permute(0, 3, 1, 2)
        m_p = self.bev_head(m_fused, feats.detail)
        if write and self.remembers:
            s = self.cfg.feature_stride
            objectness = cell_objectness(m_p, s)
            value = self.value_encoder(torch.cat([m_fused, nn.functional.pixel_unshuffle(m_p, s)], dim=1))
            positions = None if offsets is None else pose[:, None, :2] + offsets  # world, (B, N, 2)
            heat = None if self.recall is None else centre_heat(detections[:, 0], self.cfg.memory_object_min_heat)
            memory.write(query, value.flatten(2).transpose(1, 2), objectness, present, positions, heat, pose)
        return None if remember_only else (m_fused, m_p)
