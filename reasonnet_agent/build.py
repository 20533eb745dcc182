"""What a dos-train run (training, or the validation of `dos-train eval`) is built from its `TrainConfig`: the
model (`build_model`: fresh in stage 1, from a checkpoint in stage 2) and its data (`RunData`: the clip
datasets of each split, the stage-2 perception-feature cache, loaders, and batches as model inputs). Training
and evaluation share these so that a model is validated on exactly the inputs it was trained on.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dos_envs.sensors.config import resolve_config

from .checkpoint import CheckpointError, load_model
from .config import get_config
from .data import (FeatureClips, augment_images, batch_features, build_feature_cache, cache_key, clip_dataset,
                   is_validation, to_model)
from .distributed import Dist, barrier
from .model.reasonnet import ReasonNet
from .train_config import TrainConfig


def build_model(tc: TrainConfig, device: torch.device = torch.device("cpu")) -> tuple[ReasonNet, dict[str, Any]]:
    """The model a run trains and the sensor config it trains with: in stage 1 a fresh model of `tc.model`
    (seeded by `tc.seed`) and `tc.sensors`; in stage 2 the checkpoint `tc.init` (its sensors), with
    `tc.model_overrides` on top (the reasoning ablations, or new modules for a stage-2 checkpoint)."""
    torch.manual_seed(tc.seed)
    if tc.stage == 1:
        cfg = get_config(tc.model, **tc.model_overrides)
        return ReasonNet(cfg, stage=1).to(device), resolve_config(tc.sensors)
    if not tc.init:
        raise CheckpointError("stage 2 starts from a stage-1 checkpoint: set init=<path to the stage-1 model.pt>")
    model, meta = load_model(tc.init, stage=2)
    if tc.model_overrides:  # reasoning-module ablations (or new modules) on top of the checkpoint's perception
        cfg = dataclasses.replace(model.cfg, **tc.model_overrides)
        fresh = ReasonNet(cfg, stage=2)
        if meta["stage"] == 1:  # every stage-1 module: stage 2 reads its BEV map (the motion cue, the object recall)
            for mine, trained in zip(fresh.stage_modules(1), model.stage_modules(1)):
                mine.load_state_dict(trained.state_dict())
        else:
            _continue_stage2(fresh, model, tc.init)
        model = fresh
    sensors = resolve_config(meta["sensors"])
    if tc.sensors and resolve_config(tc.sensors) != sensors:
        raise CheckpointError("sensors= differs from the stage-1 checkpoint's sensors; leave it out in stage 2")
    return model.to(device).train(), sensors


def _continue_stage2(fresh: ReasonNet, trained: ReasonNet, init: str) -> None:
    """Load a trained stage-2 model into `fresh`, whose config may only add modules (a motion cue, a plan
    readout): every trained weight must fit, and only the added modules may stay at their initialisation."""
    try:
        result = fresh.load_state_dict(trained.state_dict(), strict=False)
    except RuntimeError as error:  # a shape that differs
        raise CheckpointError(f"init={init}: model_overrides change a trained module of this stage-2 checkpoint ({error})") from None
    known = dict(trained.named_modules())
    added = [name for name, _ in fresh.named_modules() if name not in known]
    untrained = sorted(k for k in result.missing_keys if not any(k.startswith(a + ".") for a in added))
    if result.unexpected_keys or untrained:
        raise CheckpointError(f"init={init}: model_overrides must only add modules to a stage-2 checkpoint; dropped "
                              f"{sorted(result.unexpected_keys)[:3]}, left untrained {untrained[:3]}")


def clip_table(ds) -> np.ndarray:
    """(clips, 2) array of (episode, start) of a ClipDataset or FeatureClips."""
    return ds.clips.clips if isinstance(ds, FeatureClips) else ds.clips


class RunData:
    """The clips of each split a run reads, and how a batch of them reaches the model.

    Stage 1 trains on single frames (every `frame_stride`-th); stage 2 on clips of `burn_in + loss_frames`
    frames, one every `loss_frames`, whose burn-in fills the memory bank. Stage 2's clips start up to a
    burn-in before their episode (its absent frames write nothing), so that an episode's first seconds are
    supervised as streaming reads them; `loss_frames` is a multiple of tau, so every clip starts at a multiple
    of tau and writes the memory at the frames streaming writes it. With `cache_features`, stage 2 reads
    the frozen perception's output from the feature cache, which rank 0 builds (or completes) for the splits
    asked while the other ranks wait."""

    def __init__(self, tc: TrainConfig, model: ReasonNet, sensors: dict[str, Any], dataset: dict[str, Any],
                 splits: tuple[str, ...], dist: Dist = Dist()):
        self.tc, self.device = tc, dist.device
        self.burn_in = model.cfg.burn_in if tc.stage == 2 else 0
        if tc.stage == 2 and tc.loss_frames % model.cfg.memory_every:
            raise ValueError(f"loss_frames ({tc.loss_frames}) must be a multiple of the model's memory_every "
                             f"({model.cfg.memory_every}), so that clips write the memory where streaming does")
        clip_len, stride = (self.burn_in + tc.loss_frames, tc.loss_frames) if tc.stage == 2 else (1, tc.frame_stride)
        self.cache_dir = None
        if tc.stage == 2 and tc.cache_features:
            self.cache_dir = Path(tc.data) / "feature_cache" / cache_key(model, dataset, sensors)
            if dist.main:
                wanted = {s == "val" for s in splits}
                build_feature_cache(model, tc.data, sensors, self.cache_dir, workers=tc.workers,
                                    select=lambda e: is_validation(e, tc.val_every) in wanted)
            barrier(dist)
        self.sets = {split: self._clips(split, clip_len, stride, sensors, model.cfg.lidar_past_frames)
                     for split in splits}

    def _clips(self, split: str, clip_len: int, stride: int, sensors: dict[str, Any], past_frames: int):
        tc = self.tc
        label_frames = clip_len - self.burn_in  # the burn-in is not supervised: its dense labels are not loaded
        if self.cache_dir is not None:
            return FeatureClips(clip_dataset(tc.data, split, tc.val_every, clip_len, stride, None, lead=self.burn_in,
                                             label_frames=label_frames), self.cache_dir)
        return clip_dataset(tc.data, split, tc.val_every, clip_len, stride, sensors, past_frames, lead=self.burn_in,
                            label_frames=label_frames)

    def loader(self, dataset, sampler) -> torch.utils.data.DataLoader:
        return torch.utils.data.DataLoader(dataset, batch_sampler=sampler, num_workers=self.tc.workers,
                                           persistent_workers=False)

    def forward(self, net: torch.nn.Module, batch: dict[str, Any], augment: torch.Generator | None = None):
        """(outputs, targets) of a batch: raw observations (their images augmented with the generator
        `augment`, when given), or the cached features when the batch has them."""
        obs, targets = to_model(batch, self.burn_in, self.tc.bev_label)
        if augment is not None:
            obs = augment_images(obs, augment)
        feats = batch_features(batch)
        if feats is not None:
            feats = feats.map(lambda x: x.to(self.device))
        present = batch["present"].to(self.device) if self.burn_in else None
        return (net(obs, burn_in=self.burn_in, features=feats, present=present, burn_in_grad=self.tc.burn_in_grad),
                targets.to(self.device))
