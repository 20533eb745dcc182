"""Validation metrics (`metrics.Evaluation`) of a model on a split of its run's data: during training (the
last validation is a run's `val.json`) and as `dos-train eval`, which scores a checkpoint beside an untrained
model of the same train config, and which `dos-train ablations` uses for a model put in place by hand.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from dos_envs.sensors.config import resolve_config

from .build import RunData, clip_table
from .checkpoint import load_model, read_checkpoint
from .config import config_from_dict, get_config
from .data import EpisodeBlockSampler, dataset_identity
from .distributed import Dist
from .metrics import Evaluation
from .model.reasonnet import ReasonNet
from .train_config import TrainConfig, load_train_config


@torch.no_grad()
def validate(model: ReasonNet, data: RunData, dataset, batch_size: int) -> dict[str, float]:
    """The metrics of `model` on every clip of `dataset` (one of `data.sets`), in order; the model is left in
    training mode, as the trainer needs it after a validation."""
    model.eval()
    evaluation = Evaluation(model.cfg.future_steps)
    sampler = EpisodeBlockSampler(clip_table(dataset)[:, 0], batch_size, 0, shuffle=False)
    for batch in data.loader(dataset, sampler):
        outputs, targets = data.forward(model, batch)
        evaluation.update({k: v.cpu() for k, v in outputs.items()}, targets.to("cpu"))
    model.train()
    return evaluation.summary()


def evaluate(checkpoint: str | None, config: str | None, overrides: list[str], split: str,
             untrained: bool) -> dict[str, dict[str, float]]:
    """Validation metrics on a split of the run's dataset: of a checkpoint, and/or (`untrained`) of a freshly
    initialised model of the same train config (that of `config`, else the checkpoint's), both with the
    train-config `key=value` `overrides` (e.g. data=<the dataset>). name -> metrics."""
    if not checkpoint and not (untrained and config):
        raise ValueError("dos-train eval needs --checkpoint PATH, or --config PATH --untrained")
    columns = {}
    if checkpoint:
        model, meta = load_model(checkpoint)
        tc = load_train_config(None, overrides, base=meta["train_config"])
        columns[Path(checkpoint).parent.name + "/" + Path(checkpoint).name] = _validate(tc, model, meta["sensors"], split)
    if untrained:
        tc = load_train_config(config, overrides) if config else tc
        torch.manual_seed(tc.seed)
        if tc.stage == 1:
            cfg, sensors = get_config(tc.model, **tc.model_overrides), tc.sensors
        else:
            meta = read_checkpoint(tc.init)
            cfg = dataclasses.replace(config_from_dict(meta["model_config"]), **tc.model_overrides)
            sensors = meta["sensors"]
        columns["untrained"] = _validate(tc, ReasonNet(cfg, stage=tc.stage), sensors, split)
    return columns


def _validate(tc: TrainConfig, model: ReasonNet, sensors: dict[str, Any], split: str) -> dict[str, float]:
    torch.set_num_threads(tc.threads)
    dataset = dataset_identity(tc.data)
    model = model.eval().to(Dist().device)
    data = RunData(tc, model, resolve_config(sensors), dataset, (split,))
    return validate(model, data, data.sets[split], tc.batch_size)
