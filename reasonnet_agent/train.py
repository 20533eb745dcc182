"""dos-train: ReasonNet's two-stage imitation learning on a dataset collected with `dos-collect`.

    dos-train --config configs/train/cpu_stage1.yaml [key=value ...] [--resume]   # perception
    dos-train --config configs/train/cpu_stage2.yaml                              # reasoning (init: stage 1)
    dos-train eval --checkpoint runs/cpu_stage2/model.pt --untrained              # validation metrics, beside
                                                                                  # an untrained model's
    dos-train plot --run runs/cpu_stage2                                          # curves.png
    dos-train ablations --config configs/train/cpu_stage2.yaml                    # the paper's ablation table
    torchrun --nproc_per_node 2 -m reasonnet_agent.train --config ...             # data-parallel (DDP)

Stage 1 trains perception with the stage-1 BEV-map and sign heads and the waypoint GRU; stage 2 loads a
stage-1 checkpoint (or continues a stage-2 one with modules its model_overrides add), freezes perception and
trains temporal + global reasoning with the full loss, on clips whose first `burn_in` frames fill the memory
bank. The optimiser is the paper's: AdamW, the two learning rates scaled by batch_size / lr_reference_batch,
weight decay on weights only, gradient clipping, linear warm-up then cosine decay per step. Every run writes
to `out`: `train.csv` and TensorBoard scalars (`tb/`), `checkpoints/last.pt` every `checkpoint_every` steps
(atomic; `--resume` continues from it with the same losses as an uninterrupted run), `model.pt` at the end,
`val.json` of the last validation.
"""
from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from dos_envs.sensors.config import resolve_config

from .checkpoint import CheckpointError, load_model, model_state, read_checkpoint, save_checkpoint
from .config import config_from_dict, get_config
from .data import (DatasetError, EpisodeBlockSampler, FeatureClips, augment_images, balance_lights_at_rest, batch_features,
                   build_feature_cache, cache_key, clip_dataset, dataset_identity, is_validation, to_model)
from .losses import reasonnet_loss
from .metrics import Evaluation, metrics_table
from .model.reasonnet import ReasonNet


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
    frame_stride: int = 1  # stage 1: train on every frame_stride-th frame (neighbours at 10 Hz are near-copies)
    augment: bool = True  # stage 1: random scale 0.9-1.1 and colour jitter of the camera images
    balance_lights_at_rest: bool = False  # stage 1: as many green as red frames at rest (data.balance_lights_at_rest)
    cache_features: bool = True  # stage 2: compute the frozen perception once per frame
    val_every: int = 8  # every val_every-th procedural episode (by number) is validation
    val_interval: int = 1  # epochs between validations
    checkpoint_every: int = 100  # steps
    log_every: int = 10  # steps between TensorBoard/CSV rows
    workers: int = 1  # DataLoader workers (they render the sensors)
    threads: int = 2  # torch threads of each process
    seed: int = 0
    max_steps: int = 0  # stop after this many steps (0: the full schedule); the schedule is unchanged

    def __post_init__(self) -> None:
        checks = {"stage": self.stage in (1, 2), "epochs": self.epochs >= 1, "batch_size": self.batch_size >= 1,
                  "loss_frames": self.loss_frames >= 1, "frame_stride": self.frame_stride >= 1, "warmup_epochs": 0 <= self.warmup_epochs < self.epochs,
                  "lr": self.lr > 0, "lr_image_backbone": self.lr_image_backbone > 0, "lr_reference_batch": self.lr_reference_batch >= 1,
                  "weight_decay": self.weight_decay >= 0, "grad_clip": self.grad_clip > 0, "checkpoint_every": self.checkpoint_every >= 1,
                  "log_every": self.log_every >= 1, "workers": self.workers >= 0, "threads": self.threads >= 1,
                  "max_steps": self.max_steps >= 0, "val_every": self.val_every >= 0, "val_interval": self.val_interval >= 1}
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


# ----- distributed -----

@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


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


