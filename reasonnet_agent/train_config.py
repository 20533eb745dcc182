"""A dos-train run's settings: `TrainConfig`, read from a YAML file of configs/train/ plus `key=value`
overrides. One module of its own because the trainer, the evaluation and the ablations all read it, and
none of them should import another to get it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from dos_envs.sensors.config import resolve_config

OVERRIDES_HELP = ("train-config overrides, key=value (values read as YAML; dotted keys reach into dicts: "
                  "sensors.front.width=96)")


@dataclass
class TrainConfig:
    """One training run; a YAML file of these keys reproduces it."""

    model: str = "cpu"  # reasonnet_agent/configs/<model>.yaml
    model_overrides: dict = field(default_factory=dict)  # ReasonNetConfig fields changed for this run
    sensors: dict = field(default_factory=dict)  # sensor overrides the model is trained (and must drive) with
    data: str = "data"  # dataset root (dos-collect --out)
    out: str = "runs/cpu_stage1"
    stage: int = 1
    # stage 2: the stage-1 checkpoint (its model config and sensors are used), or a stage-2 one to continue with
    # new modules (model_overrides that add a module: every trained weight is kept, the new ones start at their init)
    init: str = ""
    epochs: int = 10
    warmup_epochs: float = 1.0
    batch_size: int = 16  # global batch, split evenly over data-parallel ranks
    lr: float = 5e-4  # at lr_reference_batch; the paper: 5e-4 x batch / 512
    lr_image_backbone: float = 2e-4
    lr_reference_batch: int = 512
    weight_decay: float = 0.07
    grad_clip: float = 10.0
    loss_frames: int = 8  # stage 2: supervised frames per clip after the burn-in
    # stage 2: the memory writes of the burn-in's last this many frames carry the loss's gradient (0: none, truncated
    # back-propagation through the supervised frames only)
    burn_in_grad: int = 0
    frame_stride: int = 1  # stage 1: train on every frame_stride-th frame (neighbours at 10 Hz are near-copies)
    augment: bool = True  # stage 1: random scale 0.9-1.1 and colour jitter of the camera images
    # the BEV-map label: "bev_map", every object (occluded ones included, the paper's), or "bev_map_visible", those the
    # sensors see at the frame: the label of a single-frame detector, which cannot know a hidden actor and, taught one,
    # learns where hidden actors tend to be (a prior the memory's recall then repeats in a scene without them)
    bev_label: str = "bev_map"
    balance_lights_at_rest: bool = False  # stage 1: as many green as red frames at rest (data.balance_lights_at_rest)
    cache_features: bool = True  # stage 2: compute the frozen perception once per frame
    val_every: int = 8  # every val_every-th procedural episode (by number) is validation
    val_interval: int = 1  # epochs between validations
    checkpoint_every: int = 100  # steps
    log_every: int = 10  # steps between TensorBoard/CSV rows
    workers: int = 1  # DataLoader workers (they render the sensors)
    threads: int = 2  # torch threads of each process
    seed: int = 0
    max_steps: int = 0  # stop after this many steps, writing model.pt (0: the full schedule); the schedule is unchanged

    def __post_init__(self) -> None:
        checks = {"stage": self.stage in (1, 2), "epochs": self.epochs >= 1, "batch_size": self.batch_size >= 1,
                  "loss_frames": self.loss_frames >= 1, "burn_in_grad": self.burn_in_grad >= 0, "frame_stride": self.frame_stride >= 1, "warmup_epochs": 0 <= self.warmup_epochs < self.epochs,
                  "lr": self.lr > 0, "lr_image_backbone": self.lr_image_backbone > 0, "lr_reference_batch": self.lr_reference_batch >= 1,
                  "weight_decay": self.weight_decay >= 0, "grad_clip": self.grad_clip > 0, "checkpoint_every": self.checkpoint_every >= 1,
                  "log_every": self.log_every >= 1, "workers": self.workers >= 0, "threads": self.threads >= 1,
                  "max_steps": self.max_steps >= 0, "val_every": self.val_every >= 0, "val_interval": self.val_interval >= 1,
                  "bev_label": self.bev_label in ("bev_map", "bev_map_visible")}
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"train config: invalid value for {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")
        resolve_config(self.sensors)  # names a bad sensor key


def load_train_config(path: str | None, overrides: list[str], base: dict[str, Any] | None = None) -> TrainConfig:
    """TrainConfig from a YAML file (or the dict `base`) plus `key=value` overrides (values parsed as YAML;
    dotted keys reach into dicts, e.g. sensors.front.width=96). Unknown keys raise an error naming them."""
    values: dict[str, Any] = dict(base or {})
    if path:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"no train config at {p} (see configs/train/)")
        values = yaml.safe_load(p.read_text()) or {}
        if not isinstance(values, dict):
            raise ValueError(f"{p}: a train config is a mapping of keys, got {type(values).__name__}")
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not key=value")
        *parents, leaf = key.split(".")
        target = values
        for k in parents:
            target = target.setdefault(k, {})
        target[leaf] = yaml.safe_load(text)
    types = {f.name: f.type for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(values) - set(types))
    if unknown:
        raise ValueError(f"unknown train config key(s) {unknown} in {path or 'overrides'}; valid keys: {sorted(types)}")
    return TrainConfig(**{k: _typed(k, v, types[k]) for k, v in values.items()})


def _typed(key: str, value: Any, kind: str) -> Any:
    """A scalar train config value as its field's type `kind`; YAML reads 5e-4 (no dot) as a string, so a
    number written so is taken; any other mismatch is an error naming the key."""
    if kind == "float" and isinstance(value, (int, str)) and not isinstance(value, bool):
        try:
            return float(value)
        except ValueError:
            pass
    scalar = {"float": float, "int": int, "bool": bool}.get(kind)
    if scalar is not None and (not isinstance(value, scalar) or (scalar is int and isinstance(value, bool))):
        raise ValueError(f"train config: {key} must be of type {kind}, got {value!r}")
    return value