def init_distributed() -> Dist:
    """Data-parallel ranks from torchrun's environment (gloo on CPU, NCCL on GPU); one process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Dist()
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    # Rank 0 builds the stage-2 feature cache while the others wait at a barrier: allow for it.
    torch.distributed.init_process_group(backend, timeout=datetime.timedelta(hours=2))
    dist = Dist(torch.distributed.get_rank(), world, int(os.environ.get("LOCAL_RANK", "0")))
    if backend == "nccl":
        torch.cuda.set_device(dist.local_rank)
    return dist


def all_mean(values: dict[str, float], dist: Dist) -> dict[str, float]:
    if dist.world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64)
    torch.distributed.all_reduce(t)
    return dict(zip(values, (t / dist.world).tolist()))


# ----- the run -----

class Run:
    """Everything one `dos-train` run builds: model, data, optimiser, schedule, logs."""

    def __init__(self, tc: TrainConfig, dist: Dist = Dist(), resume: bool = False,
                 model: tuple[ReasonNet, dict[str, Any]] | None = None, splits: tuple[str, ...] = ("train", "val")):
        """`model`: (a model, its sensor config) to evaluate instead of building one from `tc`."""
        self.tc, self.dist = tc, dist
        torch.set_num_threads(tc.threads)
        self.out = Path(tc.out)
        self.device = torch.device(f"cuda:{dist.local_rank}" if torch.cuda.is_available() else "cpu")
        self.dataset = dataset_identity(tc.data)
        self.model, self.sensors = self._build_model() if model is None else (model[0].to(self.device), resolve_config(model[1]))
        self.cfg = self.model.cfg
        self.burn_in = self.cfg.burn_in if tc.stage == 2 else 0
        clip_len, stride = (self.burn_in + tc.loss_frames, tc.loss_frames) if tc.stage == 2 else (1, tc.frame_stride)
        if tc.stage == 2 and tc.cache_features:
            self.cache_dir = Path(tc.data) / "feature_cache" / cache_key(self.model, self.dataset, self.sensors)
            self._build_cache(splits)
        self.sets = {split: self._dataset(split, clip_len, stride) for split in splits}
        self.train_set, self.val_set = self.sets.get("train"), self.sets.get("val")
        if self.train_set is None:
            return  # evaluation only
        if tc.stage == 1 and tc.balance_lights_at_rest:
            balance_lights_at_rest(self.train_set)
        self.sampler = EpisodeBlockSampler(clip_table(self.train_set)[:, 0], tc.batch_size, tc.seed, dist.rank, dist.world)
        self.steps_per_epoch = self.sampler.batches_per_epoch()
        if self.steps_per_epoch == 0:
            raise DatasetError(f"dataset {tc.data} has {len(self.train_set)} training clips, fewer than one batch of {tc.batch_size}")
        self.total_steps = self.steps_per_epoch * tc.epochs
        self.warmup_steps = round(self.steps_per_epoch * tc.warmup_epochs)
        scale = tc.batch_size / tc.lr_reference_batch
        self.optimizer = torch.optim.AdamW(self.model.param_groups(tc.lr * scale, tc.lr_image_backbone * scale, tc.weight_decay))
        for g in self.optimizer.param_groups:
            g["base_lr"] = g["lr"]
        self.trainable = [p for p in self.model.parameters() if p.requires_grad]
        self.net = self.model
        if dist.world > 1:
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=[dist.local_rank] if self.device.type == "cuda" else None)
        self.step = 0
        if resume:
            self._resume()
        elif dist.main and (self.out / "checkpoints" / "last.pt").exists():
            raise CheckpointError(f"{self.out} already holds a run; pass --resume to continue it or choose another out=")

    # -- construction --
    def _build_model(self) -> tuple[ReasonNet, dict[str, Any]]:
        tc = self.tc
        torch.manual_seed(tc.seed)
        if tc.stage == 1:
            cfg = get_config(tc.model, **tc.model_overrides)
            return ReasonNet(cfg, stage=1).to(self.device), resolve_config(tc.sensors)
        if not tc.init:
            raise CheckpointError("stage 2 starts from a stage-1 checkpoint: set init=<path to the stage-1 model.pt>")
        model, meta = load_model(tc.init, stage=2)
        if tc.model_overrides:  # reasoning-module ablations (or new modules) on top of the checkpoint's perception
            cfg = dataclasses.replace(model.cfg, **tc.model_overrides)
            fresh = ReasonNet(cfg, stage=2)
            if meta["stage"] == 1:
                fresh.perception.load_state_dict(model.perception.state_dict())
                fresh.waypoint_decoder.load_state_dict(model.waypoint_decoder.state_dict())
            else:
                _continue_stage2(fresh, model, tc.init)
            model = fresh
        sensors = resolve_config(meta["sensors"])
        if tc.sensors and resolve_config(tc.sensors) != sensors:
            raise CheckpointError("sensors= differs from the stage-1 checkpoint's sensors; leave it out in stage 2")
        return model.to(self.device).train(), sensors

    def _build_cache(self, splits: tuple[str, ...]) -> None:
        if self.dist.main:
            wanted = {s == "val" for s in splits}
            build_feature_cache(self.model, self.tc.data, self.sensors, self.cache_dir, workers=self.tc.workers,
                                select=lambda e: is_validation(e, self.tc.val_every) in wanted)
        if self.dist.world > 1:
            torch.distributed.barrier()

    def _dataset(self, split: str, clip_len: int, stride: int):
        tc = self.tc
        if tc.stage == 2 and tc.cache_features:
            return FeatureClips(clip_dataset(tc.data, split, tc.val_every, clip_len, stride, None), self.cache_dir)
        return clip_dataset(tc.data, split, tc.val_every, clip_len, stride, self.sensors, self.cfg.lidar_past_frames)

    def loader(self, dataset, sampler) -> torch.utils.data.DataLoader:
        return torch.utils.data.DataLoader(dataset, batch_sampler=sampler, num_workers=self.tc.workers,
                                           persistent_workers=False)

    # -- state --
    def state(self, epoch: int) -> dict[str, Any]:
        return {**model_state(self.model, self.cfg, self.sensors, self.tc.stage), "dataset": self.dataset,
                "train_config": dataclasses.asdict(self.tc), "step": self.step, "epoch": epoch,
                "optimizer": self.optimizer.state_dict(),
                "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}}

    def _resume(self) -> None:
        path = self.out / "checkpoints" / "last.pt"
        state = read_checkpoint(path)
        ours = {k: v for k, v in dataclasses.asdict(self.tc).items() if k != "max_steps"}
        theirs = {k: v for k, v in state["train_config"].items() if k != "max_steps"}
        if ours != theirs:
            diff = {k: (theirs.get(k), v) for k, v in ours.items() if theirs.get(k) != v}
            raise CheckpointError(f"--resume: {path} was written by another config (checkpoint, now): {diff}")
        if state["dataset"]["index_sha256"] != self.dataset["index_sha256"]:
            raise CheckpointError(f"--resume: the dataset {self.tc.data} changed since {path} was written")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        self.step = state["step"]

    # -- schedule --
    def lr_factor(self, step: int) -> float:
        if step < self.warmup_steps:
            return (step + 1) / self.warmup_steps
        progress = (step - self.warmup_steps) / max(self.total_steps - self.warmup_steps, 1)
        return 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))

    # -- one step --
    def forward(self, net: torch.nn.Module, batch: dict[str, Any], augment: bool = False):
        """(outputs, targets) of a batch: raw observations, or the cached features when the batch has them."""
        obs, targets = to_model(batch, self.burn_in)
        if augment:
            obs = augment_images(obs, torch.Generator().manual_seed(self.tc.seed * 1_000_003 + self.step))
        feats = batch_features(batch)
        if feats is not None:
            feats = feats.map(lambda x: x.to(self.device))
        return net(obs, burn_in=self.burn_in, features=feats), targets.to(self.device)

    def train_step(self, batch: dict[str, Any]) -> dict[str, float]:
        outputs, targets = self.forward(self.net, batch, augment=self.tc.stage == 1 and self.tc.augment)
        loss, terms = reasonnet_loss(outputs, targets, self.cfg)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.trainable, self.tc.grad_clip)
        factor = self.lr_factor(self.step)
        for g in self.optimizer.param_groups:
            g["lr"] = g["base_lr"] * factor
        self.optimizer.step()
        self.step += 1
        values = {"loss": loss.item(), **{f"loss_{k}": v.item() for k, v in terms.items()}}
        return {**all_mean(values, self.dist), "grad_norm": float(grad_norm), "lr": self.optimizer.param_groups[0]["lr"]}

    # -- validation --
    @torch.no_grad()
    def validate(self, dataset=None) -> dict[str, float]:
        dataset = dataset or self.val_set
        self.model.eval()
        evaluation = Evaluation(self.cfg.future_steps)
        sampler = EpisodeBlockSampler(clip_table(dataset)[:, 0], self.tc.batch_size, 0, shuffle=False)
        for batch in self.loader(dataset, sampler):
            outputs, targets = self.forward(self.model, batch)
            evaluation.update({k: v.cpu() for k, v in outputs.items()}, targets.to("cpu"))
        self.model.train()
        return evaluation.summary()

    # -- the loop --
    def fit(self) -> None:
        from tqdm import tqdm

        tc, main = self.tc, self.dist.main
        logger = Logger(self.out, self.step) if main else None
        if main:
            (self.out / "config.yaml").write_text(yaml.safe_dump(dataclasses.asdict(tc), sort_keys=False))
        last = self.total_steps if not tc.max_steps else min(self.total_steps, tc.max_steps)
        frames_per_step = tc.batch_size * (tc.loss_frames if tc.stage == 2 else 1)
        bar = tqdm(total=last, initial=self.step, unit="step", disable=not main, dynamic_ncols=True,
                   desc=f"stage {tc.stage}")
        window_start, window_steps = time.perf_counter(), 0
        while self.step < last:
            epoch, offset = divmod(self.step, self.steps_per_epoch)
            self.sampler.epoch, self.sampler.start = epoch, offset
            for batch in self.loader(self.train_set, self.sampler):
                values = self.train_step(batch)
                window_steps += 1
                fps = window_steps * frames_per_step / (time.perf_counter() - window_start)
                if main:
                    bar.update()
                    bar.set_postfix(loss=f"{values['loss']:.3f}", fps=f"{fps:.1f}")
                    if self.step % tc.log_every == 0 or self.step == last:
                        logger.log(self.step, {**values, "frames_per_s": fps, "epoch": self.step / self.steps_per_epoch})
                        window_start, window_steps = time.perf_counter(), 0
                    if self.step % tc.checkpoint_every == 0:
                        save_checkpoint(self.out / "checkpoints" / "last.pt", self.state(epoch))
                end_of_epoch = self.step % self.steps_per_epoch == 0
                if (end_of_epoch and (self.step // self.steps_per_epoch) % tc.val_interval == 0) or self.step == last:
                    if main and self.val_set is not None:
                        metrics = self.validate()
                        logger.log(self.step, {f"val_{k}": v for k, v in metrics.items()})
                        (self.out / "val.json").write_text(json.dumps({"step": self.step, **metrics}, indent=1))
                    if self.dist.world > 1:
                        torch.distributed.barrier()
                    window_start, window_steps = time.perf_counter(), 0
                if self.step >= last:
                    break
        bar.close()
        if main:
            save_checkpoint(self.out / "checkpoints" / "last.pt", self.state(self.step // self.steps_per_epoch))
            if self.step >= self.total_steps:
                save_checkpoint(self.out / "model.pt", {k: v for k, v in self.state(tc.epochs).items() if k not in ("optimizer", "rng")})
            logger.close()


class Logger:
    """TensorBoard scalars and a CSV of the same rows; a resumed run drops the rows past its checkpoint."""

    def __init__(self, out: Path, step: int):
        out.mkdir(parents=True, exist_ok=True)
        self.path = out / "train.csv"
        self.rows: list[dict[str, Any]] = []
        if self.path.exists():
            with open(self.path) as f:
                self.rows = [r for r in csv.DictReader(f) if int(r["step"]) <= step]
        self._write()
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(out / "tb"), purge_step=step + 1 if step else None)

    def _write(self) -> None:
        keys = list(dict.fromkeys(k for r in self.rows for k in r)) or ["step"]
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)

    def log(self, step: int, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.tb.add_scalar(k, v, step)
        self.rows.append({"step": step, **values})
        self._write()

    def close(self) -> None:
        self.tb.close()


# ----- commands -----

def evaluate(checkpoint: str | None, config: str | None, overrides: list[str], split: str,
             untrained: bool) -> dict[str, dict[str, float]]:
    """Validation metrics on a split of the run's dataset: of a checkpoint, and/or (`untrained`) of a freshly
    initialised model of the same train config (that of --config, else the checkpoint's). name -> metrics."""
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
    run = Run(tc, model=(model.eval(), sensors), splits=(split,))
    return run.validate(run.sets[split])


def clip_table(ds) -> np.ndarray:
    """(clips, 2) array of (episode, start) of a ClipDataset or FeatureClips."""
    return ds.clips.clips if isinstance(ds, FeatureClips) else ds.clips


def plot(run_dir: str) -> Path:
    """Training and validation curves of a run (train.csv) -> <run>/curves.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(run_dir) / "train.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no training log at {path}")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    series = lambda key: [(int(r["step"]), float(r[key])) for r in rows if r.get(key) not in (None, "")]  # noqa: E731
    losses = [k for k in rows[0] if k.startswith("loss")] if rows else []
    keys = list(dict.fromkeys(k for r in rows for k in r))
    panels = [("validation: signs, BEV AP and recall, occupancy AP (visible actors)",
               lambda k: k in ("val_light_accuracy", "val_bev_detection_ap") or k.startswith(("val_bev_recall", "val_occupancy_ap_visible"))),
              ("validation: occupancy AP (occluded actors)", lambda k: k.startswith("val_occupancy_ap_occluded")),
              ("validation: waypoint ADE / FDE (m)", lambda k: k in ("val_waypoint_ade_m", "val_waypoint_fde_m"))]
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.5))
    for k in losses:
        if series(k):
            xs, ys = zip(*series(k))
            axes[0].plot(xs, ys, label=k)
    axes[0].set(title="training loss (log; negative values not drawn)", xlabel="step", yscale="log")
    axes[0].legend(fontsize=7)
    for ax, (title, wanted) in zip(axes[1:], panels):
        for k in (k for k in keys if wanted(k) and series(k)):
            xs, ys = zip(*series(k))
            ax.plot(xs, ys, marker="o", label=k[4:])
        ax.set(title=title, xlabel="step")
        if ax.lines:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not predicted in this stage", ha="center", transform=ax.transAxes)
    fig.suptitle(str(Path(run_dir)))
    fig.tight_layout()
    out = Path(run_dir) / "curves.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    import argparse

    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv.pop(0) if argv and argv[0] in ("train", "eval", "plot", "ablations") else "train"
    if command == "ablations":
        from .ablations import main as ablations

        raise SystemExit(ablations(argv))
    parser = argparse.ArgumentParser(prog=f"dos-train {command}", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="key=value train-config overrides")
    if command in ("train", "eval"):
        parser.add_argument("--config", help="configs/train/<name>.yaml")
    if command == "train":
        parser.add_argument("--resume", action="store_true", help="continue the run in out= from checkpoints/last.pt")
    if command == "eval":
        parser.add_argument("--checkpoint", help="a dos-train checkpoint (model.pt or checkpoints/last.pt)")
        parser.add_argument("--split", default="val", choices=("val", "train"))
        parser.add_argument("--untrained", action="store_true",
                            help="also score a freshly initialised model of --config (default: the checkpoint's config)")
        parser.add_argument("--json", help="also write the metrics to this file")
    if command == "plot":
        parser.add_argument("--run", required=True, help="a run folder (out= of dos-train)")
    args = parser.parse_args(argv)
    try:
        if command == "plot":
            print(plot(args.run))
        elif command == "eval":
            columns = evaluate(args.checkpoint, args.config, args.overrides, args.split, args.untrained)
            print(metrics_table(columns))
            if args.json:
                Path(args.json).write_text(json.dumps(columns, indent=1))
        else:
            if not args.config:
                raise ValueError("dos-train needs --config configs/train/<name>.yaml (e.g. configs/train/cpu_stage1.yaml)")
            tc = load_train_config(args.config, args.overrides)
            dist = init_distributed()
            try:
                Run(tc, dist, args.resume).fit()
            finally:
                if dist.world > 1:
                    torch.distributed.destroy_process_group()
    except (DatasetError, CheckpointError, FileNotFoundError, ValueError, KeyError, TypeError) as e:
        if os.environ.get("DOS_TRAIN_TRACEBACK"):
            raise
        print(f"dos-train: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
